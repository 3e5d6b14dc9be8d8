"""``DogzillaSteer-v0``: a body-twist command (vx, vy, wz) in, a steering table row out."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np
from gymnasium import spaces

from dogzilla_gait.envs import STEER_ENV_ID, randomization, realism
from dogzilla_gait.envs.base import ended_terms
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv, GaitSettings
from dogzilla_gait.envs.gait_rollout import CycleMetrics, SteeredCycle
from dogzilla_gait.envs.gait_spaces import OBS_BOUND, OBS_FIELDS, ObsField
from dogzilla_gait.envs.settings import (
    CommandBox,
    CycleEnvSettings,
    Render,
    TrackingReward,
    keyword_init,
)
from dogzilla_gait.envs.steer_cycle import (
    DEFAULT_STEER_FIELDS,
    body_twist,
    check_steer_fields,
    commanded_pose,
    row_box,
    row_gait,
    row_strokes,
    scaled_command,
    wrap_angle,
)
from dogzilla_gait.errors import ConfigError, ParameterError
from dogzilla_gait.policies.actor_net import action_to_values
from dogzilla_gait.policies.command_table import ROW_FIELDS
from dogzilla_gait.policies.steer import Twist

__all__ = ["DogzillaSteerEnv", "STEER_REWARD_TERMS", "SteerCycleMetrics", "SteerSettings"]

STEER_REWARD_TERMS: Tuple[str, ...] = ("tracking", "stability", "realism", "fall", "termination")
# Observation entries 0-5 (command, then the twist walked last cycle), then the gait
# env's margin, roll, pitch and gyro entries.
STEER_OBS_FIELDS: Tuple[ObsField, ...] = (
    ObsField("command_vx_mps", "m/s", 0.2, False),
    ObsField("command_vy_mps", "m/s", 0.1, False),
    ObsField("command_wz_radps", "rad/s", 1.0, False),
    ObsField("vx_mps", "m/s", 0.2, True),
    ObsField("vy_mps", "m/s", 0.1, True),
    ObsField("wz_radps", "rad/s", 1.0, True),
) + OBS_FIELDS[2:]


@dataclasses.dataclass(frozen=True)
class SteerRow:
    """The row fields the action sets, and the others' values.

    Attributes:
        action_fields: the row fields the action sets, in order.
        x_centre_mm: stroke centre x, mm.
        y_centre_mm: stroke centre y, mm.
        zn_mm: stance height, mm below the thigh joint.
        zm_mm: step height, mm.
        beta: duty factor.
        period_s: cycle period, s.
        gain_vx: gain on the commanded vx.
        gain_vy: gain on the commanded vy.
        gain_wz: gain on the commanded wz.
    """

    action_fields: Tuple[str, ...] = DEFAULT_STEER_FIELDS
    x_centre_mm: float = 0.0
    y_centre_mm: float = 0.0
    zn_mm: float = 105.0
    zm_mm: float = 15.0
    beta: float = 0.6
    period_s: float = 0.4
    gain_vx: float = 1.0
    gain_vy: float = 1.0
    gain_wz: float = 1.0


@dataclasses.dataclass(frozen=True)
class SteerGait:
    """The gait every row runs (one per table), and the episode length.

    Attributes:
        gait: ``"continuous"`` or ``"discontinuous"``.
        shape: transfer path, ``"rectangle"`` or ``"ellipse"``.
        phase_order: ``"walk"`` or ``"trot"``.
        max_cycles: episode length in cycles.
    """

    gait: str = "continuous"
    shape: str = "rectangle"
    phase_order: str = "trot"
    max_cycles: int = 10


@dataclasses.dataclass(frozen=True)
class SteerSettings(CycleEnvSettings):
    """DogzillaSteer-v0's settings: the cycle envs' groups, the command box and the
    tracking term, the row, its gait and the frames."""

    command: CommandBox = CommandBox()
    tracking: TrackingReward = TrackingReward()
    row: SteerRow = SteerRow()
    cycle: SteerGait = SteerGait()
    render: Render = Render()


class SteerCycleMetrics:
    """What one steered cycle achieved: the gait env's metrics and the body twist walked."""

    __slots__ = ("cycle", "twist")

    def __init__(self, cycle: CycleMetrics, twist: Twist) -> None:
        self.cycle = cycle
        self.twist = twist


