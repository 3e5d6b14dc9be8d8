"""Each episode's world: domain randomisation and disturbances, in one place.

:class:`SimOptions` and :func:`randomize_model` draw the model randomisation (foot friction,
masses, servo gains, latency); :class:`DisturbanceRanges` describes what a world
may do to the robot; :func:`draw_world` draws one :class:`World` from a generator (one
draw per episode, in a fixed order, so a seed gives one world), and :func:`apply_world`
writes it into a model. :data:`HELD_OUT_WORLDS` is the named set of fixed worlds every
method is scored on.

How each disturbance is made:

- slope: the floor stays the plane z = 0 and gravity is tilted instead (equivalent for an
  unbounded plane): a floor rising ``tan(pitch)`` per metre forward and ``tan(roll)`` per
  metre to the left pulls along ``-(tan pitch, tan roll, 1) / |.|``. Positive pitch is
  uphill for a robot walking +x.
- push: an impulse J (N·s, horizontal, random direction) at a random control tick,
  applied as the velocity change J / M of the base's free joint (every body of the tree
  moves with the base, so the robot's momentum changes by exactly J).
- payload: a point mass on a jointless body welded to the base (``env_payload``, zero
  mass in the nominal model) at an offset from the base frame: a lidar or camera mount.
- floor friction: the floor geom gets the higher contact priority, so its sliding
  friction, not the larger of floor and foot, is the contact's.
- battery sag: every actuator's force range shrinks by the drawn fraction.
- latency: the command latency drawn from its own range (replaces the randomisation's).
- rough floor: the floor plane becomes a height field (:func:`~.model.add_rough_floor`,
  built only for disturbances that ask for one) whose heights are redrawn every episode:
  smooth random bumps about 0.1 m across whose peak-to-valley height is the drawn
  ``rough_bump_mm``, flat within 0.15 m of the start (:func:`~.model.rough_floor_heights`).
  Physics reads the heights at every collision, so writing them before the episode is
  enough. Slopes still tilt gravity, so a rough floor can also be a rough slope.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, fields
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import mujoco
import numpy as np

from dogzilla_gait.envs import constants
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs.physics import check_timestep
from dogzilla_gait.errors import ConfigError

Range = Tuple[float, float]
PAYLOAD_BODY = "env_payload"  # added by add_payload_body, not part of the robot's XML
PAYLOAD_RADIUS_M = 0.02  # its inertia: a solid sphere of this radius
MAX_SLOPE_DEG = 20.0
MAX_BATTERY_SAG = 0.5


# ---------------------------------------------------------------------------------------
# Domain randomisation: foot friction, masses, servo gains, latency
# ---------------------------------------------------------------------------------------
def check_range_pair(
    owner: str, name: str, value: Any, minimum: Optional[float] = None
) -> Tuple[float, float]:
    """``value`` as a uniform range ``(low, high)`` of floats, low <= high (and >= minimum).

    Raises:
        ConfigError: not a pair of numbers, or not such a range; names ``owner.name``.
    """
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{owner}.{name} must be a pair (low, high), got {value!r}",
            f"write {name}: [low, high]",
        ) from None
    bound = "low <= high" if minimum is None else f"{minimum:g} <= low <= high"
    floor = -math.inf if minimum is None else minimum
    if not (math.isfinite(low) and math.isfinite(high) and floor <= low <= high):
        raise ConfigError(
            f"{owner}.{name} = ({low}, {high}) is not a range {bound}",
            f"give {name} as [low, high] with {bound}",
        )
    return low, high


_RANGE_FIELDS = (
    "foot_friction_range",
    "mass_scale_range",
    "kp_scale_range",
    "kv_scale_range",
    "latency_range_s",
)


@dataclass(frozen=True)
class SimOptions:
    """Sim-to-real options: command latency, servo speed limit, domain randomisation.

    Without ``randomize`` the env uses the model's nominal values and ``latency_s``; with
    it, :func:`randomize_model` draws a new world per episode from the ranges below (uniform).
    Sources: ``/work/shared/reference/dogzilla-s1.md`` and the model README.

    Attributes:
        latency_s: nominal command latency (s). Bench fit on an XGO-Lite2 servo: 39.9 ms.
        servo_speed_limit_rad_s: slew limit on the commanded angles (rad/s), applied by
            :func:`rate_limit_ctrl`; ``math.inf`` disables it. Servo datasheet: 0.1 s/60°.
        randomize: draw friction, masses, servo gains and latency per episode.
        foot_friction_range: sliding friction coefficient of the rubber feet.
        mass_scale_range: factor on every body's mass and inertia (one draw per body).
        kp_scale_range: factor on each servo's position gain kp (one draw per servo).
        kv_scale_range: factor on each servo's velocity gain kv (one draw per servo).
        latency_range_s: command latency (s); 33-77 ms measured onset, 40-100 ms quoted.
        seed: seed of :meth:`make_rng` (None draws one from the OS).
        physics_timestep_s: physics timestep of the simulation, s (None: the model's).
    """

    latency_s: float = 0.040
    servo_speed_limit_rad_s: float = 10.5
    randomize: bool = False
    foot_friction_range: Range = (0.6, 1.2)
    mass_scale_range: Range = (0.9, 1.1)
    kp_scale_range: Range = (0.8, 1.2)
    kv_scale_range: Range = (0.8, 1.2)
    latency_range_s: Range = (0.020, 0.080)
    seed: Optional[int] = None
    physics_timestep_s: Optional[float] = None

    def __post_init__(self) -> None:
        check_timestep(self.physics_timestep_s, "SimOptions.physics_timestep_s")
        for name in _RANGE_FIELDS:
            pair = check_range_pair("SimOptions", name, getattr(self, name), minimum=0.0)
            object.__setattr__(self, name, pair)  # YAML lists become tuples
        if self.foot_friction_range[0] <= 0.0 or self.mass_scale_range[0] <= 0.0:
            raise ConfigError(
                "SimOptions friction and mass ranges must be strictly positive",
                "raise the low end of foot_friction_range / mass_scale_range above 0",
            )
        if not (self.latency_s >= 0.0 and math.isfinite(self.latency_s)):
            raise ConfigError(f"SimOptions.latency_s = {self.latency_s} must be >= 0", "fix it")
        if not self.servo_speed_limit_rad_s > 0.0:
            raise ConfigError(
                f"SimOptions.servo_speed_limit_rad_s = {self.servo_speed_limit_rad_s} must be > 0",
                "give a positive speed, or .inf to disable the limit",
            )

    @classmethod
    def field_names(cls) -> Tuple[str, ...]:
        """Names of all options (for config loaders that reject unknown keys)."""
        return tuple(f.name for f in fields(cls))

    def latency_steps(self, timestep_s: float) -> int:
        """Nominal latency in whole physics steps of ``timestep_s``."""
        return int(round(self.latency_s / timestep_s))

    def make_rng(self) -> np.random.Generator:
        """A generator seeded with :attr:`seed`."""
        return np.random.default_rng(self.seed)


def randomize_model(
    model: mujoco.MjModel,
    rng: np.random.Generator,
    options: SimOptions,
    nominal: Optional[mujoco.MjModel] = None,
    shared: Optional[NominalShared] = None,
) -> Dict[str, Any]:
    """Draw a randomised world and write it into ``model`` in place.

    Changes foot friction, every body's mass and inertia, and each servo's kp and kv
    (MuJoCo position actuator: ``force = kp·(ctrl − q) − kv·q̇``, so ``gainprm[0] = kp``,
    ``biasprm[1] = −kp``, ``biasprm[2] = −kv``), then refreshes the derived constants
    with ``mj_setConst``. Draws happen in a fixed order, so the same generator state gives
    the same world. Latency is drawn here too but applied by :func:`delay_ctrl`.

    Args:
        model: the model to change (a copy of the nominal one, e.g. ``copy.copy(nominal)``).
        rng: the generator (e.g. ``options.make_rng()`` once per env).
        options: the ranges.
        nominal: where the nominal values are read from; by default ``model`` itself, in
            which case calling this twice on the same model compounds the factors. Pass the
            nominal model to re-randomise one working copy every episode.
        shared: the ids and ``mj_setConst`` scratch of ``model``'s nominal model (None:
            looked up and made here).

    Returns:
        What was drawn (plain values, ready for ``info`` or a log):
        ``foot_friction`` (4,) sliding friction per foot, LEGS order;
        ``mass_scale`` (nbody,) factor on each body's mass and inertia (1 for the world);
        ``kp`` (12,) position gain per servo, N·m/rad, actuator order;
        ``kv`` (12,) velocity gain per servo, N·m·s/rad;
        ``latency_s`` command latency, s; ``latency_steps`` the same in physics steps
        (rounded), for :func:`delay_ctrl`.
    """
    ids = shared.ids if shared is not None else constants.lookup_ids(model)
    base = nominal if nominal is not None else model
    nominal_mass = base.body_mass.copy()
    nominal_inertia = base.body_inertia.copy()
    nominal_kp = base.actuator_gainprm[ids.actuators, 0].copy()
    nominal_kv = -base.actuator_biasprm[ids.actuators, 2]

    friction = rng.uniform(*options.foot_friction_range, size=constants.NUM_LEGS)
    mass_scale = np.ones(model.nbody)
    mass_scale[1:] = rng.uniform(*options.mass_scale_range, size=model.nbody - 1)
    kp = nominal_kp * rng.uniform(*options.kp_scale_range, size=constants.NUM_ACTUATORS)
    kv = nominal_kv * rng.uniform(*options.kv_scale_range, size=constants.NUM_ACTUATORS)
    latency_s = float(rng.uniform(*options.latency_range_s))

    model.geom_friction[ids.foot_geoms, 0] = friction
    model.body_mass[:] = nominal_mass * mass_scale
    model.body_inertia[:] = nominal_inertia * mass_scale[:, None]
    model.actuator_gainprm[ids.actuators, 0] = kp
    model.actuator_biasprm[ids.actuators, 1] = -kp
    model.actuator_biasprm[ids.actuators, 2] = -kv
    set_const(model, shared)
    return {
        "foot_friction": friction,
        "mass_scale": mass_scale,
        "kp": kp,
        "kv": kv,
        "latency_s": latency_s,
        "latency_steps": int(round(latency_s / model.opt.timestep)),
    }


@dataclass(frozen=True)
class DisturbanceRanges:
    """What a disturbed world may do; each pair is a uniform range (low, high).

    A pair with low = high fixes the value; ``(0, 0)`` turns a disturbance off.

    Attributes:
        slope_pitch_deg: floor gradient forward, degrees (> 0 uphill), within ±20.
        slope_roll_deg: floor gradient to the left, degrees, within ±20.
        push_impulse_ns: size of each push, N·s (0.1 N·s moves the 0.875 kg robot
            at 0.11 m/s; pushes of 0.6 N·s topple the tuned gait in some worlds).
        push_interval_s: time between pushes, s (the first after one interval).
        payload_kg: extra mass on the base, kg.
        payload_offset_x_mm: its offset from the base frame, forward, mm.
        payload_offset_y_mm: to the left, mm.
        payload_offset_z_mm: up, mm.
        floor_friction: sliding friction of the floor, which rules the foot contacts.
        battery_sag: fraction the actuators' force limit drops, in [0, 0.5).
        latency_s: command latency, s.
        rough_bump_mm: peak-to-valley height of a rough floor's bumps, mm, within 0-30;
            ``(0, 0)`` (the default) keeps the flat plane. The rough held-out worlds: ``(5, 15)``.
        rough_probability: chance that an episode's floor is rough when ``rough_bump_mm``
            is not (0, 0); otherwise it is the height field held flat. A number in [0, 1].
    """

    slope_pitch_deg: Range = (-6.0, 6.0)
    slope_roll_deg: Range = (-6.0, 6.0)
    push_impulse_ns: Range = (0.0, 0.6)
    push_interval_s: Range = (1.0, 2.0)
    payload_kg: Range = (0.0, 0.150)
    payload_offset_x_mm: Range = (-30.0, 30.0)
    payload_offset_y_mm: Range = (-20.0, 20.0)
    payload_offset_z_mm: Range = (20.0, 50.0)
    floor_friction: Range = (0.4, 1.2)
    battery_sag: Range = (0.0, 0.15)
    latency_s: Range = (0.040, 0.100)
    rough_bump_mm: Range = (0.0, 0.0)
    rough_probability: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "rough_probability":
                continue
            pair = check_range_pair("DisturbanceRanges", f.name, getattr(self, f.name))
            object.__setattr__(self, f.name, pair)  # YAML lists become tuples
        p = self.rough_probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
            raise ConfigError(
                f"DisturbanceRanges.rough_probability = {p!r} is not a number in [0, 1]",
                "give rough_probability as a probability, e.g. 0.5",
            )
        object.__setattr__(self, "rough_probability", float(p))
        limits = {
            "slope_pitch_deg": (-MAX_SLOPE_DEG, MAX_SLOPE_DEG),
            "slope_roll_deg": (-MAX_SLOPE_DEG, MAX_SLOPE_DEG),
            "push_impulse_ns": (0.0, 1.0),
            "push_interval_s": (0.1, math.inf),
            "payload_kg": (0.0, 1.0),
            "floor_friction": (0.05, 3.0),
            "battery_sag": (0.0, MAX_BATTERY_SAG - 1e-9),
            "latency_s": (0.0, 0.5),
            "rough_bump_mm": (0.0, 1000.0 * model_lib.ROUGH_FLOOR_MAX_BUMP_M),
        }
        for name, (lo, hi) in limits.items():
            low, high = getattr(self, name)
            if low < lo or high > hi:
                raise ConfigError(
                    f"DisturbanceRanges.{name} = ({low:g}, {high:g}) leaves [{lo:g}, {hi:g}]",
                    f"keep {name} inside [{lo:g}, {hi:g}]",
                )

    @classmethod
    def none(cls) -> DisturbanceRanges:
        """No disturbance: flat, unpushed, unloaded, nominal floor, full battery, 40 ms."""
        return cls(
            slope_pitch_deg=(0.0, 0.0),
            slope_roll_deg=(0.0, 0.0),
            push_impulse_ns=(0.0, 0.0),
            payload_kg=(0.0, 0.0),
            payload_offset_x_mm=(0.0, 0.0),
            payload_offset_y_mm=(0.0, 0.0),
            payload_offset_z_mm=(0.0, 0.0),
            floor_friction=(1.0, 1.0),
            battery_sag=(0.0, 0.0),
            latency_s=(0.040, 0.040),
        )

    @property
    def rough_floor(self) -> bool:
        """Whether a world drawn from these ranges may have a rough floor."""
        return self.rough_bump_mm[1] > 0.0 and self.rough_probability > 0.0

    def replace(self, **changes: Any) -> DisturbanceRanges:
        """A copy with some ranges changed (validated again)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return DisturbanceRanges(**values)


