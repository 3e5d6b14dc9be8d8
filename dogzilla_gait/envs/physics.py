"""Solver and contact settings of a simulation: timestep, impratio, foot radius.

The robot model fixes them (``dogzilla.xml``: 2 ms, implicitfast, elliptic cones,
impratio 100, 6 mm foot spheres). They are numerical choices, not facts about the robot,
so an answer that depends on them is an artefact: the convergence check
(:mod:`dogzilla_gait.evaluation.convergence`) re-runs a gait with each of them changed, and
this module is where a model gets changed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Optional

import mujoco

from dogzilla_gait.envs import constants as consts
from dogzilla_gait.envs.gait_spaces import check_number
from dogzilla_gait.errors import ConfigError

# Physics timesteps accepted anywhere (env, SimOptions, evaluate --physics-timestep), s:
# 0.1 ms is 20x finer than the model's; above 10 ms a 20 ms control period gets fewer
# than two physics steps and the servos' 0.1 s/60° response is not resolved at all.
TIMESTEP_RANGE_S = (0.0001, 0.01)
FOOT_RADIUS_RANGE_MM = (0.0, 15.0)


def check_timestep(value: Any, what: str = "physics_timestep_s") -> Optional[float]:
    """``value`` as a timestep in seconds (None stays None: the model's own).

    Raises:
        ConfigError: not a number inside :data:`TIMESTEP_RANGE_S`.
    """
    if value is None:
        return None
    fix = "give a physics timestep such as 0.001 (the model's own is 0.002)"
    return check_number(value, what, TIMESTEP_RANGE_S, "s", fix)


@dataclass(frozen=True)
class PhysicsSettings:
    """Overrides of the model's solver and contact settings (None: the model's value).

    Attributes:
        timestep_s: physics timestep, s.
        impratio: ratio of frictional to normal constraint impedance (elliptic cones);
            higher values let feet slide less.
        foot_radius_mm: radius of the four foot collision spheres, mm.
    """

    timestep_s: Optional[float] = None
    impratio: Optional[float] = None
    foot_radius_mm: Optional[float] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "timestep_s", check_timestep(self.timestep_s))
        if self.impratio is not None and not (
            math.isfinite(self.impratio) and self.impratio >= 1.0
        ):
            raise ConfigError(
                f"impratio = {self.impratio!r} must be a number >= 1",
                "use e.g. 100 (the model's) or 10",
            )
        lo, hi = FOOT_RADIUS_RANGE_MM
        r = self.foot_radius_mm
        if r is not None and not (math.isfinite(r) and lo <= r <= hi):
            raise ConfigError(
                f"foot_radius_mm = {r!r} is outside [{lo:g}, {hi:g}] mm",
                "use e.g. 6 (the model's) or 5 to 7",
            )

    def as_env_kwargs(self) -> Dict[str, Any]:
        """The env keywords that apply these settings."""
        return {
            "physics_timestep_s": self.timestep_s,
            "impratio": self.impratio,
            "foot_radius_mm": self.foot_radius_mm,
        }


def apply(model: mujoco.MjModel, settings: PhysicsSettings) -> None:
    """Write the settings that are not None into ``model`` (in place)."""
    if settings.timestep_s is not None:
        model.opt.timestep = settings.timestep_s
    if settings.impratio is not None:
        model.opt.impratio = settings.impratio
    if settings.foot_radius_mm is not None:
        feet = consts.lookup_ids(model).foot_geoms
        radius_m = settings.foot_radius_mm / 1000.0
        model.geom_size[feet, 0] = radius_m
        model.geom_rbound[feet] = radius_m  # a sphere's bounding radius is its radius


def foot_radius_mm(model: mujoco.MjModel) -> float:
    """The model's foot sphere radius (the first foot's), mm."""
    return float(model.geom_size[consts.lookup_ids(model).foot_geoms[0], 0]) * 1000.0