class DogzillaSteerEnv(DogzillaGaitEnv):
    """Steering environment of the DOGZILLA S1 (MuJoCo): one step per gait cycle.

    Each episode has a body-twist command (vx, vy, wz), drawn from a box or fixed. The
    policy chooses the numeric fields of a steering-table row
    (:data:`~dogzilla_gait.policies.command_table.ROW_FIELDS`); every leg's stroke follows
    from the command scaled by the row's gains (v + w x r over the stroke time, thesis
    eq. 13) and runs the thesis' step function (eqs. 29-31) in x and y. The cycle machinery
    (latency, servo shaping, rollout, falls, rendering) is DogzillaGait-v1's.

    ## Action Space
    ``Box(-1, 1, (k,))`` mapped linearly onto ``action_fields`` (default ``zm_mm``
    [5, 30] mm, ``beta`` [0.5, 0.9], ``period_s`` [8·control_period_s, 1.2] s, ``gain_vx``,
    ``gain_vy``, ``gain_wz`` [0.5, 2]; ``x_centre_mm`` [-15, 15], ``y_centre_mm`` [-8, 8]
    and ``zn_mm`` [90, 110] mm can be added; the others take the keywords below). A row
    whose strokes leave LEG_LIMIT or turn a joint faster than the servos follow at
    ``control_period_s`` is not run: the cycle costs the worst cycle cost W
    (``info["invalid_reason"]`` says why) and the robot stands where it is.

    ## Observation Space
    ``Box(-10, 10, (12 + k,))``: the command (vx/0.2, vy/0.1, wz/1), the twist walked over
    the last cycle (same scales; privileged), the mean clipped margin (m/0.05, privileged),
    IMU roll and pitch (rad/0.5), RMS gyro x, y, z (rad/s/2), the previous action.

    ## Rewards
    ``reward = -(w_t·Σ_a min((e_a / h_a)², c²) + w_s·δs² + w_r·r)``: e_a the command minus
    the twist walked over the cycle in the body frame (displacement rotated into the
    heading at the cycle's start, yaw change over the cycle), h_a each axis' half-range of
    the command box (so no axis dominates), c = ``tracking_error_clip``; δs the thesis'
    stability term (eq. 34, as in DogzillaGait-v1); r the turning realism gate's cost
    (:func:`~dogzilla_gait.envs.realism.twist_excesses`, clipped to ``realism_cost_clip``).
    Terms in ``info`` as ``reward_tracking``, ``reward_stability``, ``reward_realism``,
    ``reward_fall``, ``reward_termination``; the reward is their sum. A fall costs as in
    DogzillaGait-v1 (W, ``fall_penalty``, W per cut-off cycle).

    ## Starting State
    The ``home`` keyframe held for ``settle_s``; the command drawn after it.

    ## Episode End
    As DogzillaGait-v1: a fall or unstable simulation terminates; ``max_cycles`` truncates.

    ## Measurements in ``info``
    ``vx_mps``, ``vy_mps``, ``wz_radps`` walked; ``vx_error_mps``, ``vy_error_mps``,
    ``wz_error_radps`` (command minus walked); ``heading_drift_deg`` and ``path_error_m``
    (heading and position against the commanded path from the first cycle's start);
    ``realism_violations`` (:data:`~dogzilla_gait.envs.realism.TWIST_GATES` failed).

    ## Arguments
    The fields of :class:`SteerSettings`' groups, kept grouped as ``settings``.

    Args:
        command: a fixed (vx m/s, vy m/s, wz rad/s), or None to draw one per episode.
        command_vx_range_mps: the box vx is drawn from, m/s.
        command_vy_range_mps: the box vy is drawn from, m/s.
        command_wz_range_radps: the box wz is drawn from, rad/s.
        tracking_weight: w_t, per squared normalised error.
        tracking_error_clip: c, each normalised error is clipped to this (bounds W).
        action_fields: the row fields the action sets, in order.
        x_centre_mm, y_centre_mm, zn_mm, zm_mm, beta, period_s, gain_vx, gain_vy,
            gain_wz: the row fields when not in the action (mm, s, gains).
        The others: as DogzillaGait-v1's keywords of the same names.

    ## Version History
    - v0: first version.
    """

    env_id = STEER_ENV_ID

    @keyword_init(SteerSettings)
    def __init__(self, s: SteerSettings) -> None:
        """Create the environment from its settings (:func:`keyword_init` groups the
        keywords, the class docstring's Arguments)."""
        c = s.cycle
        categorical = {"gait": c.gait, "shape": c.shape, "phase_order": c.phase_order}
        super().__init__(**s.keywords_for(GaitSettings, max_cycles=c.max_cycles, **categorical))
        self.settings = s
        self.command_box = s.command.box
        fixed = s.command.command
        self.fixed_command = None if fixed is None else self._checked_command(fixed)
        self.command = self.fixed_command or Twist()
        self.half_ranges = tuple(max((hi - lo) / 2.0, 1e-9) for lo, hi in self.command_box)
        self.tracking_weight = s.tracking.tracking_weight
        self.tracking_error_clip = s.tracking.tracking_error_clip
        self.action_fields = check_steer_fields(s.row.action_fields)
        self.base_row = {name: float(getattr(s.row, name)) for name in ROW_FIELDS}
        self._low, self._high = row_box(self.action_fields, self.control_period_s)
        k = len(self.action_fields)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(k,), dtype=np.float32)
        n_obs = len(STEER_OBS_FIELDS) + k
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n_obs,), dtype=np.float32)
        self._reset_episode_state()

    # --- command -----------------------------------------------------------------------
    def _checked_command(self, values: Any) -> Twist:
        """A command inside the box (ConfigError names the axis)."""
        twist = Twist.from_sequence(values)
        for name, value, (lo, hi) in zip(("vx", "vy", "wz"), twist.as_array(), self.command_box):
            if not lo - 1e-9 <= value <= hi + 1e-9:
                raise ConfigError(
                    f"command {name} = {value:g} is outside the env's box [{lo:g}, {hi:g}]",
                    f"command {name} inside the box, or widen command_{name}_range",
                )
        return twist

    def _draw_command(self, options: Mapping[str, Any]) -> Twist:
        """This episode's command: ``options["command"]``, the fixed one, or a draw."""
        if "command" in options:
            return self._checked_command(options["command"])
        if self.fixed_command is not None:
            return self.fixed_command
        lows, highs = zip(*self.command_box)
        return Twist.from_sequence(self.np_random.uniform(lows, highs))

    # --- action <-> row ----------------------------------------------------------------
    def action_to_row(self, action: np.ndarray) -> Dict[str, float]:
        """The row fields an action in [-1, 1]^k sets (clipped into the box), the others
        the keywords'."""
        values = action_to_values(
            np.asarray(action, dtype=float).reshape(-1), self._low, self._high
        )
        return {**self.base_row, **dict(zip(self.action_fields, values.tolist()))}

    def row_to_action(self, row: Mapping[str, float]) -> np.ndarray:
        """Inverse of :meth:`action_to_row` on the action's fields (clipped)."""
        values = np.array([row[f] for f in self.action_fields], dtype=float)
        a = 2.0 * (values - self._low) / (self._high - self._low) - 1.0
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    # --- Gymnasium API -----------------------------------------------------------------
    def _reset_episode_state(self) -> None:
        super()._reset_episode_state()
        self._last_steer: Optional[SteerCycleMetrics] = None
        self._start_pose = (0.0, 0.0, 0.0)
        self._start_time_s = 0.0

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Stand the robot at ``home``, draw the command, return the first observation."""
        _, info = super().reset(seed=seed, options=options)
        self.command = self._draw_command(options or {})
        self._start_pose = self.sim.base_pose(self.sim.get_state(self.model, self._data))
        self._start_time_s = float(self._data.time)
        info["command"] = self.command.as_array().tolist()
        return self._observation(), info

    def step(self, action: np.ndarray):
        """Run one gait cycle with the row the action chooses."""
        prev = np.minimum(np.maximum(np.asarray(action, dtype=np.float32).reshape(-1), -1), 1)
        return self._step_row(self.action_to_row(action), prev)

    def step_row(self, row: Mapping[str, float]):
        """Run one gait cycle with an explicit row (any field values; the search's way in)."""
        values = {**self.base_row, **{k: float(v) for k, v in row.items()}}
        return self._step_row(values, self.row_to_action(values))

    def step_params(self, params):
        """Not for this env: a straight gait has no command (use :meth:`step_row`)."""
        raise ParameterError(
            "DogzillaSteer-v0 runs table rows, not straight gait parameters",
            "call step_row, or use DogzillaGait-v1 for a straight gait",
        )

    def _step_row(self, values: Dict[str, float], prev_action: np.ndarray):
        self._prev_action = prev_action
        self._cycle += 1
        info: Dict[str, Any] = {
            "row": dict(values),
            "command": self.command.as_array().tolist(),
            "cycle": self._cycle,
        }
        try:
            params = row_gait(values, *self.categorical)
        except ParameterError as exc:
            return self._invalid(info, exc.cause)
        strokes, reason = row_strokes(params, self.command, values, self.control_period_s)
        if strokes is None:
            return self._invalid(info, reason)
        cycle = SteeredCycle.of(params, strokes)
        tick = round((self._data.time - self.settle_s) / self.control_period_s)
        for push in randomization.pushes_in(
            self.world, tick, tick + params.period_s / self.control_period_s
        ):
            randomization.apply_push(self.model, self._data, *push)
        ctrl, _ = self._cycle_ctrl(cycle)
        result = self._run(ctrl)
        if result["unstable"]:
            info["termination_reason"] = result["unstable"]
            reward = self._reward_into(info, self.steer_terms(None, {}, ended=True))
            info["fell"] = True
            return self._observation(), reward, True, False, info
        steer = result["metrics"]
        kinematic = scaled_command(self.command, values)
        return self._measured_step(steer, kinematic, info, self._path_measures(steer))

    @property
    def categorical(self) -> Tuple[str, str, str]:
        """The gait, shape and phase order of every row (one per table)."""
        p = self.base_params
        return p.gait, p.shape, p.phase_order

    def _invalid(self, info: Dict[str, Any], reason: str):
        """A row deploy would refuse: not run, charged W (see Action Space)."""
        info["invalid_reason"] = reason
        terms = {name: 0.0 for name in STEER_REWARD_TERMS}
        terms.update({k: -v for k, v in self._worst_steer_costs().items()})
        reward = self._reward_into(info, terms)
        truncated = self._cycle >= self.max_cycles
        return self._observation(), reward, False, truncated, info

    def _measured_step(
        self,
        steer: SteerCycleMetrics,
        kinematic: Twist,
        info: Dict[str, Any],
        measured: Mapping[str, Any],
    ):
        """Reward and info of a step that ran: the twist walked against the command, the
        realism gate against the ``kinematic`` twist, the env's own ``measured`` values."""
        self._last_steer = steer
        self._last_metrics = steer.cycle
        m, walked = steer.cycle, steer.twist
        fell = self._fell(m.tilt_max_deg, m.base_height_min_m)
        gate = self._gate_metrics(steer, kinematic)
        reward = self._reward_into(info, self.steer_terms(steer, gate, ended=fell))
        errors = _twist_errors(self.command, walked)
        info.update(
            {
                "vx_mps": walked.vx_mps,
                "vy_mps": walked.vy_mps,
                "wz_radps": walked.wz_radps,
                "vx_error_mps": errors[0],
                "vy_error_mps": errors[1],
                "wz_error_radps": errors[2],
                **measured,
                "margin_mean_clipped_m": m.margin_mean_clipped_m,
                "tilt_max_deg": m.tilt_max_deg,
                "contact_slip_mm": m.contact_slip_mm,
                "duration_s": m.duration_s,
                "realism_violations": list(realism.twist_violations(gate, self.realism_limits)),
                "fell": fell,
            }
        )
        if fell:
            info["termination_reason"] = "fall"
        truncated = self._cycle >= self.max_cycles and not fell
        return self._observation(), reward, bool(fell), bool(truncated), info

    def _path_measures(self, steer: SteerCycleMetrics) -> Dict[str, float]:
        """Heading drift (deg) and position error (m) against the commanded path from the
        first cycle's start, and the cycle's unclipped mean margin (m)."""
        pose = self.sim.base_pose(self.last_rollout["state"][-1])
        elapsed = float(self._data.time) - self._start_time_s
        x, y, yaw = commanded_pose(self.command, self._start_pose, elapsed)
        return {
            "heading_drift_deg": math.degrees(wrap_angle(pose[2] - yaw)),
            "path_error_m": math.hypot(pose[0] - x, pose[1] - y),
            "margin_mean_m": steer.cycle.margin_mean_m,
        }

    def _metrics(self, state0: np.ndarray, states: np.ndarray, sensors: np.ndarray):
        """The gait env's cycle metrics and the twist walked, from MuJoCo's base pose."""
        cycle = super()._metrics(state0, states, sensors)
        twist = body_twist(
            self.sim.base_pose(state0), self.sim.base_pose(states[-1]), cycle.duration_s
        )
        return SteerCycleMetrics(cycle, twist)

    # --- reward ------------------------------------------------------------------------
    @staticmethod
    def _gate_metrics(steer: SteerCycleMetrics, kinematic: Twist) -> Dict[str, Any]:
        """The turning gate's inputs (realism.twist_excesses): walked against kinematic."""
        walked = steer.twist
        return {
            realism.SPEED_KEY: math.hypot(walked.vx_mps, walked.vy_mps),
            realism.KINEMATIC_KEY: math.hypot(kinematic.vx_mps, kinematic.vy_mps),
            realism.YAW_KEY: walked.wz_radps,
            realism.KINEMATIC_YAW_KEY: kinematic.wz_radps,
            realism.SLIP_KEY: steer.cycle.contact_slip_mm,
        }

    def _cost_tracking(self, walked: Twist) -> float:
        """Σ over vx, vy, wz of the squared error / half-range, each clipped to c²."""
        clip2 = self.tracking_error_clip**2
        # three numbers: plain floats (numpy's per-call cost would be most of the price)
        cost = 0.0
        for error, half in zip(_twist_errors(self.command, walked), self.half_ranges):
            e = error / half
            cost += min(e * e, clip2)
        return cost

    def _worst_steer_costs(self) -> Dict[str, float]:
        return {
            "tracking": self.tracking_weight * 3 * self.tracking_error_clip**2,
            "stability": self.worst_stability_cost,
            "realism": self.worst_realism_cost,
        }

    @property
    def worst_cycle_cost(self) -> float:
        """W: the most one cycle can cost without falling."""
        return float(sum(self._worst_steer_costs().values()))

    def steer_terms(
        self, steer: Optional[SteerCycleMetrics], gate: Mapping[str, Any], ended: bool
    ) -> Dict[str, float]:
        """The weighted reward terms of one cycle (see Rewards); the reward is their sum."""
        if ended or steer is None:
            worst = self._worst_steer_costs()
            return ended_terms(worst, self.fall_penalty, self.max_cycles - self._cycle)
        realism_cost = 0.0
        if self.realism_weight > 0.0:
            over = realism.twist_excesses(gate, self.realism_limits)
            realism_cost = min(sum(over.values()), self.realism_cost_clip)
        return {
            "tracking": -self.tracking_weight * self._cost_tracking(steer.twist),
            "stability": -self.stability_weight * self._cost_stability(steer.cycle),
            "realism": -self.realism_weight * realism_cost,
            "fall": 0.0,
            "termination": 0.0,
        }

    def _observation(self) -> np.ndarray:
        s = getattr(self, "_last_steer", None)
        command = getattr(self, "command", Twist()).as_array().tolist()
        if s is None:
            roll, pitch = self.sim.roll_pitch(self._data.qpos[3:7])
            measured = [0.0, 0.0, 0.0, 0.0, roll, pitch, 0.0, 0.0, 0.0]
        else:
            m = s.cycle
            measured = [
                *s.twist.as_array().tolist(),
                m.margin_mean_clipped_m,
                m.roll_rad,
                m.pitch_rad,
                *m.gyro_rms_radps,
            ]
        values = [*command, *measured]
        scaled = [v / f.scale for v, f in zip(values, STEER_OBS_FIELDS)]
        obs = np.nan_to_num(np.array(scaled + self._prev_action.tolist()), nan=0.0)
        return np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)


def _twist_errors(command: Twist, walked: Twist) -> Tuple[float, float, float]:
    """The command minus the twist walked, per axis (vx, vy m/s, wz rad/s)."""
    return (
        float(command.vx_mps) - float(walked.vx_mps),
        float(command.vy_mps) - float(walked.vy_mps),
        float(command.wz_radps) - float(walked.wz_radps),
    )