def ranges_from(value: Any) -> DisturbanceRanges:
    """``value`` as DisturbanceRanges: itself, or a mapping of its fields (from a config)."""
    if isinstance(value, DisturbanceRanges):
        return value
    if isinstance(value, Mapping):
        known = {f.name for f in fields(DisturbanceRanges)}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ConfigError(
                f"disturbances: unknown key {unknown[0]!r}", f"allowed: {', '.join(sorted(known))}"
            )
        return DisturbanceRanges(**value)
    raise ConfigError(
        f"disturbances = {value!r} is not a mapping of ranges", "e.g. {slope_pitch_deg: [-6, 6]}"
    )


@dataclass(frozen=True)
class World:
    """One drawn world (what :func:`apply_world` writes and the env applies).

    Attributes:
        slope_pitch_deg: floor gradient forward, degrees.
        slope_roll_deg: floor gradient to the left, degrees.
        pushes: ``((tick, jx_ns, jy_ns), ...)``: at the start of control tick ``tick``
            the base receives the horizontal impulse (jx, jy), N·s.
        payload_kg: mass added on the base, kg.
        payload_offset_m: its position in the base frame, m.
        floor_friction: sliding friction of the floor.
        battery_sag: fraction of the actuators' force limit lost.
        latency_s: command latency, s.
        rough_bump_mm: peak-to-valley height of the floor's bumps, mm; 0 for a height
            field held flat, None for the plane (ranges without rough floors).
        rough_seed: seed of the floor's heights (:func:`~.model.rough_floor_heights`).
    """

    slope_pitch_deg: float = 0.0
    slope_roll_deg: float = 0.0
    pushes: Tuple[Tuple[int, float, float], ...] = ()
    payload_kg: float = 0.0
    payload_offset_m: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    floor_friction: float = 1.0
    battery_sag: float = 0.0
    latency_s: float = 0.040
    rough_bump_mm: Optional[float] = None
    rough_seed: int = 0

    def to_dict(self) -> Dict[str, Any]:
        """Plain values, for ``info`` and logs (the floor's only for a height field)."""
        values = {
            "slope_pitch_deg": self.slope_pitch_deg,
            "slope_roll_deg": self.slope_roll_deg,
            "pushes": [list(p) for p in self.pushes],
            "payload_kg": self.payload_kg,
            "payload_offset_m": list(self.payload_offset_m),
            "floor_friction": self.floor_friction,
            "battery_sag": self.battery_sag,
            "latency_s": self.latency_s,
        }
        if self.rough_bump_mm is not None:
            values.update(rough_bump_mm=self.rough_bump_mm, rough_seed=self.rough_seed)
        return values


