"""One gait cycle of ``DogzillaGait-v1`` as MuJoCo runs it: joint targets in, metrics out.

The joint targets of a cycle are a pure function of the gait (cached); the physics runs
in MuJoCo's C rollout (:meth:`~dogzilla_gait.envs.sim.Simulation.rollout`); the metrics
are computed from the recorded states and sensors, vectorised over the physics steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Tuple, Union

import numpy as np

from dogzilla_gait.envs.sim import Simulation
from dogzilla_gait.policies.gait import GaitParams, LegStrokes, held_sample_times, leg_frame_targets
from dogzilla_gait.policies.kinematics import JOINT_LIMITS_RAD, joint_angles_all, leg_frame_to_body


@dataclass(frozen=True)
class CycleMetrics:
    """What one gait cycle achieved (all SI units)."""

    speed_mps: float
    lateral_speed_mps: float
    margin_mean_m: float
    margin_mean_clipped_m: float
    margin_min_m: float
    airborne_fraction: float
    tilt_max_deg: float
    roll_rad: float
    pitch_rad: float
    gyro_rms_radps: Tuple[float, float, float]
    base_height_min_m: float
    contact_slip_mm: float
    energy_j: float
    distance_m: float
    duration_s: float


@dataclass(frozen=True)
class SteeredCycle:
    """A gait and each leg's own stroke (a steered cycle, thesis eqs. 29-31 per leg).

    Hashable (the strokes as tuples), so :func:`cycle_joint_targets` caches it as it
    caches a straight gait; ``period_s`` is the gait's, so it runs where a gait runs.
    """

    params: GaitParams
    strokes: Tuple[Tuple[float, ...], ...]  # LegStrokes fields, each (4,) mm

    @classmethod
    def of(cls, params: GaitParams, strokes: LegStrokes) -> SteeredCycle:
        """From a gait and :class:`~dogzilla_gait.policies.gait.LegStrokes`."""
        return cls(params, tuple(tuple(float(v) for v in end) for end in strokes))

    @property
    def period_s(self) -> float:
        """The cycle period T, s."""
        return self.params.period_s

    @property
    def leg_strokes(self) -> LegStrokes:
        """The strokes as arrays."""
        return LegStrokes(*(np.array(end) for end in self.strokes))


@lru_cache(maxsize=64)
def cycle_joint_targets(
    params: Union[GaitParams, SteeredCycle], n_steps: int, step_s: float, control_period_s: float
) -> Tuple[np.ndarray, np.ndarray]:
    """Joint targets of one cycle at every physics step, and the planned support.

    The gait (thesis eqs. 29-31) is sampled every ``control_period_s`` and held (zero-order
    hold); each distinct sample goes through the closed-form IK once, clipped into the
    joint limits. Pure, so cached: a policy that settles on one action, and every replayed
    gait file, computes its cycle once. The arrays are read-only (shared by every caller).
    A :class:`SteeredCycle` runs each leg along its own stroke.

    Returns:
        ``(ctrl, contacts)``: ``(n_steps, 12)`` rad and ``(n_steps, 4)`` planned support.
    """
    times, index = held_sample_times(n_steps, step_s, control_period_s)
    if isinstance(params, SteeredCycle):
        feet_mm, contacts = leg_frame_targets(params.params, times, params.leg_strokes)
    else:
        feet_mm, contacts = leg_frame_targets(params, times)
    q, _ = joint_angles_all(leg_frame_to_body(feet_mm), return_mask=True)
    q = np.clip(q, JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1]).reshape(len(times), -1)
    ctrl, support = q[index], contacts[index]
    ctrl.setflags(write=False)
    support.setflags(write=False)
    return ctrl, support


def cycle_metrics(
    simulation: Simulation,
    state0: np.ndarray,
    states: np.ndarray,
    sensors: np.ndarray,
    dt: float,
    margin_floor_m: float,
    margin_ceiling_m: float,
) -> CycleMetrics:
    """What one cycle achieved, from its rollout (vectorised over the physics steps).

    Args:
        simulation: the scene the rollout ran in (its sensor layout).
        state0: the state the cycle started from, ``(nstate,)``.
        states: the state after every physics step, ``(n, nstate)``.
        sensors: the sensordata of every step, ``(n, nsensordata)``.
        dt: the physics timestep, s.
        margin_floor_m: margins below this are clipped for the reward's mean, m.
        margin_ceiling_m: margins above this likewise, m.
    """
    # ufunc reductions called directly: ndarray.sum and .min go through a Python wrapper
    total, low = np.add.reduce, np.minimum.reduce
    # The sensor rows transposed once: every pass below runs along contiguous samples.
    s = simulation.unpack_rows(sensors)
    n = len(states)
    duration = n * dt
    # Scalars of the first and last state in plain floats (numpy's per-call cost would be
    # most of their price); the per-step arrays below in as few whole-array passes as
    # they take: the metrics run after every cycle, on arrays the rollout left cold.
    x0, y0, yaw0 = simulation.base_pose(state0)
    x1, y1, _ = simulation.base_pose(states[-1])
    cos_yaw, sin_yaw = math.cos(yaw0), math.sin(yaw0)
    forward = (x1 - x0) * cos_yaw + (y1 - y0) * sin_yaw
    lateral = (y1 - y0) * cos_yaw - (x1 - x0) * sin_yaw
    raw_margins = simulation.stability_margins_rows(s)
    # The clipped margin shapes the reward (finite: no contact gives -inf, and bounded);
    # the reported mean and minimum are the true ones over the steps with support.
    clipped = np.maximum(raw_margins, margin_floor_m)
    np.minimum(clipped, margin_ceiling_m, out=clipped)
    finite = raw_margins[np.isfinite(raw_margins)]
    # arccos falls as up_z rises: the largest tilt is at the smallest up_z.
    tilt_max_deg = math.degrees(math.acos(min(max(float(low(s["up_z"])), -1.0), 1.0)))
    roll, pitch = simulation.roll_pitch(s["quat"][:, -1])
    slip_mm = (
        float(total(simulation.foot_slip_rows_m(s, dt))) / len(simulation.foot_radius_m) * 1000
    )
    power = np.multiply(s["actuator_force"], s["joint_vel"])
    gyro_sq = s["gyro"] * s["gyro"]
    return CycleMetrics(
        speed_mps=forward / duration,
        lateral_speed_mps=lateral / duration,
        # no step with support (airborne all cycle): the floor, the worst the reward sees
        margin_mean_m=float(total(finite)) / finite.size if finite.size else margin_floor_m,
        margin_mean_clipped_m=float(total(clipped)) / n,
        margin_min_m=float(low(finite)) if finite.size else margin_floor_m,
        airborne_fraction=1.0 - finite.size / n,
        tilt_max_deg=tilt_max_deg,
        roll_rad=roll,
        pitch_rad=pitch,
        gyro_rms_radps=tuple(math.sqrt(v / n) for v in total(gyro_sq, axis=1).tolist()),
        base_height_min_m=float(low(simulation.base_position(states)[:, 2])),
        contact_slip_mm=slip_mm,
        energy_j=float(total(np.abs(power, out=power), axis=None)) * dt,
        distance_m=forward,
        duration_s=duration,
    )
