"""``DogzillaCommand-v0``: one policy for every body-twist command, acting every half cycle."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np
from gymnasium import spaces

from dogzilla_gait.envs import COMMAND_ENV_ID, base, randomization, servo_ctrl, sim
from dogzilla_gait.envs.gait_spaces import ObsField
from dogzilla_gait.envs.residual_env import gravity_roll_pitch
from dogzilla_gait.envs.settings import CommandBox, CycleEnvSettings, TrackingReward, keyword_init
from dogzilla_gait.envs.steer_env import (
    STEER_REWARD_TERMS,
    DogzillaSteerEnv,
    SteerCycleMetrics,
    SteerSettings,
)
from dogzilla_gait.errors import ConfigError, ParameterError
from dogzilla_gait.policies import command_gait, command_obs
from dogzilla_gait.policies.kinematics import JOINT_LIMITS_RAD, joint_angles_all, leg_frame_to_body
from dogzilla_gait.policies.steer import implied_twist

__all__ = ["DogzillaCommandEnv", "COMMAND_REWARD_TERMS", "CommandSettings"]

COMMAND_REWARD_TERMS = STEER_REWARD_TERMS
_JOINT_LOW_RAD, _JOINT_HIGH_RAD = JOINT_LIMITS_RAD[:, 0].copy(), JOINT_LIMITS_RAD[:, 1].copy()


@dataclasses.dataclass(frozen=True)
class HalfCycles:
    """The episode length of DogzillaCommand-v0.

    Attributes:
        max_half_cycles: episode length in half cycles.
        command_every_half_cycles: a drawn command is drawn again every this many half
            cycles (0: one command per episode; a given or fixed command is kept).
    """

    max_half_cycles: int = 20
    command_every_half_cycles: int = 0

    def __post_init__(self) -> None:
        if self.max_half_cycles < 1 or self.command_every_half_cycles < 0:
            raise ConfigError(
                f"max_half_cycles = {self.max_half_cycles}, command_every_half_cycles = "
                f"{self.command_every_half_cycles}: need at least 1 and at least 0",
                "e.g. max_half_cycles: 40, command_every_half_cycles: 10",
            )


@dataclasses.dataclass(frozen=True)
class CommandSettings(CycleEnvSettings):
    """DogzillaCommand-v0's settings: the cycle envs' groups, the command box and the
    tracking term, the episode length (the gait is the command gait's, fixed)."""

    command: CommandBox = CommandBox()
    tracking: TrackingReward = TrackingReward()
    episode: HalfCycles = HalfCycles()


class DogzillaCommandEnv(DogzillaSteerEnv):
    """Command-conditioned gait control of the DOGZILLA S1 (MuJoCo): one step per half cycle.

    Each episode has a body-twist command (vx, vy, wz), drawn from a box or fixed. Every
    half cycle (0.15 s of the steering gaits' 0.3 s trot) the policy sets each leg's
    stroke correction and the step height of the half cycle about to run; the gait is
    :func:`~dogzilla_gait.policies.command_gait.half_cycle_gait`'s, the same pure function
    the robot runs, safe by construction (LEG_LIMIT, the servos' joint speed within a
    half cycle and across its boundaries). The timing (period, duty factor) is fixed: a
    change of either at a half-cycle boundary would move supporting feet along the
    ground (see that module). The reward and the cycle machinery (latency, servo shaping,
    rollout, falls, pushes, worlds) are DogzillaSteer-v0's.

    ## Action Space
    ``Box(-1, 1, (9,))`` mapped linearly: ``<leg>_dx_mm`` in ±16 mm and ``<leg>_dy_mm``
    in ±12 mm for FL, FR, RL, RR (the correction of the leg's stroke, touch-down minus
    lift-off, from the command's ``(v + w x r) * beta * T``), ``zm_mm`` in [5, 16] mm.
    The gait then clips the strokes, caps the step height and takes of the change from
    the last half cycle's gait the largest share whose joints follow across the boundary
    (:mod:`~dogzilla_gait.policies.command_gait`); at the command box's corners the
    clipped strokes walk less than asked.

    ## Observation Space
    ``Box(-10, 10, (19,))`` (:mod:`~dogzilla_gait.policies.command_obs`): the command,
    IMU roll and pitch, yaw rate, heading error against the integrated commanded yaw
    rate, sin and cos of the phase, the world's command latency, the previous action.
    The IMU is read one control tick before the half cycle's end (what the driver has
    when it must decide). Nothing privileged.

    ## Rewards
    DogzillaSteer-v0's per step (:meth:`~DogzillaSteerEnv.steer_terms`): the tracking
    error of vx, vy, wz over the half cycle, each over its half-range of the command box,
    squared and clipped; the thesis' stability term (eq. 34); the realism gate's cost
    (kinematic twist: the strokes' own, :func:`~dogzilla_gait.policies.steer.implied_twist`)
    when ``realism_weight`` > 0. A fall costs W, ``fall_penalty`` and W per cut-off half
    cycle. Terms in ``info`` as ``reward_<term>``; the reward is their sum.

    ## Starting State
    The ``home`` keyframe held for ``settle_s``; the command drawn after it; the reference
    heading is the heading then. With ``command_every_half_cycles`` > 0 a drawn command is
    drawn again every that many half cycles (the reference integrates each in turn), so
    the policy learns changes of command, as a path or the keys ask on the robot.

    ## Episode End
    A fall or unstable simulation terminates; ``max_half_cycles`` truncates.

    ## Arguments
    The fields of :class:`CommandSettings`' groups, kept grouped as ``settings``.

    Args:
        command: a fixed (vx m/s, vy m/s, wz rad/s), or None to draw one per episode.
        command_vx_range_mps, command_vy_range_mps, command_wz_range_radps: the box.
        max_half_cycles: episode length in half cycles.
        command_every_half_cycles: redraw a drawn command every this many half cycles
            (0: never).
        control_period_s: the sample period, s (0.02: the step height caps hold for it).
        The others: as DogzillaSteer-v0's keywords of the same names.

    ## Version History
    - v0: first version.
    """

    env_id = COMMAND_ENV_ID
    acts_every = "half_cycle"

    @keyword_init(CommandSettings)
    def __init__(self, s: CommandSettings) -> None:
        """Create the environment from its settings (:func:`keyword_init` groups the
        keywords, the class docstring's Arguments)."""
        control_period_s = s.timing.control_period_s
        if not math.isclose(control_period_s, command_gait.SAMPLE_PERIOD_S):
            raise ConfigError(
                f"control_period_s = {control_period_s} s: the command gait's step height "
                f"caps hold for {command_gait.SAMPLE_PERIOD_S} s samples",
                f"use control_period_s: {command_gait.SAMPLE_PERIOD_S}",
            )
        half_cycles = int(s.episode.max_half_cycles)
        gait = {  # the command gait's, fixed
            "period_s": command_gait.PERIOD_S,
            "beta": command_gait.BETA,
            "zn_mm": command_gait.ZN_MM,
            "shape": command_gait.SHAPE,
            "phase_order": command_gait.PHASE_ORDER,
        }
        super().__init__(**s.keywords_for(SteerSettings, max_cycles=half_cycles, **gait))
        self.settings = s
        self.max_half_cycles = half_cycles
        self.command_every = int(s.episode.command_every_half_cycles)
        self._redraws = False
        self.substeps = int(round(self.control_period_s / self.dt))
        self.action_fields = command_gait.ACTION_NAMES
        self.action_space = spaces.Box(-1.0, 1.0, (command_gait.ACTION_SIZE,), dtype=np.float32)
        n_obs = len(self.observation_fields)
        bound = command_obs.OBS_BOUND
        self.observation_space = spaces.Box(-bound, bound, (n_obs,), dtype=np.float32)
        self._reset_episode_state()

    # --- layouts -----------------------------------------------------------------------
    @property
    def observation_fields(self) -> Tuple[ObsField, ...]:
        """The observation layout, entry by entry (nothing privileged)."""
        layout = command_obs.observation_layout(command_gait.ACTION_NAMES)
        return tuple(ObsField(name, unit, scale, False) for name, unit, scale in layout)

    def policy_layout(self) -> Dict[str, Any]:
        """What an exported policy of this env must carry (env id, layouts, the gait)."""
        return base.policy_layout(
            self,
            command_gait.action_layout(),
            base_params=command_gait.base_gait().to_dict(),
            command_box=[list(b) for b in self.command_box],
        )

    # --- episodes ----------------------------------------------------------------------
    def _reset_episode_state(self) -> None:
        super()._reset_episode_state()
        self._prev_action = np.zeros(command_gait.ACTION_SIZE, dtype=np.float32)
        self._gait: Optional[command_gait.HalfGait] = None
        self._tick = 0
        self._yaw_deg = self._prev_yaw_deg = self._reference_deg = 0.0
        self._read_s = 0.0
        self._imu_deg = (0.0, 0.0, 0.0)
        self._interval_s = command_gait.HALF_S
        self._up_key: Optional[Tuple[float, ...]] = None
        self._up_vector = np.zeros(3)

    def _draw_model(self, disturbances: Any, duration_s: float) -> None:
        """The episode's world, its pushes spread over the episode's half cycles."""
        super()._draw_model(disturbances, self.max_cycles * command_gait.HALF_S)

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Stand the robot at ``home``, draw the command, return the first observation."""
        _, info = super().reset(seed=seed, options=options)
        self._imu_deg = self._imu_reading(self.data.sensordata)
        yaw = self._imu_deg[2]
        self._yaw_deg = self._prev_yaw_deg = self._reference_deg = yaw
        given = "command" in (options or {}) or self.fixed_command is not None
        self._redraws = self.command_every > 0 and not given
        info["latency_s"] = float(self.world.latency_s)
        return self._observation(), info

    # --- the action --------------------------------------------------------------------
    def half_gait(self, action: np.ndarray) -> command_gait.HalfGait:
        """The gait the action sets for the next half cycle (after the one that ran)."""
        return command_gait.half_cycle_gait(self.command, action, self._gait, self._cycle)

    def row_to_action(self, row: Mapping[str, float]) -> np.ndarray:
        """The action reproducing a steering-table row for this episode's command."""
        return command_gait.row_action(self.command, dict(row))

    def action_to_row(self, action: np.ndarray) -> Dict[str, float]:
        """Not for this env: its action is no table row (see :meth:`row_to_action`)."""
        raise ParameterError(
            "DogzillaCommand-v0's action sets strokes, not a table row",
            "use row_to_action to run a row, or DogzillaSteer-v0",
        )

    def step_row(self, row: Mapping[str, float]):
        """Run one half cycle with a steering-table row (through :meth:`row_to_action`)."""
        return self.step(self.row_to_action(row))

    def step(self, action: np.ndarray):
        """Run the next half cycle with the gait the action chooses."""
        a = np.minimum(np.maximum(np.asarray(action, dtype=np.float32).reshape(-1), -1), 1)
        gait = self.half_gait(a)
        self._gait = gait
        self._prev_action = a
        half = self._cycle
        self._cycle += 1
        ticks = command_gait.half_cycle_ticks(half, self.control_period_s)
        info: Dict[str, Any] = {
            "command": self.command.as_array().tolist(),
            "cycle": self._cycle,
            "zm_mm": gait.zm_mm,
            "strokes_mm": gait.strokes_mm.tolist(),
        }
        for push in randomization.pushes_in(self.world, ticks[0], ticks[-1] + 1):
            randomization.apply_push(self.model, self._data, *push)
        result = self._run(self._half_ctrl(gait, ticks))
        self._tick = int(ticks[-1]) + 1
        if result["unstable"]:
            info["termination_reason"] = result["unstable"]
            reward = self._reward_into(info, self.steer_terms(None, {}, ended=True))
            info["fell"] = True
            return np.nan_to_num(self._observation()), reward, True, False, info
        self._read_imu(float(ticks[-1]) * self.control_period_s)
        steer: SteerCycleMetrics = result["metrics"]
        heading_error_deg = command_obs.wrap_deg(self._reference_deg - self._yaw_deg)
        measured = {"speed_mps": steer.twist.vx_mps, "heading_error_deg": heading_error_deg}
        kinematic = implied_twist(gait.params, gait.leg_strokes)
        obs, reward, terminated, truncated, info = self._measured_step(
            steer, kinematic, info, measured
        )
        ended = terminated or truncated
        if self._redraws and self._cycle % self.command_every == 0 and not ended:
            # judged against the command it ran; the next half cycle's is a new draw
            self.command = self._draw_command({})
            info["next_command"] = self.command.as_array().tolist()
            obs = self._observation()
        return obs, reward, terminated, truncated, info

    def _half_ctrl(self, gait: command_gait.HalfGait, ticks: np.ndarray) -> np.ndarray:
        """Joint targets of the half cycle at every physics step (zero-order hold)."""
        feet, _ = command_gait.half_cycle_feet(gait, ticks, self.control_period_s)
        q = joint_angles_all(leg_frame_to_body(feet), return_mask=True)[0]
        # np.minimum/np.maximum is np.clip without its Python overhead (the same numbers)
        q = np.minimum(np.maximum(q, _JOINT_LOW_RAD), _JOINT_HIGH_RAD).reshape(len(ticks), -1)
        ctrl = np.repeat(q, self.substeps, axis=0)
        start = self._pending_ctrl[-1] if len(self._pending_ctrl) else self._data.ctrl
        if self.servo_speed_limit_radps is not None:
            ctrl = sim.rate_limit(ctrl, self.dt, self.servo_speed_limit_radps, start)
        if self._deadband_rad is not None:
            ctrl = servo_ctrl.deadband_ctrl(ctrl, self._deadband_rad, start)
        return ctrl

    # --- what the robot reads ----------------------------------------------------------
    def _imu_reading(self, sensors: np.ndarray) -> Tuple[float, float, float]:
        """IMU roll and pitch against gravity and yaw, float32 degrees as the registers."""
        quat = self.sim.quat(np.asarray(sensors))
        roll, pitch = gravity_roll_pitch(quat, self._up())
        yaw = sim.heading_rad(*quat.tolist())
        return tuple(float(np.float32(math.degrees(v))) for v in (roll, pitch, yaw))

    def _up(self) -> np.ndarray:
        """Up (-gravity / |g|) of the episode's world, computed once per gravity (read
        every half cycle; a world's slope sets it at the episode's start)."""
        gravity = self.model.opt.gravity
        key = tuple(gravity.tolist())
        if key != self._up_key:
            self._up_key = key
            self._up_vector = -np.asarray(gravity) / np.linalg.norm(gravity)
        return self._up_vector

    def _read_imu(self, read_s: float) -> None:
        """The reading one tick before the half cycle's end (``read_s`` from the gait's
        start), and the reference heading at that time."""
        rows = self.last_rollout["sensordata"]
        self._imu_deg = self._imu_reading(rows[max(len(rows) - 1 - self.substeps, 0)])
        self._prev_yaw_deg, self._yaw_deg = self._yaw_deg, self._imu_deg[2]
        interval_s = read_s - self._read_s
        self._interval_s = max(interval_s, self.control_period_s)
        # the reference integrates the commanded yaw rate from read to read, as on the robot
        wz = self.command.wz_radps
        self._reference_deg = command_obs.advance_reference_deg(self._reference_deg, wz, interval_s)
        self._read_s = read_s

    def _observation(self) -> np.ndarray:
        return command_obs.command_observation(
            self.command.as_array(),
            self._imu_deg,
            self._prev_yaw_deg,
            self._reference_deg,
            self._interval_s,
            self._tick * self.control_period_s / command_gait.PERIOD_S,
            self._prev_action,
            float(self.world.latency_s),
        )