def draw_world(
    ranges: DisturbanceRanges, rng: np.random.Generator, tick_s: float, duration_s: float
) -> World:
    """Draw one world (fixed order of draws: one generator state, one world).

    Args:
        ranges: the ranges.
        rng: the generator.
        tick_s: the control period (pushes fall on ticks), s.
        duration_s: how long the episode may last (pushes are drawn up to it), s.
    """

    def u(r: Range) -> float:
        return float(rng.uniform(r[0], r[1]))

    pitch, roll = u(ranges.slope_pitch_deg), u(ranges.slope_roll_deg)
    payload = u(ranges.payload_kg)
    offset = (
        u(ranges.payload_offset_x_mm) / 1000.0,
        u(ranges.payload_offset_y_mm) / 1000.0,
        u(ranges.payload_offset_z_mm) / 1000.0,
    )
    friction = u(ranges.floor_friction)
    sag = u(ranges.battery_sag)
    latency = u(ranges.latency_s)
    pushes = []
    t = u(ranges.push_interval_s)
    while t < duration_s:
        size = u(ranges.push_impulse_ns)
        heading = float(rng.uniform(0.0, 2.0 * math.pi))
        if size > 0.0:
            tick = int(round(t / tick_s))
            pushes.append((tick, size * math.cos(heading), size * math.sin(heading)))
        t += u(ranges.push_interval_s)
    bump_mm: Optional[float] = None
    floor_seed = 0
    if ranges.rough_floor:  # drawn last and only when asked, so other worlds stay as they were
        rough = bool(rng.uniform() < ranges.rough_probability)
        drawn_mm = u(ranges.rough_bump_mm)
        floor_seed = int(rng.integers(0, 2**31))
        bump_mm = drawn_mm if rough else 0.0
    return World(
        pitch, roll, tuple(pushes), payload, offset, friction, sag, latency, bump_mm, floor_seed
    )


