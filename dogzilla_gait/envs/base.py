"""The core the DOGZILLA envs stand on.

What the envs share lives here, once: their grouped settings (:mod:`.settings`; the
core's, flat, as attributes of the same names), building the model (calibration, physics
settings, the payload body disturbed worlds need), each episode's target speed,
randomised and disturbed model, the fall test and the charge of an episode that ends
early (falling never pays), and the reward terms in ``info``. A task file adds its
reward and its observation over it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import gymnasium as gym
import mujoco
import numpy as np

from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs import physics, randomization, sim
from dogzilla_gait.envs.gait_spaces import check_target_speed
from dogzilla_gait.envs.randomization import SimOptions
from dogzilla_gait.envs.settings import EnvSettings, SpeedReward, flat_record
from dogzilla_gait.policies.calibration import load_calibration
from dogzilla_gait.policies.calibration_data import NOMINAL_SERVO, Calibration


@dataclasses.dataclass(frozen=True)
class CoreGroups(EnvSettings):
    """The groups the core reads (:class:`EnvSettings`' four and V_ref with the velocity
    term); an env without a speed target takes their defaults."""

    speed: SpeedReward = SpeedReward()


# The core's settings flat, as the attributes of the same names it gives every env, each
# checked by its group (a V_ref outside the accepted range, S_ref outside the margin's
# clip range, a speed clip that is not positive or a negative latency: ConfigError).
CoreSettings = flat_record("CoreSettings", CoreGroups)


def ended_terms(worst: Mapping[str, float], fall_penalty: float, cut_off: int) -> Dict[str, float]:
    """The reward terms of a step that ends the episode (a fall or a blow-up).

    The step costs the worst of every term (``worst``: the weighted worst cost of each,
    W their sum), ``fall_penalty`` once and W for each of the ``cut_off`` steps it cuts
    off, so an episode that ends early returns less than any that stays up.
    """
    terms = {name: -cost for name, cost in worst.items()}
    terms["fall"] = -fall_penalty
    terms["termination"] = -float(sum(worst.values())) * max(0, cut_off)
    return terms


def policy_layout(
    env: Any,
    action_layout: Sequence[Tuple[str, float, float]],
    observation_extra: Optional[Mapping[str, Any]] = None,
    **extra: Any,
) -> Dict[str, Any]:
    """What an exported policy of ``env`` must carry: its env id, sample period and when it
    acts, its observation layout (plus ``observation_extra``) and its linear action map
    (``(name, low, high)`` each), and ``extra`` (the gait it stands on)."""
    return {
        "env_id": env.env_id,
        "control_period_s": float(env.control_period_s),
        "acts_every": env.acts_every,
        "observation": {
            "fields": [f._asdict() for f in env.observation_fields],
            **(observation_extra or {}),
        },
        "action": {
            "map": "linear",
            "fields": [{"name": n, "low": lo, "high": hi} for n, lo, hi in action_layout],
        },
        **extra,
    }


class EnvCore(gym.Env):
    """The shared core of the DOGZILLA envs: model, episodes, termination (see module).

    :meth:`_init_core` keeps an env's grouped settings as :attr:`settings` and the
    fields of :data:`CoreSettings` as attributes of the same names (each env documents
    them among its keywords; a calibration moves ``latency_s`` and ``randomize_options``).
    """

    latency_s: float  # (the one a calibration adds its servo delay to)
    randomize_options: Optional[SimOptions]

    def _init_core(self, settings: EnvSettings) -> None:
        """Keep the grouped settings; the core's, flat, as attributes of the same names."""
        self.settings = settings
        core = CoreSettings.pick(settings.keywords())
        for f in dataclasses.fields(core):
            setattr(self, f.name, getattr(core, f.name))
        self.target_speed = self.target_speed_mps
        self.episode_randomization: Dict[str, Any] = {}
        self.world = randomization.World(latency_s=self.latency_s)

    @property
    def worst_margin_error_m(self) -> float:
        """The largest |S_ref - S| a margin clipped into [floor, ceiling] leaves, m."""
        return max(
            self.stability_ref_m - self.margin_floor_m, self.margin_ceiling_m - self.stability_ref_m
        )

    def _calibrate(
        self,
        calibration: Union[str, Path, Calibration, None],
        servo_speed_limit_radps: Union[None, float, np.ndarray] = None,
    ) -> None:
        """Adopt a robot's calibration (a file path or a ``Calibration``; None: nominal).

        Its servo delay (the largest of the joint kinds) adds to ``latency_s`` and moves
        the randomised latency range by its difference to the nominal servo's; its speed
        limit replaces a ``servo_speed_limit_radps`` of None (the limit on how fast
        targets may change, rad/s); its deadband shapes the targets (``_deadband_rad``).
        """
        self.servo_speed_limit_radps = servo_speed_limit_radps
        if isinstance(calibration, (str, Path)):
            calibration = load_calibration(calibration)
        self.calibration: Optional[Calibration] = calibration
        servos = calibration.servos if calibration is not None else None
        self._deadband_rad: Optional[np.ndarray] = None
        if servos is None:
            return
        delay_s = float(servos.per_joint("delay_s").max())
        self.latency_s += delay_s
        # randomised latency is drawn around this robot's delay, not the nominal servo's
        shift_s = delay_s - NOMINAL_SERVO.delay_s
        options = self.randomize_options or SimOptions(randomize=True)
        low, high = options.latency_range_s
        self.randomize_options = dataclasses.replace(
            options, latency_range_s=(max(0.0, low + shift_s), max(0.0, high + shift_s))
        )
        if self.servo_speed_limit_radps is None:
            self.servo_speed_limit_radps = model_lib.servo_arrays(servos, "max_speed_radps")
        if np.any(servos.per_joint("deadband_rad") > 0):
            self._deadband_rad = model_lib.servo_arrays(servos, "deadband_rad")

    def _build_model(
        self,
        settings: physics.PhysicsSettings,
        calibration: Optional[Calibration] = None,
        payload: bool = True,
    ) -> None:
        """The nominal model (for ``calibration``, if any) with ``settings`` applied.

        ``payload`` adds the massless payload body a disturbed world loads (it is part of
        the model, so it changes the simulation only when a world gives it mass).
        """
        extend = randomization.add_payload_body if payload else None
        self.sim = sim.Simulation(calibration, extend_spec=extend)
        self.physics = settings
        physics.apply(self.sim.model, self.physics)
        self.nominal_model = self.sim.model
        self.model = self.nominal_model
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self._calibration_built = calibration
        self._rough_nominal: Optional[mujoco.MjModel] = None
        self._shared: Dict[int, Tuple[mujoco.MjModel, randomization.NominalShared]] = {}

    def _episode_nominal(
        self, disturbances: Union[None, str, randomization.DisturbanceRanges]
    ) -> mujoco.MjModel:
        """The nominal model an episode is drawn from: the env's, or for disturbances that
        may draw rough floors the same model with the floor a height field (held flat;
        built once, on first use, so envs without rough floors never carry one).

        The height field takes the floor geom's place, so every id, size and state layout
        of :attr:`sim` holds for both.
        """
        if not randomization.wants_rough_floor(disturbances):
            return self.nominal_model
        if self._rough_nominal is None:

            def extend(spec: mujoco.MjSpec) -> None:
                randomization.add_payload_body(spec)
                model_lib.add_rough_floor(spec)

            rough = sim.Simulation(self._calibration_built, extend_spec=extend).model
            physics.apply(rough, self.physics)
            n = model_lib.ROUGH_FLOOR_SAMPLES
            model_lib.set_floor_heights(rough, np.zeros((n, n)))
            self._rough_nominal = rough
        return self._rough_nominal

    def _draw_target_speed(self, options: Mapping[str, Any]) -> None:
        """This episode's V_ref: ``options["target_speed_mps"]``, drawn from the range, or
        the keyword's."""
        if "target_speed_mps" in options:
            self.target_speed = check_target_speed(options["target_speed_mps"], "target_speed_mps")
        elif self.target_speed_range_mps is not None:
            lo, hi = self.target_speed_range_mps
            self.target_speed = float(self.np_random.uniform(lo, hi))
        else:
            self.target_speed = self.target_speed_mps

    def _draw_model(
        self, disturbances: Union[None, str, randomization.DisturbanceRanges], duration_s: float
    ) -> None:
        """This episode's model, world and randomisation, and fresh data for the model
        (:func:`randomization.episode_model`: nominal, randomised and/or disturbed)."""
        nominal = self._episode_nominal(disturbances)
        self.model, self.world, self.episode_randomization = randomization.episode_model(
            nominal,
            self.np_random,
            disturbances,
            self.randomize,
            self.randomize_options,
            self.control_period_s,
            duration_s,
            self.latency_s,
            self._nominal_shared(nominal),
        )
        self.data = mujoco.MjData(self.model)

    def _nominal_shared(self, nominal: mujoco.MjModel) -> randomization.NominalShared:
        """What the episodes drawn from ``nominal`` share (made on first use, kept)."""
        kept = self._shared.get(id(nominal))
        if kept is None or kept[0] is not nominal:
            kept = (nominal, randomization.NominalShared(nominal))
            self._shared[id(nominal)] = kept
        return kept[1]

    def _fell(self, tilt_deg: float, base_height_m: float) -> bool:
        """Whether the robot has fallen: tilted past ``fall_tilt_deg`` or its base below
        ``min_base_height_m``."""
        return bool(tilt_deg > self.fall_tilt_deg or base_height_m < self.min_base_height_m)

    @staticmethod
    def _reward_into(info: Dict[str, Any], terms: Mapping[str, float]) -> float:
        """Put the weighted terms into ``info`` (``reward_<term>``); the reward, their sum."""
        info.update({f"reward_{k}": v for k, v in terms.items()})
        return float(sum(terms.values()))
