"""``DogzillaGait-v1``: step-function gait parameters in, the thesis' cost out."""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Optional, Tuple

import mujoco
import numpy as np
from gymnasium import spaces

from dogzilla_gait.envs import ENV_ID, base, physics, randomization, realism, servo_ctrl, sim
from dogzilla_gait.envs.base import EnvCore
from dogzilla_gait.envs.gait_render import TrackingRender
from dogzilla_gait.envs.gait_reward import CycleReward
from dogzilla_gait.envs.gait_rollout import CycleMetrics, cycle_joint_targets, cycle_metrics
from dogzilla_gait.envs.gait_spaces import (
    ACTION_RANGES,
    DEFAULT_ACTION_FIELDS,
    OBS_BOUND,
    OBS_FIELDS,
    ActionMap,
    ObsField,
)
from dogzilla_gait.envs.settings import (
    CycleEnvSettings,
    Render,
    SpeedReward,
    keyword_init,
)
from dogzilla_gait.policies.gait import GaitParams, check_samples_per_cycle

__all__ = ["DogzillaGaitEnv", "GaitSettings"]


@dataclasses.dataclass(frozen=True)
class CycleTask:
    """What the action of a gait-cycle env sets, and how long its episodes run.

    Attributes:
        action_fields: the parameters the action sets, in order (see Action Space).
        max_cycles: episode length in cycles.
    """

    action_fields: Tuple[str, ...] = DEFAULT_ACTION_FIELDS
    max_cycles: int = 10


@dataclasses.dataclass(frozen=True)
class GaitSettings(CycleEnvSettings):
    """DogzillaGait-v1's settings: the cycle envs' groups, V_ref and the velocity term,
    the base gait (the parameters the action does not set), the action and the frames."""

    speed: SpeedReward = SpeedReward()
    gait: GaitParams = GaitParams(period_s=0.6)
    task: CycleTask = CycleTask()
    render: Render = Render()