def gravity_vector(slope_pitch_deg: float, slope_roll_deg: float, g_mps2: float) -> np.ndarray:
    """Gravity in the floor's frame for a floor of the given gradients (see the module)."""
    tx, ty = math.tan(math.radians(slope_pitch_deg)), math.tan(math.radians(slope_roll_deg))
    direction = np.array([tx, ty, 1.0]) / math.sqrt(tx * tx + ty * ty + 1.0)
    return -g_mps2 * direction


def add_payload_body(spec: mujoco.MjSpec) -> None:
    """A jointless, massless body on the base that :func:`apply_world` gives the payload.

    Massless and without geoms, it changes nothing until a payload is written into it.
    """
    body = spec.body(constants.ROOT_BODY).add_body(name=PAYLOAD_BODY, pos=[0.0, 0.0, 0.0])
    body.mass = 0.0
    body.inertia = [0.0, 0.0, 0.0]
    body.explicitinertial = True


@dataclass(frozen=True)
class WorldIds:
    """The ids :func:`apply_world` writes to (looked up once per model)."""

    payload_body: int
    floor_geom: int
    foot_geoms: np.ndarray
    gravity_norm: float = field(default=9.81)
    rough_floor: int = -1  # the floor's height field, -1 for the plane

    @classmethod
    def lookup(cls, model: mujoco.MjModel) -> WorldIds:
        ids = constants.lookup_ids(model)
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
        if body < 0 or ids.floor_geom < 0:
            raise ValueError("the model needs the env_payload body and a floor")
        gravity = float(np.linalg.norm(model.opt.gravity))
        return cls(body, ids.floor_geom, ids.foot_geoms, gravity, model_lib.rough_floor_id(model))


