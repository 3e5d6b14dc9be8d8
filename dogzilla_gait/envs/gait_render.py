"""Frames of ``DogzillaGait-v1``: a camera that follows the robot, and per-cycle recording."""

from __future__ import annotations

from typing import List, Optional

import mujoco
import numpy as np

from dogzilla_gait.envs.sim import Simulation

RENDER_QUALITIES = ("full", "fast")


class TrackingRender:
    """Rendering of the env's current state, mixed into the env (see DogzillaGaitEnv)."""

    # Set by the env's __init__ and reset.
    model: mujoco.MjModel
    data: mujoco.MjData
    sim: Simulation
    dt: float
    render_mode: Optional[str]
    render_width: int
    render_height: int
    render_quality: str
    record_fps: float
    frames: List[np.ndarray]
    _renderer: Optional[mujoco.Renderer]
    _camera: Optional[mujoco.MjvCamera]

    def _ensure_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.render_height, self.render_width)
            if self.render_quality == "fast":
                flags = self._renderer.scene.flags
                flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            self._camera = self.sim.tracking_camera(self.model)
        return self._renderer

    def render(self) -> Optional[np.ndarray]:
        """An RGB frame of the current state (camera following the robot), or None."""
        if self.render_mode != "rgb_array":
            return None
        renderer = self._ensure_renderer()
        renderer.update_scene(self.data, camera=self._camera)
        return renderer.render().copy()

    def _record_frames(self, states: np.ndarray) -> None:
        renderer = self._ensure_renderer()
        scratch = mujoco.MjData(self.model)
        stride = max(1, int(round(1.0 / (self.record_fps * self.dt))))
        for state in states[::stride]:
            self.sim.set_state(self.model, scratch, state, None)
            renderer.update_scene(scratch, camera=self._camera)
            self.frames.append(renderer.render().copy())

    def close(self) -> None:
        """Free the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