class DogzillaGaitEnv(CycleReward, TrackingRender, EnvCore):
    """Gait-parameter environment of the DOGZILLA S1 (MuJoCo), one step per gait cycle.

    The policy chooses the parameters of the thesis' step-function gait (eqs. 29-31) once per
    cycle; the env turns them into foot targets, joint targets by closed-form IK, and runs
    one cycle of physics. It can change the parameters every cycle, reacting to what it
    observes (the PMTG idea) or settle on one set.

    ## Action Space
    ``Box(-1, 1, (k,))``, mapped linearly to the physical ranges of ``action_fields``
    (default ``xs_mm`` [-35, 5] mm, ``xg_mm`` [-5, 35] mm, ``zm_mm`` [5, 30] mm, ``beta``
    [0.5, 0.9]; ``ys_mm``, ``yg_mm`` [-18, 18] mm, ``zn_mm`` [90, 110] mm and ``period_s``
    [8·control_period_s, 1.2] s can be added). Fields not in the action take the keyword
    values below; the phase order (walk or trot) is the ``phase_order`` keyword.
    Every range lies inside the vendor limits (LEG_LIMIT), so every action is safe.

    ## Observation Space
    ``Box(-10, 10, (8 + k,))``, normalised:

    | idx | observation | unit / scale |
    |---|---|---|
    | 0 | target speed V_ref | m/s / 0.2 |
    | 1 | forward speed over the last cycle (privileged: the robot cannot measure it) | m/s / 0.2 |
    | 2 | mean clipped stability margin, last cycle (privileged: true COM, contacts) | m / 0.05 |
    | 3 | IMU roll at the end of the cycle | rad / 0.5 |
    | 4 | IMU pitch at the end of the cycle | rad / 0.5 |
    | 5-7 | RMS of the IMU gyro (x, y, z) over the cycle | rad/s / 2 |
    | 8.. | the previous action (zeros after reset) | [-1, 1] |

    ## Rewards
    Thesis eqs. 32-34 per cycle, with weights that make both terms matter:
    ``reward = -(w_v·δv² + w_s·δs² + w_r·c)`` with δv = V_ref - V_average (the forward
    speed over the cycle, m/s), δs = S_ref - S_average (the static stability margin, thesis
    §2.2, measured every physics step from the centre of mass and the feet actually in
    contact, clipped into [``margin_floor_m``, ``margin_ceiling_m``], averaged over the
    cycle, m) and, optional (w_r = ``realism_weight`` > 0, off by default), c the realism
    gate's cost (:mod:`dogzilla_gait.envs.realism`: how far the cycle's speed is above
    ``realism_speed_factor`` x the kinematic speed, its contact slip above
    ``realism_slip_mm``, plus 1 for a MuJoCo warning), clipped to ``realism_cost_clip``.
    δv is clipped to ±``speed_error_clip_mps``. The clips bound the cost of one cycle by

        W = w_v·speed_error_clip_mps² + w_s·max(S_ref - margin_floor_m, margin_ceiling_m - S_ref)²
            + w_r·realism_cost_clip

    (``worst_cycle_cost``; 108.1 with the defaults; neither clip binds for a cycle the
    robot walks through). A cycle that ends the episode (a fall or an unstable simulation,
    see Episode End) costs W for itself, ``fall_penalty`` once, and W for every cycle up to
    ``max_cycles`` that it cuts off. So from any state, an episode that falls or blows up
    returns strictly less (by at least ``fall_penalty``) than any episode that stays up
    from that state to ``max_cycles``: falling never pays. The weighted terms are in
    ``info`` as ``reward_velocity``, ``reward_stability``, ``reward_realism``,
    ``reward_fall`` and ``reward_termination`` (the cut-off cycles); the reward is their
    sum.

    ## Starting State
    The ``home`` keyframe (feet 105 mm below the thigh joints), held for ``settle_s``; with
    ``randomize`` the model's friction, masses, servo gains and command latency are drawn
    anew each episode from the seeded generator.

    ## Episode End
    Terminates when the robot falls (tilt above ``fall_tilt_deg`` or base below
    ``min_base_height_m``) or when the simulation goes unstable (NaN or a MuJoCo warning;
    ``info["termination_reason"]`` says which). Both are charged alike: W for the cycle,
    ``fall_penalty``, and W for each of the ``max_cycles - cycle`` cycles cut off (see
    Rewards). Truncates after ``max_cycles`` cycles.

    ## Measurements in ``info``
    ``margin_mean_m`` and ``margin_min_m`` are the unclipped static stability margin over
    the physics steps with at least one foot on the ground (``airborne_fraction`` is the
    share of steps with none); ``margin_mean_clipped_m`` is the clipped mean the reward
    and the observation use. ``contact_slip_mm`` is how far the feet slide at their
    contact points, per foot and cycle (mm): the tangential velocity of the material point
    of each foot sphere touching the floor, integrated over the steps the foot is in
    contact (rolling and pivoting do not count; see ``sim.contact_slip_m``).

    ## Arguments
    Every tunable is a typed keyword with a default, so configs and
    ``gymnasium.make("DogzillaGait-v1", **kwargs)`` take the same keys. They are the
    fields of :class:`GaitSettings`' groups (:mod:`~dogzilla_gait.envs.settings`); the
    env keeps them grouped as ``settings`` and the core's as attributes of the same names.

    Args:
        target_speed_mps: V_ref, forward speed to track, m/s.
        target_speed_range_mps: if given, V_ref is drawn uniformly from it every reset.
        stability_ref_m: S_ref, the reference static stability margin, m.
        velocity_weight: w_v, 1/(m/s)²: a 0.05 m/s error costs 1 by default.
        stability_weight: w_s, 1/m²: a 30 mm margin error costs 0.9 by default.
        fall_penalty: subtracted once when the robot falls or the simulation goes
            unstable, on top of the cut-off cycles (see Rewards); > 0 makes falling
            strictly worse than the worst standing episode.
        realism_weight: w_r, weight of the realism term (0: off).
        realism_speed_factor: the gate's limit on measured / kinematic speed.
        realism_slip_mm: the gate's limit on contact slip per stance, mm.
        realism_cost_clip: the realism cost of one cycle is clipped to this (bounds W).
        action_fields: gait parameters the action sets, in order (see Action Space).
        xs_mm: Xs when not in the action, mm (leg frame).
        xg_mm: Xg when not in the action, mm.
        ys_mm: Ys when not in the action, mm.
        yg_mm: Yg when not in the action, mm.
        zn_mm: stance height Zn when not in the action, mm below the thigh joint.
        zm_mm: step height Zm when not in the action, mm (> 0 lifts).
        beta: duty factor when not in the action.
        period_s: cycle period T when not in the action, s.
        gait: ``"continuous"`` or ``"discontinuous"``.
        shape: transfer path, ``"rectangle"`` (thesis eqs. 29-31) or ``"ellipse"``.
        phase_order: ``"walk"`` (thesis eqs. 24-27) or ``"trot"`` (diagonal pairs).
        control_period_s: how often a new joint target is sent (zero-order hold), s.
        max_cycles: episode length in cycles.
        settle_s: standing time after reset before the first cycle, s.
        fall_tilt_deg: tilt of the body's up axis that counts as a fall, degrees.
        min_base_height_m: base height below which the robot has fallen, m.
        margin_floor_m: stability margins below this are clipped before averaging for
            the reward and the observation, m.
        margin_ceiling_m: margins above this are clipped likewise, m (bounds the
            stability cost; the S1's feet cannot make a margin this large).
        speed_error_clip_mps: |δv| is clipped to this in the reward, m/s (bounds the
            velocity cost; V_ref is at most 0.5 m/s).
        latency_s: command latency (targets reach the servos this late), s.
        servo_speed_limit_radps: limit on how fast targets may change, rad/s (None: no
            limit beyond the servo model's own).
        randomize: draw friction, masses, servo gains and latency anew every episode.
        randomize_options: the ranges ``randomize`` draws from (its ``*_range*``
            fields; the others are ignored here), or a mapping of its fields.
            Default: ``SimOptions()``'s ranges, whose latency is 20-80 ms; pass
            ``latency_range_s=(0.040, 0.100)`` for the 40-100 ms quoted for XGO-class
            robots.
        physics_timestep_s: physics timestep, s (None: the model's 2 ms, or
            ``randomize_options.physics_timestep_s`` if that is set).
        impratio: MuJoCo's frictional/normal impedance ratio (None: the model's 100).
        foot_radius_mm: radius of the foot collision spheres, mm (None: the model's 6).
        render_mode: ``"rgb_array"`` or None.
        render_width: frame width, pixels.
        render_height: frame height, pixels.
        render_quality: ``"full"`` (shadows and floor reflections) or ``"fast"``
            (neither: about 4x faster on Mesa's software renderer).
        calibration: a robot's calibration (a file path or a ``Calibration``): the
            model is built for its geometry and servos; its servo delay (the largest
            of the joint kinds) adds to ``latency_s``, its speed limit replaces a
            ``servo_speed_limit_radps`` of None, and its deadband shapes the targets.
            Domain randomisation draws around the calibrated model: kp and kv
            scale its gains, and the latency range moves by its delay minus the
            nominal servo's 40 ms.
        disturbances: disturbed worlds (:mod:`~dogzilla_gait.envs.randomization`): None
            (none), a held-out world's name (that world every episode) or ranges (one
            world drawn per episode); a push lands at the start of the cycle it falls in.

    ## Version History
    - v1: a cycle that ends the episode is charged W, ``fall_penalty`` and W per cut-off
      cycle, so falling never pays.
    - v0: a fall cost ``fall_penalty`` once.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    env_id = ENV_ID
    acts_every = "gait_cycle"

    @keyword_init(GaitSettings)
    def __init__(self, s: GaitSettings) -> None:
        """Create the environment from its settings (:func:`keyword_init` groups the
        keywords, the class docstring's Arguments)."""
        self._init_core(s)
        self._init_render(s.render)
        self._actions = ActionMap(s.task.action_fields, self.control_period_s)
        self.action_fields = self._actions.fields
        gate = s.realism
        self.realism_weight = gate.realism_weight
        self.realism_limits = realism.RealismLimits(gate.realism_speed_factor, gate.realism_slip_mm)
        self.realism_cost_clip = gate.realism_cost_clip
        self.check_reward_settings()
        self.base_params = s.gait
        self.max_cycles = int(s.task.max_cycles)
        self._calibrate(s.robot.calibration, s.robot.servo_speed_limit_radps)
        self.disturbances = s.disturbances.disturbances
        timestep_s = s.timing.physics_timestep_s
        options = s.randomization.randomize_options
        if timestep_s is None and options is not None:
            timestep_s = options.physics_timestep_s
        settings = physics.PhysicsSettings(timestep_s, s.robot.impratio, s.robot.foot_radius_mm)
        self._build_model(settings, self.calibration, payload=self.disturbances is not None)

        k = len(self.action_fields)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(k,), dtype=np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(8 + k,), dtype=np.float32)
        self.last_rollout: Optional[Dict[str, np.ndarray]] = None
        self._reset_episode_state()

    def _init_render(self, render: Render) -> None:
        """The render settings (checked by their group); no renderer until the first frame."""
        self.render_mode = render.render_mode
        self.render_width = render.render_width
        self.render_height = render.render_height
        self.render_quality = render.render_quality
        self._renderer: Optional[mujoco.Renderer] = None
        self._camera: Optional[mujoco.MjvCamera] = None
        self.record_fps: float = 0.0  # > 0: step() also renders frames at this rate
        self.frames: List[np.ndarray] = []

    @property
    def data(self) -> mujoco.MjData:
        """The simulation's ``MjData``: the current state, with everything MuJoCo derives
        from it (positions, contacts, forces, sensors) computed."""
        if self._forward_pending:  # a cycle ended: derive from its last state once
            mujoco.mj_forward(self.model, self._data)
            self._forward_pending = False
        return self._data

    @data.setter
    def data(self, data: mujoco.MjData) -> None:
        self._data = data
        self._forward_pending = False

    @property
    def observation_fields(self) -> Tuple[ObsField, ...]:
        """The observation layout, entry by entry (the previous action last, scale 1)."""
        return self._actions.observation_fields()

    def policy_layout(self) -> Dict[str, Any]:
        """What an exported policy of this env must carry (env id, layouts, period, gait)."""
        actions = [(f, *ACTION_RANGES[f]) for f in self.action_fields]
        return base.policy_layout(self, actions, base_params=self.base_params.to_dict())

    # ------------------------------------------------------------------------------------
    # Action <-> parameters
    # ------------------------------------------------------------------------------------
    def action_to_params(self, action: np.ndarray) -> GaitParams:
        """Map an action in [-1, 1]^k to gait parameters (clipped into the box first)."""
        return self._actions.to_params(action, self.base_params)

    def params_to_action(self, params: GaitParams) -> np.ndarray:
        """Inverse of :meth:`action_to_params` (values outside the box are clipped)."""
        return self._actions.to_action(params)

    # ------------------------------------------------------------------------------------
    # Gymnasium API
    # ------------------------------------------------------------------------------------
    def _reset_episode_state(self) -> None:
        self._cycle = 0
        self._prev_action = np.zeros(len(self.action_fields), dtype=np.float32)
        self._last_metrics: Optional[CycleMetrics] = None
        self._pending_ctrl = np.zeros((0, self.model.nu))
        self._latency_steps = int(round(self.latency_s / self.dt))
        self.episode_randomization: Dict[str, Any] = {}
        self.world = randomization.World(latency_s=self.latency_s)

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Stand the robot at ``home`` and return the first observation."""
        super().reset(seed=seed)
        options = options or {}
        self._reset_episode_state()
        self._draw_target_speed(options)
        if self.randomize or self.disturbances is not None:
            self._draw_model(self.disturbances, self.max_cycles * ACTION_RANGES["period_s"][1])
            self._latency_steps = int(round(self.world.latency_s / self.dt))
            self.close()  # the renderer holds the previous model (and a GL context)
        self.sim.reset_home(self.model, self._data)
        home = self.sim.home_ctrl
        self._pending_ctrl = np.repeat(home[None], self._latency_steps, axis=0)
        settle = np.repeat(home[None], max(1, int(round(self.settle_s / self.dt))), axis=0)
        self._run(settle, measure=False)
        self.frames = []
        info = {"target_speed_mps": self.target_speed, "randomization": self.episode_randomization}
        return self._observation(), info

    def step(self, action: np.ndarray):
        """Run one gait cycle with the parameters the action chooses."""
        params = self.action_to_params(action)
        # np.minimum/np.maximum is np.clip without its Python overhead (once per cycle)
        prev = np.minimum(np.maximum(np.asarray(action, dtype=np.float32).reshape(-1), -1), 1)
        return self._step(params, prev)

    def step_params(self, params: GaitParams):
        """Run one gait cycle with explicit parameters (any valid set, not only the action box).

        The evaluator uses this to replay a gait file; :meth:`step` maps an action to
        parameters and runs the same cycle. Returns the same tuple as :meth:`step`. The
        observation's previous action is :meth:`params_to_action` of ``params``, so a policy
        evaluated through this method sees what it saw in training.
        """
        return self._step(params, self.params_to_action(params))

    def _step(self, params: GaitParams, prev_action: np.ndarray):
        self._prev_action = prev_action
        tick = round((self._data.time - self.settle_s) / self.control_period_s)  # of the cycle
        for push in randomization.pushes_in(
            self.world, tick, tick + params.period_s / self.control_period_s
        ):
            randomization.apply_push(self.model, self._data, *push)
        ctrl, planned_contacts = self._cycle_ctrl(params)
        result = self._run(ctrl)
        self._cycle += 1
        info: Dict[str, Any] = {
            "params": params.to_dict(),
            "target_speed_mps": self.target_speed,
            "kinematic_speed_mps": params.kinematic_speed_mps,
            "cycle": self._cycle,
        }
        if result["unstable"]:
            # The metrics of a blown-up branch cannot be trusted: charged like a fall.
            info["termination_reason"] = result["unstable"]
            reward = self._reward_into(info, self.reward_terms(None, ended=True))
            info["fell"] = True
            return self._observation(), reward, True, False, info
        metrics = result["metrics"]
        self._last_metrics = metrics
        fell = self._fell(metrics.tilt_max_deg, metrics.base_height_min_m)
        reward = self._reward_into(info, self.reward_terms(metrics, ended=fell, params=params))
        info.update(
            {
                "speed_mps": metrics.speed_mps,
                "margin_mean_m": metrics.margin_mean_m,
                "margin_mean_clipped_m": metrics.margin_mean_clipped_m,
                "margin_min_m": metrics.margin_min_m,
                "airborne_fraction": metrics.airborne_fraction,
                "tilt_max_deg": metrics.tilt_max_deg,
                "contact_slip_mm": metrics.contact_slip_mm,
                "energy_j": metrics.energy_j,
                "distance_m": metrics.distance_m,
                "duration_s": metrics.duration_s,
                "fell": fell,
                "planned_contacts": planned_contacts,
            }
        )
        if fell:
            info["termination_reason"] = "fall"
        truncated = self._cycle >= self.max_cycles and not fell
        return self._observation(), reward, bool(fell), bool(truncated), info

    # ------------------------------------------------------------------------------------
    # Simulation of one cycle
    # ------------------------------------------------------------------------------------
    def _cycle_ctrl(self, params: GaitParams) -> Tuple[np.ndarray, np.ndarray]:
        """Joint targets of one cycle at every physics step (zero-order hold), (n, 12)."""
        check_samples_per_cycle(params, self.control_period_s, "env")
        n = max(1, int(round(params.period_s / self.dt)))
        ctrl, contacts = cycle_joint_targets(params, n, self.dt, self.control_period_s)
        start = self._pending_ctrl[-1] if len(self._pending_ctrl) else self._data.ctrl
        if self.servo_speed_limit_radps is not None:
            ctrl = sim.rate_limit(ctrl, self.dt, self.servo_speed_limit_radps, start)
        if self._deadband_rad is not None:
            ctrl = servo_ctrl.deadband_ctrl(ctrl, self._deadband_rad, start)
        return ctrl, contacts

    def _run(self, ctrl: np.ndarray, measure: bool = True) -> Dict[str, Any]:
        """Roll out ``ctrl`` (after latency) from the current state; update the state.

        ``measure``: compute the cycle's metrics (the settle at reset needs none).
        """
        n = len(ctrl)
        if self._latency_steps:
            queue = np.concatenate([self._pending_ctrl, ctrl])
            ctrl, self._pending_ctrl = queue[:n], queue[n:]
        data = self._data
        state0 = self.sim.get_state(self.model, data)
        warnings_before = self.sim.warning_counts(data)
        states, sensors = self.sim.rollout(self.model, data, state0, ctrl)
        # The rollout leaves ``data`` at the last state with the last ctrl; what MuJoCo
        # derives from that state (positions, contacts, sensors) is computed when someone
        # reads ``data``, not every cycle (see the property).
        self._forward_pending = True
        unstable = self.sim.instability(data, warnings_before, states)
        self.last_rollout = {"state": states, "sensordata": sensors, "ctrl": ctrl}
        if self.record_fps > 0:
            self._record_frames(states)
        metrics = None if unstable or not measure else self._metrics(state0, states, sensors)
        return {"unstable": unstable, "metrics": metrics}

    def _metrics(self, state0: np.ndarray, states: np.ndarray, sensors: np.ndarray) -> CycleMetrics:
        return cycle_metrics(
            self.sim, state0, states, sensors, self.dt, self.margin_floor_m, self.margin_ceiling_m
        )

    def _observation(self) -> np.ndarray:
        m = self._last_metrics
        if m is None:
            roll, pitch = self.sim.roll_pitch(self._data.qpos[3:7])
            measured = [0.0, 0.0, roll, pitch, 0.0, 0.0, 0.0]
        else:
            measured = [
                m.speed_mps,
                m.margin_mean_clipped_m,
                m.roll_rad,
                m.pitch_rad,
                *m.gyro_rms_radps,
            ]
        values = [self.target_speed, *measured]
        scaled = [v / f.scale for v, f in zip(values, OBS_FIELDS)] + self._prev_action.tolist()
        # NaN reads as 0 and anything beyond the bound as the bound: a dozen numbers, so
        # plain floats (numpy's per-call cost would be most of the price of every step)
        return np.array(
            [0.0 if v != v else min(max(v, -OBS_BOUND), OBS_BOUND) for v in scaled],
            dtype=np.float32,
        )