def apply_world(
    model: mujoco.MjModel,
    nominal: mujoco.MjModel,
    world: World,
    ids: WorldIds,
    shared: Optional[NominalShared] = None,
) -> None:
    """Write a world's slope, payload, floor friction, battery sag and floor into ``model``.

    ``nominal`` supplies the force range and gravity magnitude the world is applied to
    (so applying twice does not compound). A model with a rough floor gets the world's
    heights (flat for a bump of 0). Pushes and latency are applied by the env while it
    runs. Derived constants are refreshed with ``mj_setConst`` (in ``shared``'s scratch,
    if given).

    Raises:
        ValueError: the world has a rough floor and the model a plane.
    """
    bump_m = (world.rough_bump_mm or 0.0) / 1000.0
    if ids.rough_floor >= 0:
        model_lib.set_floor_heights(model, model_lib.rough_floor_heights(bump_m, world.rough_seed))
    elif bump_m > 0.0:
        raise ValueError("a rough-floor world needs a model built with add_rough_floor")
    model.opt.gravity[:] = gravity_vector(
        world.slope_pitch_deg, world.slope_roll_deg, ids.gravity_norm
    )
    r = PAYLOAD_RADIUS_M
    model.body_mass[ids.payload_body] = world.payload_kg
    model.body_ipos[ids.payload_body] = world.payload_offset_m
    model.body_inertia[ids.payload_body] = 0.4 * world.payload_kg * r * r
    # The floor's friction rules its contacts: higher priority than the feet.
    model.geom_priority[ids.floor_geom] = int(np.max(model.geom_priority[ids.foot_geoms])) + 1
    model.geom_friction[ids.floor_geom, 0] = world.floor_friction
    model.actuator_forcerange[:] = nominal.actuator_forcerange * (1.0 - world.battery_sag)
    set_const(model, shared)


