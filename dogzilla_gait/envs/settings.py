"""The envs' settings in groups, and the flat keyword arguments the groups make.

Every tunable of an env belongs to one group: a frozen dataclass here (the timing, the
termination rule, a reward term's weights and clips, the randomisation, the simulated
robot, the rendering) or beside its env, each field with its unit in its name and checked
once, in its group. An env's settings are an :class:`EnvSettings`: a frozen dataclass of
groups whose defaults are that env's (``Timing(latency_s=0.040)`` where its latency
differs). :func:`keyword_init` turns them into the env's ``__init__``: the groups' fields
are its keyword arguments, by the same names, defaults and types, so
``gymnasium.make(ID, fall_tilt_deg=30)``, a config's ``env:`` section and
``--set env.X=...`` see flat keys, and the signature they read is made from the groups.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Mapping, Optional, Tuple, Type, TypeVar, Union

from dogzilla_gait.envs import randomization
from dogzilla_gait.envs.gait_render import RENDER_QUALITIES
from dogzilla_gait.envs.gait_spaces import check_target_speed, check_target_speed_range
from dogzilla_gait.envs.randomization import DisturbanceRanges, SimOptions
from dogzilla_gait.envs.steer_cycle import check_command_box
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.calibration_data import Calibration

S = TypeVar("S", bound="EnvSettings")


def _as_floats(group: Any, *names: str) -> None:
    """Take the named fields of a frozen group as floats (YAML and callers give ints)."""
    for name in names:
        object.__setattr__(group, name, float(getattr(group, name)))


@dataclass(frozen=True)
class Timing:
    """When the env acts and how late its commands land.

    Attributes:
        control_period_s: the control tick: how often a new joint target is sent
            (zero-order hold), s.
        settle_s: standing time after reset before the first step, s.
        latency_s: command latency of an unrandomised, undisturbed episode (targets reach
            the servos this late), s.
        physics_timestep_s: physics timestep, s (None: the model's 2 ms).

    Raises:
        ConfigError: a negative latency.
    """

    control_period_s: float = 0.02
    settle_s: float = 0.3
    latency_s: float = 0.0
    physics_timestep_s: Optional[float] = None

    def __post_init__(self) -> None:
        _as_floats(self, "control_period_s", "settle_s", "latency_s")
        if not (math.isfinite(self.latency_s) and self.latency_s >= 0.0):
            raise ConfigError(f"latency_s = {self.latency_s} is not >= 0 s", "give e.g. 0.04")


@dataclass(frozen=True)
class Termination:
    """When an episode ends early, and what that costs once.

    Attributes:
        fall_tilt_deg: tilt of the body's up axis that counts as a fall, degrees.
        min_base_height_m: base height below which the robot has fallen, m.
        fall_penalty: charged once when an episode ends early, on top of the cut-off.
    """

    fall_tilt_deg: float = 40.0
    min_base_height_m: float = 0.05
    fall_penalty: float = 10.0

    def __post_init__(self) -> None:
        _as_floats(self, "fall_tilt_deg", "min_base_height_m", "fall_penalty")


@dataclass(frozen=True)
class StabilityReward:
    """The stability term (thesis eq. 34): w_s·δs², the margin clipped into its range.

    Attributes:
        stability_ref_m: S_ref, the reference static stability margin, m.
        stability_weight: w_s, 1/m².
        margin_floor_m: stability margins below this are clipped, m.
        margin_ceiling_m: margins above this are clipped, m.

    Raises:
        ConfigError: S_ref outside the margin's clip range.
    """

    stability_ref_m: float = 0.01
    stability_weight: float = 1000.0
    margin_floor_m: float = -0.05
    margin_ceiling_m: float = 0.10

    def __post_init__(self) -> None:
        _as_floats(self, "stability_ref_m", "stability_weight", "margin_floor_m")
        _as_floats(self, "margin_ceiling_m")
        if not (self.margin_floor_m < self.stability_ref_m < self.margin_ceiling_m):
            raise ConfigError(
                f"stability_ref_m {self.stability_ref_m} is not between margin_floor_m "
                f"{self.margin_floor_m} and margin_ceiling_m {self.margin_ceiling_m}",
                "give margin_floor_m < stability_ref_m < margin_ceiling_m",
            )


@dataclass(frozen=True)
class SpeedReward:
    """The forward speed to track (V_ref) and the velocity term w_v·δv².

    Attributes:
        target_speed_mps: V_ref, m/s.
        target_speed_range_mps: if given, V_ref is drawn uniformly from it every reset.
        velocity_weight: w_v, 1/(m/s)².
        speed_error_clip_mps: |δv| is clipped to this in the reward, m/s.

    Raises:
        ConfigError: a V_ref outside the accepted range or a clip that is not positive.
    """

    target_speed_mps: float = 0.10
    target_speed_range_mps: Optional[Tuple[float, float]] = None
    velocity_weight: float = 400.0
    speed_error_clip_mps: float = 0.5

    def __post_init__(self) -> None:
        speed = check_target_speed(self.target_speed_mps, "target_speed_mps")
        object.__setattr__(self, "target_speed_mps", speed)
        speeds = check_target_speed_range(self.target_speed_range_mps)
        object.__setattr__(self, "target_speed_range_mps", speeds)
        _as_floats(self, "velocity_weight", "speed_error_clip_mps")
        if not self.speed_error_clip_mps > 0.0:
            raise ConfigError(
                f"speed_error_clip_mps = {self.speed_error_clip_mps} is not positive",
                "give a clip such as 0.5 m/s",
            )


@dataclass(frozen=True)
class RealismReward:
    """The realism gate's term w_r·c (:mod:`dogzilla_gait.envs.realism`; 0: off).

    Attributes:
        realism_weight: w_r, weight of the realism cost.
        realism_speed_factor: the gate's limit on measured / kinematic speed.
        realism_slip_mm: the gate's limit on contact slip per stance, mm.
        realism_cost_clip: the realism cost of one step is clipped to this (bounds W).
    """

    realism_weight: float = 0.0
    realism_speed_factor: float = 1.1
    realism_slip_mm: float = 5.0
    realism_cost_clip: float = 3.0

    def __post_init__(self) -> None:
        _as_floats(self, "realism_weight", "realism_cost_clip")


@dataclass(frozen=True)
class Randomization:
    """Domain randomisation: friction, masses, servo gains and latency drawn per episode.

    Attributes:
        randomize: draw them anew every episode.
        randomize_options: the ranges ``randomize`` draws from (a SimOptions, a mapping of
            its fields, or None for the defaults).
    """

    randomize: bool = False
    randomize_options: Optional[SimOptions] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "randomize", bool(self.randomize))
        if isinstance(self.randomize_options, Mapping):  # from a config (dataclasses.asdict)
            object.__setattr__(self, "randomize_options", SimOptions(**self.randomize_options))


@dataclass(frozen=True)
class Robot:
    """The simulated robot: whose calibration, how fast its targets may change, contact.

    Attributes:
        calibration: a robot's calibration (a file path or a ``Calibration``; None: the
            nominal model).
        servo_speed_limit_radps: limit on how fast targets may change, rad/s (None: the
            calibration's, else no limit beyond the servo model's own).
        impratio: MuJoCo's frictional/normal impedance ratio (None: the model's 100).
        foot_radius_mm: radius of the foot collision spheres, mm (None: the model's 6).
    """

    calibration: Union[str, Path, Calibration, None] = None
    servo_speed_limit_radps: Optional[float] = None
    impratio: Optional[float] = None
    foot_radius_mm: Optional[float] = None


@dataclass(frozen=True)
class Disturbances:
    """Disturbed worlds (:mod:`~dogzilla_gait.envs.randomization`).

    Attributes:
        disturbances: None (none), a held-out world's name (that world every episode) or
            ranges (one world drawn per episode; a mapping of their fields from a config).
    """

    disturbances: Union[None, str, DisturbanceRanges] = None

    def __post_init__(self) -> None:
        checked = randomization.disturbances_from(self.disturbances)
        object.__setattr__(self, "disturbances", checked)


@dataclass(frozen=True)
class Render:
    """Frames of the env (a camera that follows the robot).

    Attributes:
        render_mode: ``"rgb_array"`` or None.
        render_width: frame width, pixels.
        render_height: frame height, pixels.
        render_quality: ``"full"`` (shadows and floor reflections) or ``"fast"`` (neither:
            about 4x faster on Mesa's software renderer).
    """

    render_mode: Optional[str] = None
    render_width: int = 480
    render_height: int = 360
    render_quality: str = "full"

    def __post_init__(self) -> None:
        if self.render_mode not in (None, "rgb_array"):
            raise ConfigError(
                f"render_mode {self.render_mode!r} is not supported", "use 'rgb_array'"
            )
        if self.render_quality not in RENDER_QUALITIES:
            raise ConfigError(
                f"render_quality {self.render_quality!r} is unknown",
                f"use one of {RENDER_QUALITIES}",
            )
        object.__setattr__(self, "render_width", int(self.render_width))
        object.__setattr__(self, "render_height", int(self.render_height))


@dataclass(frozen=True)
class CommandBox:
    """The body-twist command of an episode: fixed, or drawn from a box.

    Attributes:
        command: a fixed (vx m/s, vy m/s, wz rad/s), or None to draw one per episode.
        command_vx_range_mps: the box vx is drawn from, m/s.
        command_vy_range_mps: the box vy is drawn from, m/s.
        command_wz_range_radps: the box wz is drawn from, rad/s.

    Raises:
        ConfigError: a range outside the accepted limits or reversed (axis named).
    """

    command: Optional[Tuple[float, float, float]] = None
    command_vx_range_mps: Tuple[float, float] = (-0.15, 0.30)
    command_vy_range_mps: Tuple[float, float] = (-0.10, 0.10)
    command_wz_range_radps: Tuple[float, float] = (-1.5, 1.5)

    def __post_init__(self) -> None:
        checked = check_command_box(self.box, "env")
        for name, bounds in zip(("vx_range_mps", "vy_range_mps", "wz_range_radps"), checked):
            object.__setattr__(self, f"command_{name}", bounds)

    @property
    def box(self) -> Tuple[Tuple[float, float], ...]:
        """The (low, high) ranges of vx, vy, wz."""
        return (self.command_vx_range_mps, self.command_vy_range_mps, self.command_wz_range_radps)


@dataclass(frozen=True)
class TrackingReward:
    """The tracking term: Σ over vx, vy, wz of min((error / half-range)², c²), weighted.

    Attributes:
        tracking_weight: w_t, per squared normalised error.
        tracking_error_clip: c, each normalised error is clipped to this (bounds W).

    Raises:
        ConfigError: a negative weight or a clip that is not positive.
    """

    tracking_weight: float = 20.0
    tracking_error_clip: float = 2.0

    def __post_init__(self) -> None:
        _as_floats(self, "tracking_weight", "tracking_error_clip")
        if not (self.tracking_weight >= 0.0 and self.tracking_error_clip > 0.0):
            raise ConfigError(
                f"tracking_weight {self.tracking_weight} must be >= 0 and tracking_error_clip "
                f"{self.tracking_error_clip} > 0",
                "use e.g. tracking_weight 20 and tracking_error_clip 2",
            )


# ---------------------------------------------------------------------------------------
# An env's settings: its groups, and the flat keywords they make
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EnvSettings:
    """An env's settings: each field a group (a frozen dataclass) whose default is the
    env's, the groups' fields the env's keyword arguments (unique across its groups).

    Subclasses declare the groups; every env takes the four below.
    """

    timing: Timing = Timing()
    termination: Termination = Termination()
    stability: StabilityReward = StabilityReward()
    randomization: Randomization = Randomization()

    @classmethod
    @functools.lru_cache(maxsize=None)  # one table per class: it never changes
    def keyword_table(cls) -> Dict[str, Tuple[str, Any, Any]]:
        """``{keyword: (group, type hint, default)}``, in the order of the groups (read,
        never changed, by the callers)."""
        table: Dict[str, Tuple[str, Any, Any]] = {}
        for group in dataclasses.fields(cls):
            hints = typing.get_type_hints(type(group.default))
            for f in dataclasses.fields(group.default):
                if f.name in table:
                    raise TypeError(f"{cls.__name__}: keyword {f.name!r} in two groups")
                table[f.name] = (group.name, hints[f.name], getattr(group.default, f.name))
        return table

    @classmethod
    def signature(cls) -> inspect.Signature:
        """``__init__(self, *, keyword=default, ...)`` with the groups' type hints."""
        kind = inspect.Parameter.KEYWORD_ONLY
        params = [inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
        params += [
            inspect.Parameter(name, kind, default=default, annotation=hint)
            for name, (_, hint, default) in cls.keyword_table().items()
        ]
        return inspect.Signature(params, return_annotation=None)

    @classmethod
    def from_keywords(cls: Type[S], keywords: Mapping[str, Any], where: str) -> S:
        """The settings of flat ``keywords`` (the others: the defaults), each group checked.

        Raises:
            TypeError: a keyword that is none of the groups' (as Python says it of
                ``where``, the function the keywords were given to).
        """
        table = cls.keyword_table()
        for key in keywords:
            if key not in table:
                raise TypeError(f"{where}() got an unexpected keyword argument {key!r}")
        groups = {}
        for group in dataclasses.fields(cls):
            given = {k: v for k, v in keywords.items() if table[k][0] == group.name}
            groups[group.name] = dataclasses.replace(group.default, **given)
        return cls(**groups)

    def keywords(self) -> Dict[str, Any]:
        """The flat keyword arguments these settings are."""
        return {k: v for group in self.groups() for k, v in _fields_of(group).items()}

    def groups(self) -> Tuple[Any, ...]:
        """The groups, in order."""
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self))

    def keywords_for(self, target: Type[EnvSettings], **changes: Any) -> Dict[str, Any]:
        """The keywords of ``target`` these settings give: every group ``target`` has by
        the same name and type (the others ``target``'s defaults), ``changes`` on top.

        Raises:
            TypeError: a change that is not one of ``target``'s keywords.
        """
        out: Dict[str, Any] = {}
        for group in dataclasses.fields(target):
            mine = getattr(self, group.name, None)
            out.update(_fields_of(mine if type(mine) is type(group.default) else group.default))
        unknown = sorted(set(changes) - set(out))
        if unknown:
            raise TypeError(f"{target.__name__} has no keyword {unknown[0]!r}")
        out.update(changes)
        return out


@dataclass(frozen=True)
class CycleEnvSettings(EnvSettings):
    """The settings of the envs on DogzillaGait-v1's cycle machinery (its own, steering,
    commands): :class:`EnvSettings`' groups, the realism gate, the simulated robot and
    the disturbed worlds."""

    realism: RealismReward = RealismReward()
    robot: Robot = Robot()
    disturbances: Disturbances = Disturbances()


def _fields_of(group: Any) -> Dict[str, Any]:
    """A group's fields by name (not :func:`dataclasses.asdict`: nested groups stay)."""
    return {f.name: getattr(group, f.name) for f in dataclasses.fields(group)}


def keyword_init(
    settings: Type[S],
) -> Callable[[Callable[[Any, S], None]], Callable[..., None]]:
    """Make ``init(self, s)`` an env's ``__init__(self, **keywords)``: the flat keywords
    of ``settings``' groups (signature and type hints made from them, so
    ``inspect.signature`` and the config loader read the keys), grouped into ``s``.

    An unknown keyword raises the ``TypeError`` Python raises for one.
    """

    def decorate(init: Callable[[Any, S], None]) -> Callable[..., None]:
        where = init.__qualname__

        def __init__(self: Any, **keywords: Any) -> None:
            init(self, settings.from_keywords(keywords, where))

        signature = settings.signature()
        __init__.__signature__ = signature  # type: ignore[attr-defined]
        __init__.__annotations__ = {
            name: p.annotation for name, p in signature.parameters.items() if name != "self"
        }
        __init__.__annotations__["return"] = None
        for name in ("__module__", "__name__", "__qualname__", "__doc__"):
            setattr(__init__, name, getattr(init, name))
        return __init__

    return decorate


def flat_record(name: str, settings: Type[EnvSettings]) -> type:
    """A frozen dataclass whose fields are the keywords of ``settings`` (its defaults and
    hints), each value checked and converted by its group; ``pick(keywords)`` takes the
    ones among a larger mapping."""
    fields = [
        (key, hint, dataclasses.field(default=default))
        for key, (_, hint, default) in settings.keyword_table().items()
    ]

    def __post_init__(self: Any) -> None:
        grouped = settings.from_keywords(_fields_of(self), name)
        for key, value in grouped.keywords().items():
            object.__setattr__(self, key, value)

    def pick(cls: type, keywords: Mapping[str, Any]) -> Any:
        return cls(**{k: v for k, v in keywords.items() if k in cls.__dataclass_fields__})

    namespace = {"__post_init__": __post_init__, "pick": classmethod(pick)}
    return dataclasses.make_dataclass(name, fields, frozen=True, namespace=namespace)
