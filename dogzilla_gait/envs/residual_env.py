"""``DogzillaResidual-v0``: a tuned gait as trajectory generator, residuals every control tick."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, Union

import mujoco
import numpy as np
from gymnasium import spaces

from dogzilla_gait.envs import RESIDUAL_ENV_ID, base, constants, physics, randomization, sim
from dogzilla_gait.envs.base import EnvCore, ended_terms
from dogzilla_gait.envs.gait_spaces import ObsField
from dogzilla_gait.envs.settings import (
    EnvSettings,
    SpeedReward,
    StabilityReward,
    Timing,
    keyword_init,
)
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies import gait_file as gait_file_lib
from dogzilla_gait.policies import residual as residual_policy
from dogzilla_gait.policies import residual_obs
from dogzilla_gait.policies.gait import check_samples_per_cycle
from dogzilla_gait.policies.gait_file import GaitFile, load_gait_file
from dogzilla_gait.policies.gait_theory import static_stability_margin
from dogzilla_gait.policies.kinematics import JOINT_LIMITS_RAD, joint_angles_all, leg_frame_to_body

REWARD_TERMS: Tuple[str, ...] = (
    "velocity",
    "stability",
    "tilt",
    "action_rate",
    "fall",
    "termination",
)


def resolve_gait_path(path: Union[str, Path]) -> Path:
    """A gait file path as given (absolute or from the current directory), or the shipped
    gait it names (``configs/gaits/NAME.json``, where the configs name it).

    Raises:
        ConfigError: the file is in neither place.
    """
    found = gait_file_lib.resolve_gait_path(path)
    if found.exists():
        return found
    raise ConfigError(
        f"gait file {str(path)!r} is not found from the current directory or among the "
        "shipped gaits",
        "pass gait_file= an existing gait JSON, e.g. a table made by search",
    )


def gravity_roll_pitch(quat: np.ndarray, up: np.ndarray) -> Tuple[float, float]:
    """Roll and pitch (rad) of a (w, x, y, z) body quaternion relative to ``up``.

    What an IMU reports: its attitude against gravity (``up`` = -gravity / |g|, in the
    simulation's frame), not against the floor. On flat ground (up = z) these are the
    ZYX Euler roll and pitch of ``quat``.
    """
    # u = R(quat)ᵀ·up, the up direction in the body frame, in plain floats (the env asks
    # every tick): R's columns in mju_quat2Mat's own terms (w² + x² - y² - z², ...)
    w, x, y, z = (float(v) for v in quat)
    a, b, c = (float(v) for v in up)
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    wx, wy, wz, xy, xz, yz = w * x, w * y, w * z, x * y, x * z, y * z
    u = (
        (ww + xx - yy - zz) * a + 2 * (xy + wz) * b + 2 * (xz - wy) * c,
        2 * (xy - wz) * a + (ww - xx + yy - zz) * b + 2 * (yz + wx) * c,
        2 * (xz + wy) * a + 2 * (yz - wx) * b + (ww - xx - yy + zz) * c,
    )
    roll = math.atan2(u[1], u[2])
    pitch = math.atan2(-u[0], math.hypot(u[1], u[2]))
    return roll, pitch


@dataclasses.dataclass(frozen=True)
class ResidualTask:
    """The trajectory generator, the action on it, what the wire reads, the episode.

    Attributes:
        gait_file: the TG's gait file (see the env's Arguments).
        residual_mm: bound of the foot residual on x, y, z, mm (0 drops the axis).
        phase_rate_range: bound of the phase-rate change (0: no such action).
        obs_latency_ticks: ticks between a reading and the driver having it.
        servo_readback: observe the twelve servo angles too.
        max_duration_s: episode length, s.
    """

    gait_file: str = "configs/gaits/fast.json"
    residual_mm: Tuple[float, float, float] = (10.0, 5.0, 10.0)
    phase_rate_range: float = 0.25
    obs_latency_ticks: int = 1
    servo_readback: bool = False
    max_duration_s: float = 8.0


@dataclasses.dataclass(frozen=True)
class ResidualReward:
    """The residual env's own reward terms (per tick) and its speed average.

    Attributes:
        tilt_weight: w_t, 1/rad².
        action_rate_weight: w_a, per squared action change (mean over k).
        speed_window_s: time constant of the speed and margin averages, s.
    """

    tilt_weight: float = 1.0
    action_rate_weight: float = 0.01
    speed_window_s: float = 0.6

    def __post_init__(self) -> None:
        for name in ("tilt_weight", "action_rate_weight", "speed_window_s"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def weights(self) -> Tuple[float, float]:
        """w_t and w_a."""
        return self.tilt_weight, self.action_rate_weight


@dataclasses.dataclass(frozen=True)
class DisturbedWorlds:
    """Whether each episode draws a disturbed world, and from which ranges.

    Attributes:
        disturb: draw a disturbed world every episode.
        disturbances: the ranges (DisturbanceRanges or a mapping of its fields; None:
            the defaults).
    """

    disturb: bool = False
    disturbances: Optional[randomization.DisturbanceRanges] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "disturb", bool(self.disturb))


@dataclasses.dataclass(frozen=True)
class ResidualSettings(EnvSettings):
    """DogzillaResidual-v0's settings: the shared groups (a 40 ms latency, a per-tick
    stability weight), V_ref and the velocity term, its task, its reward, its worlds."""

    timing: Timing = Timing(latency_s=0.040)
    stability: StabilityReward = StabilityReward(stability_weight=50.0)
    speed: SpeedReward = SpeedReward(velocity_weight=20.0)
    task: ResidualTask = ResidualTask()
    reward: ResidualReward = ResidualReward()
    worlds: DisturbedWorlds = DisturbedWorlds()


class DogzillaResidualEnv(EnvCore):
    """Residual control of the DOGZILLA S1 (MuJoCo) on a tuned gait, one step per control tick.

    A gait file's row at the commanded speed (``gait_file``; the row nearest V_ref) is the
    trajectory generator (TG): its step-function foot targets (thesis eqs. 29-31) at the
    current phase. Every control tick (``control_period_s``, the rate deploy streams at)
    the policy adds bounded residuals to the four foot targets and may change how fast
    the phase advances; the feet are clipped into LEG_LIMIT, turned into joint targets by
    closed-form IK (what the robot's firmware does) and held for the tick. The
    observation holds only what the driver reads through the wire at that rate, as late
    as the wire delivers it (:mod:`dogzilla_gait.policies.residual_obs` builds it, here
    and on the robot).

    ## Action Space
    ``Box(-1, 1, (k,))`` mapped linearly (:mod:`dogzilla_gait.policies.residual`): for
    each leg (FL, FR, RL, RR) and each axis with a non-zero bound in ``residual_mm``
    (default x ±10, y ±5, z ±10 mm, vendor leg frame, z down) a residual
    ``<leg>_d<axis>_mm``, then ``phase_rate`` in ±``phase_rate_range`` (default ±0.25):
    the phase advances ``tick / T · (1 + phase_rate)`` per tick. Default k = 13.

    ## Observation Space
    ``Box(-10, 10, (7 + k [+ 12],))``, scaled (table in
    :mod:`dogzilla_gait.policies.residual_obs`): IMU roll and pitch against gravity
    (rad / 0.5; float32 degrees as the registers give them, ``obs_latency_ticks`` ticks
    late), their rates from differences of consecutive readings (rad/s / 2), V_ref
    (m/s / 0.2), sin and cos of 2π·phase, the previous action, and with
    ``servo_readback`` the twelve joint angles (rad, as late as the IMU). Nothing
    privileged: no true speed, no margin, no contacts.

    ## Rewards
    Per tick, with δv = V_ref - v̄ (v̄: exponential moving average of the forward speed
    with time constant ``speed_window_s``, m/s; δv clipped to ±``speed_error_clip_mps``),
    θ the tilt of the body's up axis from the floor normal (rad, at the tick's end) and
    Δa the change of action since the last tick::

        reward = -(w_v·δv² + w_t·θ² + w_a·mean Δa²) - [cycle end] n·w_s·δs²

    The stability term is thesis eq. 34's, once per TG cycle: at the tick that
    completes a cycle (the phase passes a whole number; and at truncation for the part
    cycle), δs = S_ref - S_average, S the static stability margin (thesis §2.2) sampled
    at every tick of that cycle (50 Hz), from the centre of mass and the feet in contact,
    both projected along gravity, clipped into [``margin_floor_m``, ``margin_ceiling_m``];
    it is charged once for the cycle's n ticks, so it weighs like a per-tick term. (One
    margin computation per cycle, the physics steps of a tick in one ``mj_step`` call:
    the env stays fast. Sensors are read as the tick's last physics step computed them,
    2 ms before its end.)

    The clips bound one tick's cost by W = w_v·clip² + w_t·(fall tilt)² + 4·w_a +
    n_max·w_s·max(S_ref - floor, ceiling - S_ref)², n_max the most ticks one cycle can
    take (``worst_tick_cost``). Falling never pays, as in DogzillaGait-v1: a tick that
    ends the episode (a fall or an unstable simulation) costs W for itself,
    ``fall_penalty`` once and W for every tick up to the episode's end that it cuts off,
    so any episode that falls returns less (by at least ``fall_penalty``) than any that
    stays up from the same state. The weighted terms are in ``info`` as
    ``reward_velocity``, ``reward_stability``, ``reward_tilt``, ``reward_action_rate``,
    ``reward_fall`` and ``reward_termination``; the reward is their sum.

    ## Starting State
    The ``home`` keyframe held for ``settle_s``, the TG at phase 0. With ``randomize`` the
    model's friction, masses, servo gains and latency are drawn per episode; with
    ``disturb`` a world (:mod:`dogzilla_gait.envs.randomization`: slope, pushes, payload,
    floor friction, battery sag, 40-100 ms latency) is drawn too. ``reset(options=
    {"world": NAME})`` puts the robot into one of the named held-out worlds
    (``HELD_OUT_WORLDS``), drawn from that world's own seed; ``{"target_speed_mps": V}``
    fixes V_ref; ``{"initial_roll_deg": A}`` rolls the base by A degrees before settling
    (a robot put down on its side).

    ## Episode End
    Terminates when the robot falls (tilt from the floor normal above ``fall_tilt_deg``,
    or base below ``min_base_height_m``) or the simulation goes unstable (NaN, a MuJoCo
    warning; ``info["termination_reason"]`` says which), charged as in Rewards.
    Truncates after ``max_duration_s`` (``max_ticks`` ticks).

    ## Arguments
    Units in the names. Configs and ``gymnasium.make("DogzillaResidual-v0", **kwargs)``
    take the same keys: the fields of :class:`ResidualSettings`' groups, kept grouped as
    ``settings``.

    Args:
        gait_file: the TG's gait file (a path from the current directory, or else one
            relative to the checkout such as ``configs/gaits/fast.json``; ConfigError when
            neither exists); its row nearest V_ref is used.
        target_speed_mps: V_ref, m/s.
        target_speed_range_mps: if given, V_ref is drawn uniformly from it every reset.
        residual_mm: bound of the foot residual on x, y, z, mm (0 drops the axis).
        phase_rate_range: bound of the phase-rate change (0: no such action).
        control_period_s: the control tick, s (deploy's sample period).
        obs_latency_ticks: ticks between a reading and the driver having it.
        servo_readback: observe the twelve servo angles too (rad, as late as the IMU).
        max_duration_s: episode length, s.
        settle_s: standing time after reset, s.
        stability_ref_m: S_ref, m.
        velocity_weight: w_v, per tick, 1/(m/s)².
        stability_weight: w_s, per tick, 1/m².
        tilt_weight: w_t, per tick, 1/rad².
        action_rate_weight: w_a, per tick (per squared action change, mean over k).
        fall_penalty: charged once on a fall or blow-up (> 0), on top of the cut-off ticks.
        speed_window_s: time constant of the speed and margin averages, s.
        speed_error_clip_mps: |δv| is clipped to this, m/s.
        margin_floor_m: margins below this are clipped, m.
        margin_ceiling_m: margins above this are clipped, m.
        fall_tilt_deg: tilt from the floor normal that counts as a fall, degrees.
        min_base_height_m: base height below which the robot has fallen, m.
        latency_s: command latency without randomisation or disturbance, s.
        randomize: draw friction, masses, servo gains and latency every episode.
        randomize_options: the ranges for ``randomize`` (a SimOptions or its fields).
        disturb: draw a disturbed world every episode.
        disturbances: the ranges for ``disturb`` (DisturbanceRanges or its fields;
            default: slopes ±6°, pushes up to 0.1 N·s, payload 0-150 g, floor friction
            0.4-1.2, battery sag 0-15 %, latency 40-100 ms).
        physics_timestep_s: physics timestep, s (None: the model's 2 ms).
    """

    metadata = {"render_modes": [], "render_fps": 50}
    env_id = RESIDUAL_ENV_ID
    acts_every = "control_tick"

    @keyword_init(ResidualSettings)
    def __init__(self, s: ResidualSettings) -> None:
        """Load the TG and build the model from the settings (the keywords, grouped)."""
        self._init_core(s)
        task, reward = s.task, s.reward
        self.gait_path = resolve_gait_path(task.gait_file)
        self.gait: GaitFile = load_gait_file(self.gait_path)
        self._init_actions(task.residual_mm, task.phase_rate_range)
        for _speed, row in self.gait.per_speed or ((None, self.gait.params),):
            check_samples_per_cycle(row, self.control_period_s, f"{self.gait_path} TG")
        ticks = task.obs_latency_ticks
        if isinstance(ticks, bool) or ticks < 0:
            raise ConfigError(f"obs_latency_ticks = {ticks} is negative", "use 0-5")
        self.obs_latency_ticks = int(ticks)
        self.servo_readback = bool(task.servo_readback)
        self.max_duration_s = float(task.max_duration_s)
        self.tilt_weight = reward.tilt_weight
        self.action_rate_weight = reward.action_rate_weight
        self.speed_window_s = reward.speed_window_s
        weights = (self.velocity_weight, self.stability_weight, *reward.weights)
        if min(weights) < 0.0 or not self.fall_penalty > 0.0 or not self.speed_window_s > 0.0:
            raise ConfigError(
                "reward weights must be >= 0, fall_penalty and speed_window_s > 0",
                "use e.g. the defaults of DogzillaResidualEnv",
            )
        self.disturb = s.worlds.disturb
        drawn = s.worlds.disturbances
        self.disturbances = (
            randomization.DisturbanceRanges() if drawn is None else randomization.ranges_from(drawn)
        )
        self._build_model(physics.PhysicsSettings(s.timing.physics_timestep_s, None, None))
        self._init_ticks()
        n_obs = len(residual_obs.observation_layout(self.actions.names, self.servo_readback))
        self.observation_space = spaces.Box(
            -residual_obs.OBS_BOUND, residual_obs.OBS_BOUND, shape=(n_obs,), dtype=np.float32
        )
        self._alpha = min(1.0, self.control_period_s / self.speed_window_s)
        self.last_rollout: Optional[Dict[str, np.ndarray]] = None
        self._start_episode_state()

    def _init_actions(self, residual_mm: Tuple[float, float, float], phase_rate: float) -> None:
        """The action's bounds checked; its map and space."""
        residual_mm = tuple(float(v) for v in residual_mm)
        if len(residual_mm) != 3 or not all(0.0 <= v <= 20.0 for v in residual_mm):
            raise ConfigError(
                f"residual_mm = {residual_mm} must be three bounds in [0, 20] mm",
                "e.g. residual_mm: [10, 5, 10]",
            )
        if not 0.0 <= phase_rate < 1.0:
            raise ConfigError(
                f"phase_rate_range = {phase_rate} is outside [0, 1)",
                "e.g. 0.25 (the phase may run 25 % faster or slower)",
            )
        self.actions = residual_policy.ResidualAction(residual_mm, phase_rate)
        if self.actions.size == 0:
            raise ConfigError("the action is empty", "give a residual bound or a phase_rate_range")
        self.residual_mm = residual_mm
        self.phase_rate_range = float(phase_rate)
        k = self.actions.size
        self.action_space = spaces.Box(-1.0, 1.0, shape=(k,), dtype=np.float32)

    def _init_ticks(self) -> None:
        """Physics steps per tick and ticks per episode; the ids the ticks read."""
        self.substeps = int(round(self.control_period_s / self.dt))
        if self.substeps < 1 or abs(self.substeps * self.dt - self.control_period_s) > 1e-9:
            raise ConfigError(
                f"control_period_s = {self.control_period_s} is not a whole number of "
                f"{self.dt:g} s physics steps",
                f"use a multiple of {self.dt:g} s, e.g. 0.02",
            )
        self.max_ticks = max(1, int(round(self.max_duration_s / self.control_period_s)))
        self.world_ids = randomization.WorldIds.lookup(self.model)
        self._ids = constants.lookup_ids(self.model)
        self._joint_pos_adr = self._ids.joint_pos_adr
        self._imu_quat = self._ids.sensors[constants.IMU_QUAT_SENSOR]
        self._up_z_col = self._ids.sensors[sim.BASE_ZAXIS_SENSOR].start + 2

    # ------------------------------------------------------------------ layouts
    @property
    def observation_fields(self) -> Tuple[ObsField, ...]:
        """The observation layout, entry by entry (nothing privileged)."""
        layout = residual_obs.observation_layout(self.actions.names, self.servo_readback)
        return tuple(ObsField(name, unit, scale, False) for name, unit, scale in layout)

    @property
    def action_fields(self) -> Tuple[str, ...]:
        """Names of the action components."""
        return self.actions.names

    def policy_layout(self) -> Dict[str, Any]:
        """What an exported policy of this env must carry (env id, layouts, period, TG)."""
        return base.policy_layout(
            self,
            self.actions.layout,
            {"latency_ticks": self.obs_latency_ticks},
            trajectory_generator=self.gait.to_dict(),
        )

    @property
    def max_cycle_ticks(self) -> int:
        """The most ticks one TG cycle can take (its period at the slowest phase rate)."""
        slowest = 1.0 - self.phase_rate_range
        periods = [row.period_s for _, row in self.gait.per_speed] or [self.gait.params.period_s]
        return int(math.ceil(max(periods) / (self.control_period_s * slowest))) + 1

    @property
    def worst_tick_cost(self) -> float:
        """W: the most one tick can cost without falling (see Rewards)."""
        return float(sum(self._worst_terms().values()))

    def _worst_terms(self) -> Dict[str, float]:
        return {
            "velocity": self.velocity_weight * self.speed_error_clip_mps**2,
            "stability": (
                self.stability_weight * self.worst_margin_error_m**2 * self.max_cycle_ticks
            ),
            "tilt": self.tilt_weight * math.radians(self.fall_tilt_deg) ** 2,
            "action_rate": self.action_rate_weight * 4.0,
        }

    # ------------------------------------------------------------------ episodes
    def _start_episode_state(self) -> None:
        self._tick = 0
        self.phase = 0.0
        self.params = self.gait.params_for_speed(self.target_speed)
        self._table = residual_policy.trajectory_table(self.params)
        self._prev_action = np.zeros(self.actions.size, dtype=np.float32)
        self._speed_avg = 0.0
        self._latency_steps = int(round(self.world.latency_s / self.dt))
        # Command targets in flight: the newest last; a tick reads two of them (latency).
        self._in_flight = [self.sim.home_ctrl.copy()] * (self._latency_steps // self.substeps + 2)
        self._pushes = {tick: (jx, jy) for tick, jx, jy in self.world.pushes}
        gravity = np.array(self.model.opt.gravity)
        self._up = -gravity / np.linalg.norm(gravity)
        self._gravity_shift = gravity[:2] / gravity[2]  # xy per metre of height, along gravity
        self._cycle_rows = np.empty((self.max_cycle_ticks, self.model.nsensordata))
        self._cycle_fill = 0
        self._cycle_ticks = 0
        self._warnings = self.sim.warning_counts(self.data)

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Stand the robot at ``home`` (in this episode's world); the first observation."""
        super().reset(seed=seed)
        options = dict(options or {})
        self._draw_target_speed(options)
        world = options.get("world")  # a held-out world by name, else this env's draw
        drawn = self.disturbances if self.disturb else None
        self._draw_model(str(world) if world is not None else drawn, self.max_duration_s)
        self._start_episode_state()
        self.sim.reset_home(self.model, self.data)
        if options.get("initial_roll_deg"):
            half = math.radians(float(options["initial_roll_deg"])) / 2.0
            self.data.qpos[3:7] = [math.cos(half), math.sin(half), 0.0, 0.0]
            self.data.qpos[2] += 0.05  # clear of the floor
            mujoco.mj_forward(self.model, self.data)
        settle = max(1, int(round(self.settle_s / self.dt)))
        rows = np.empty((settle, self.model.nsensordata))
        for i in range(settle):
            mujoco.mj_step(self.model, self.data)
            rows[i] = self.data.sensordata
        self.last_rollout = {"ctrl": np.repeat(self.sim.home_ctrl[None], settle, axis=0)}
        reading = self._reading()
        self._delay = residual_obs.WireDelay(self.obs_latency_ticks, reading)
        self._seen = reading  # what the driver has now (delayed), and before it
        self._seen_before = reading
        info = {
            "target_speed_mps": self.target_speed,
            "tg_params": self.params.to_dict(),
            "world": self.world.to_dict(),
            "randomization": self.episode_randomization,
        }
        return self._observation(), info

    # ------------------------------------------------------------------ one tick
    def tick_targets(self, action: np.ndarray) -> Tuple[np.ndarray, np.ndarray, float]:
        """Feet (4, 3) mm, joint targets (12,) rad and phase-rate change of one action."""
        residual, rate = self.actions.split(action)
        feet = residual_policy.residual_feet(
            residual_policy.table_feet(self._table, self.phase), residual
        )
        q, _ = joint_angles_all(leg_frame_to_body(feet), return_mask=True)
        q = np.minimum(np.maximum(q, JOINT_LIMITS_RAD[:, 0]), JOINT_LIMITS_RAD[:, 1])
        return feet, q.reshape(-1), rate

    def step(self, action: np.ndarray):
        """One control tick: residual targets sent, ``control_period_s`` of physics."""
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        a = np.minimum(np.maximum(a, -1.0), 1.0)
        feet, q, rate = self.tick_targets(a)
        self._in_flight = self._in_flight[1:] + [q]
        push = self._pushes.get(self._tick)
        if push is not None:
            self.apply_push(*push)
        speed, tilt_sq, tilt_max = self._run_tick()
        self._tick += 1
        old_phase = self.phase
        self.phase = residual_policy.advance_phase(
            self.phase, self.control_period_s, self.params.period_s, rate
        )
        change = a - self._prev_action
        action_change = float(change @ change) / len(change)
        self._prev_action = a
        info: Dict[str, Any] = {"tick": self._tick, "phase": self.phase, "feet_mm": feet}
        if push is not None:
            info["push_ns"] = push
        unstable = self._instability()
        fell = bool(unstable) or self._fell(tilt_max, self.data.qpos[2])
        if fell:
            info["termination_reason"] = unstable or "fall"
            terms = self.reward_terms(ended=True)
        else:
            self._speed_avg += self._alpha * (speed - self._speed_avg)
            cycle_done = math.floor(self.phase) > math.floor(old_phase)
            truncated = self._tick >= self.max_ticks
            margin = self._close_cycle() if (cycle_done or truncated) else None
            terms = self.reward_terms(self._speed_avg, tilt_sq, action_change, margin)
            info.update(
                {
                    "speed_mps": speed,
                    "speed_avg_mps": self._speed_avg,
                    "tilt_max_deg": tilt_max,
                    "base_height_m": float(self.data.qpos[2]),
                }
            )
            if margin is not None:
                info["cycle_margin_mean_clipped_m"] = margin[0]
                info["cycle_ticks"] = margin[1]
        reward = self._reward_into(info, terms)
        info["fell"] = fell
        if unstable:  # the state is not to be trusted: the driver saw its last good reading
            return np.nan_to_num(self._observation()), reward, True, False, info
        reading = self._reading()
        self._seen_before = self._seen
        self._seen = self._delay.push(reading)
        done = self._tick >= self.max_ticks
        return self._observation(), reward, fell, done and not fell, info

    def apply_push(self, jx_ns: float, jy_ns: float) -> None:
        """A horizontal impulse (N·s) on the robot, now (:func:`randomization.apply_push`)."""
        randomization.apply_push(self.model, self.data, jx_ns, jy_ns)

    def _run_tick(self) -> Tuple[float, float, float]:
        """``substeps`` physics steps (the command in force follows the latency).

        Returns the tick's forward speed (m/s), squared tilt at its end (rad², clipped at
        the fall tilt) and that tilt (degrees); the end-of-tick sensor row goes to the
        cycle's buffer. The margin and the tilt are sampled once per tick (50 Hz), as the
        last physics step computed its sensors (one step, 2 ms, before the tick's end):
        the steps in between run in one ``mj_step`` call.
        """
        m, d = self.model, self.data
        n = self.substeps
        # With latency L = q·n + r steps, this tick's first r steps still get the target of
        # tick t - q - 1, the rest that of tick t - q (newest last in _in_flight).
        q_ticks, r = divmod(self._latency_steps, n)
        older = self._in_flight[-q_ticks - 2]
        newer = self._in_flight[-q_ticks - 1]
        x0, y0, _, w, x, y, z = d.qpos[:7].tolist()
        yaw = sim.heading_rad(w, x, y, z)
        if r:
            d.ctrl[:] = older
            mujoco.mj_step(m, d, r)
        d.ctrl[:] = newer
        mujoco.mj_step(m, d, n - r)
        fill = self._cycle_fill
        if fill == len(self._cycle_rows):  # a cycle longer than planned: keep its tail
            self._cycle_rows[:-1] = self._cycle_rows[1:]
            fill -= 1
        row = self._cycle_rows[fill]
        row[:] = d.sensordata
        self._cycle_fill = fill + 1
        self._cycle_ticks += 1
        ctrl = np.empty((n, len(newer)))
        ctrl[:r] = older
        ctrl[r:] = newer
        self.last_rollout = {"ctrl": ctrl}
        x1, y1 = d.qpos[:2].tolist()
        forward = (x1 - x0) * math.cos(yaw) + (y1 - y0) * math.sin(yaw)
        tilt = math.acos(min(max(float(row[self._up_z_col]), -1.0), 1.0))
        clipped = min(tilt, math.radians(self.fall_tilt_deg))
        return float(forward) / self.control_period_s, clipped * clipped, math.degrees(tilt)

    def _instability(self) -> Optional[str]:
        before = self._warnings
        self._warnings = self.sim.warning_counts(self.data)
        d = self.data
        # plain Python first (a finite sum proves every entry finite; an overflowing one
        # only sends the check the long way)
        if self._warnings.tolist() == before.tolist() and math.isfinite(
            sum(d.qpos.tolist()) + sum(d.qvel.tolist())
        ):
            return None
        state = np.concatenate([d.qpos, d.qvel])[None]
        return self.sim.instability(d, before, state)

    def _close_cycle(self) -> Tuple[float, int]:
        """The clipped static margin averaged over the cycle's physics steps (m), and its
        number of ticks; the buffer starts the next cycle."""
        s = self.sim.unpack(self._cycle_rows[: self._cycle_fill])
        shift = self._gravity_shift  # project along gravity: on a slope the COM moves downhill
        com = s["com"][:, :2] - s["com"][:, 2:3] * shift
        feet = s["feet"][..., :2] - s["feet"][..., 2:3] * shift
        margins = static_stability_margin(com, feet, s["contacts"])
        mean = float(np.mean(np.clip(margins, self.margin_floor_m, self.margin_ceiling_m)))
        ticks = self._cycle_ticks
        self._cycle_fill = 0
        self._cycle_ticks = 0
        return mean, ticks

    def reward_terms(
        self,
        speed_avg_mps: float = 0.0,
        tilt_sq_rad2: float = 0.0,
        action_change: float = 0.0,
        cycle_margin: Optional[Tuple[float, int]] = None,
        ended: bool = False,
    ) -> Dict[str, float]:
        """The weighted reward terms of one tick (see Rewards); reward = their sum.

        ``cycle_margin`` = (the cycle's mean clipped margin m, its ticks) at a cycle's end;
        ``ended`` (a fall or blow-up) charges the worst tick, the penalty and the cut-off.
        """
        if ended:
            return ended_terms(self._worst_terms(), self.fall_penalty, self.max_ticks - self._tick)
        clip = self.speed_error_clip_mps
        dv = min(max(self.target_speed - speed_avg_mps, -clip), clip)
        stability = 0.0
        if cycle_margin is not None:
            ds = self.stability_ref_m - cycle_margin[0]
            stability = -self.stability_weight * ds * ds * cycle_margin[1]
        return {
            "velocity": -self.velocity_weight * dv * dv,
            "stability": stability,
            "tilt": -self.tilt_weight * tilt_sq_rad2,
            "action_rate": -self.action_rate_weight * action_change,
            "fall": 0.0,
            "termination": 0.0,
        }

    # ------------------------------------------------------------------ what the wire reads
    def _reading(self) -> np.ndarray:
        """This instant's readings as the registers give them: roll, pitch (float32 deg)
        against gravity, then the twelve servo angles (rad)."""
        sensors = self.data.sensordata
        roll, pitch = gravity_roll_pitch(sensors[self._imu_quat], self._up)
        reading = np.empty(2 + len(self._joint_pos_adr))
        reading[0] = np.float32(math.degrees(roll))  # the register's float32, exactly
        reading[1] = np.float32(math.degrees(pitch))
        reading[2:] = sensors[self._joint_pos_adr]
        return reading

    def imu_deg(self) -> np.ndarray:
        """Roll and pitch against gravity (deg) as the IMU reads them now (not delayed)."""
        return self._reading()[:2]

    def _observation(self) -> np.ndarray:
        seen = self._seen
        return residual_obs.residual_observation(
            seen[:2],
            self._seen_before[:2],
            self.control_period_s,
            self.target_speed,
            self.phase,
            self._prev_action,
            seen[2:] if self.servo_readback else None,
        )