class NominalShared:
    """What every episode model copied from one nominal model shares: the ids
    :func:`randomize_model` and :func:`apply_world` write to, and a scratch ``MjData``
    for ``mj_setConst`` (making an ``MjData`` costs about half a millisecond, twice per
    episode otherwise).

    ``mj_setConst`` sets the scratch's positions to ``qpos0`` and computes every constant
    from the model alone, so one scratch serves every copy (the copies have the
    nominal's sizes).
    """

    def __init__(self, nominal: mujoco.MjModel) -> None:
        self.ids = constants.lookup_ids(nominal)
        self._nominal = nominal
        self._world_ids: Optional[WorldIds] = None
        self.scratch = mujoco.MjData(nominal)

    @property
    def world_ids(self) -> WorldIds:
        """:meth:`WorldIds.lookup` of the nominal (looked up on first use: a model
        without the payload body has none)."""
        if self._world_ids is None:
            self._world_ids = WorldIds.lookup(self._nominal)
        return self._world_ids


def set_const(model: mujoco.MjModel, shared: Optional[NominalShared] = None) -> None:
    """``mj_setConst`` on ``model``, in ``shared``'s scratch data (None: fresh data)."""
    data = shared.scratch if shared is not None else mujoco.MjData(model)
    mujoco.mj_setConst(model, data)


@dataclass(frozen=True)
class HeldOutWorld:
    """A named, fixed disturbed world: its seed draws the values from its ranges.

    Attributes:
        name: what it is called in tables.
        seed: seed of the world's own generator (and of the episode).
        ranges: the disturbance ranges it is drawn from.
        randomize: also draw the model randomisation (friction, masses, servo gains).
    """

    name: str
    seed: int
    ranges: DisturbanceRanges
    randomize: bool = False


_NONE = DisturbanceRanges.none()
# The worst of every bounded disturbance at once (pushes come on top where named).
_WORST = {
    "payload_kg": (0.150, 0.150),
    "payload_offset_z_mm": (50.0, 50.0),
    "floor_friction": (0.4, 0.4),
    "battery_sag": (0.15, 0.15),
    "latency_s": (0.100, 0.100),
}


def _worst_with_pushes(name: str, seed: int, impulse_ns: float, **changes: Range) -> HeldOutWorld:
    """A held-out world at the worst of every bounded disturbance, pushed every second."""
    pushes = {"push_impulse_ns": (impulse_ns, impulse_ns), "push_interval_s": (1.0, 1.0)}
    return HeldOutWorld(name, seed, _NONE.replace(**_WORST, **pushes, **changes))


# Every method is scored on these: flat nominal ground, one world per disturbance at its
# worst, two worst-case combinations with pushes, and mixed worlds drawn from the full
# ranges with the model randomisation (seeds far from training). The set holds worlds
# that only cost the tuned gait (configs/gaits/fast.json, zero residual) speed, the
# single disturbances, and worlds that topple or nearly topple it: the pushed ones and
# some of the mixed ones.
HELD_OUT_WORLDS: Tuple[HeldOutWorld, ...] = (
    HeldOutWorld("flat", 900_000, _NONE),
    HeldOutWorld("uphill-6deg", 900_001, _NONE.replace(slope_pitch_deg=(6.0, 6.0))),
    HeldOutWorld("downhill-6deg", 900_002, _NONE.replace(slope_pitch_deg=(-6.0, -6.0))),
    HeldOutWorld("side-slope-6deg", 900_003, _NONE.replace(slope_roll_deg=(6.0, 6.0))),
    HeldOutWorld(
        "payload-150g",
        900_004,
        _NONE.replace(
            payload_kg=(0.150, 0.150),
            payload_offset_x_mm=(30.0, 30.0),
            payload_offset_z_mm=(50.0, 50.0),
        ),
    ),
    HeldOutWorld("slippery-0.4", 900_005, _NONE.replace(floor_friction=(0.4, 0.4))),
    HeldOutWorld("battery-sag-15pct", 900_006, _NONE.replace(battery_sag=(0.15, 0.15))),
    HeldOutWorld("latency-100ms", 900_007, _NONE.replace(latency_s=(0.100, 0.100))),
    HeldOutWorld(
        "pushes-0.5Ns",
        900_008,
        _NONE.replace(push_impulse_ns=(0.5, 0.5), push_interval_s=(1.0, 1.0)),
    ),
    _worst_with_pushes(
        "side-slope-pushes",
        900_009,
        0.5,
        slope_roll_deg=(6.0, 6.0),
        payload_offset_y_mm=(20.0, 20.0),
    ),
    _worst_with_pushes(
        "uphill-pushes",
        900_010,
        0.4,
        slope_pitch_deg=(6.0, 6.0),
        payload_offset_x_mm=(-30.0, -30.0),
    ),
    *(HeldOutWorld(f"mixed-{i}", 900_200 + i, DisturbanceRanges(), True) for i in range(1, 7)),
)


def named(items: Sequence[Any], name: str, what: str) -> Any:
    """The item of ``items`` whose ``name`` is ``name``.

    Raises:
        ConfigError: there is none of that name (``what`` says what was looked for).
    """
    for item in items:
        if item.name == name:
            return item
    raise ConfigError(
        f"no {what} named {name!r}", f"choose one of {', '.join(i.name for i in items)}"
    )


def held_out_world(name: str) -> HeldOutWorld:
    """The held-out world called ``name`` (ConfigError if there is none)."""
    return named(HELD_OUT_WORLDS, name, "held-out world")


def wants_rough_floor(disturbances: Union[None, str, DisturbanceRanges]) -> bool:
    """Whether an env's checked ``disturbances`` (:func:`disturbances_from`) may draw a
    rough floor, so its episodes need the height-field model."""
    if disturbances is None:
        return False
    if isinstance(disturbances, str):
        return held_out_world(disturbances).ranges.rough_floor
    return disturbances.rough_floor


def disturbances_from(value: Any) -> Union[None, str, DisturbanceRanges]:
    """An env's ``disturbances`` argument checked: None (no disturbed world), the name of a
    held-out world (that world every episode), or ranges (one world drawn per episode)."""
    if value is None or isinstance(value, str):
        return None if value is None else held_out_world(value).name
    return ranges_from(value)


def episode_model(
    nominal: mujoco.MjModel,
    rng: np.random.Generator,
    disturbances: Union[None, str, DisturbanceRanges],
    randomize: bool,
    randomize_options: Any,
    tick_s: float,
    duration_s: float,
    latency_s: float,
    shared: Optional[NominalShared] = None,
) -> Tuple[mujoco.MjModel, World, Dict[str, Any]]:
    """One episode's model, world and model randomisation (both envs draw through here).

    Args:
        nominal: the env's nominal model (never changed; a disturbed or randomised
            episode gets a copy).
        rng: the episode's generator (a held-out world uses its own seed instead).
        disturbances: None, a held-out world's name, or the ranges a world is drawn from.
        randomize: draw the model randomisation (friction, masses, servo gains, latency);
            a held-out world decides this itself.
        randomize_options: its ranges (None: the defaults).
        tick_s: the control period (pushes fall on ticks), s.
        duration_s: the longest the episode may last, s.
        latency_s: the command latency of an undisturbed, unrandomised episode, s.
        shared: :class:`NominalShared` of ``nominal``, kept by the caller across episodes
            (None: looked up and made here).

    Returns:
        ``(model, world, randomization)``; ``world.latency_s`` is the episode's latency.
    """
    ranges: Optional[DisturbanceRanges] = None
    if isinstance(disturbances, str):
        held = held_out_world(disturbances)
        rng = np.random.default_rng(held.seed)
        randomize, ranges = held.randomize, held.ranges
    elif disturbances is not None:
        ranges = disturbances
    world = World(latency_s=latency_s)
    if not (randomize or ranges is not None):
        return nominal, world, {}
    model = copy.deepcopy(nominal)
    randomization: Dict[str, Any] = {}
    if randomize:
        randomization = randomize_model(
            model, rng, randomize_options or SimOptions(randomize=True), nominal, shared
        )
        world = World(latency_s=randomization["latency_s"])
    if ranges is not None:
        world = draw_world(ranges, rng, tick_s, duration_s)
        ids = shared.world_ids if shared is not None else WorldIds.lookup(model)
        apply_world(model, nominal, world, ids, shared)
    return model, world, randomization


def apply_push(model: mujoco.MjModel, data: mujoco.MjData, jx_ns: float, jy_ns: float) -> None:
    """A horizontal impulse (N·s) on the robot, now: the free joint's velocity changes by
    J / M, so every body of the tree moves with the base and the momentum by J."""
    mass = float(
        model.body_subtreemass[
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, constants.ROOT_BODY)
        ]
    )
    data.qvel[0] += jx_ns / mass
    data.qvel[1] += jy_ns / mass


def pushes_in(world: World, first_tick: float, end_tick: float) -> Tuple[Tuple[float, float], ...]:
    """The impulses (jx, jy), N·s, of the world's pushes on ticks ``first_tick`` <= t <
    ``end_tick`` (an env that runs a whole cycle at once gives them at the cycle's start)."""
    return tuple((jx, jy) for tick, jx, jy in world.pushes if first_tick <= tick < end_tick)
