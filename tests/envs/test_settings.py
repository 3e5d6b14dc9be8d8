"""The envs' grouped settings: flat keywords in, frozen groups kept, the same keys as ever.

The defaults pinned here are the ones docs/configs.md gives each env (where an env's
default differs from another's), and the unknown-keyword message is Python's own form,
so none of the numbers come from the settings code under test.
"""

from __future__ import annotations

import dataclasses
import inspect

import gymnasium
import pytest

from dogzilla_gait.envs import ENV_ID, register_envs
from dogzilla_gait.envs.command_env import CommandSettings, DogzillaCommandEnv
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv, GaitSettings
from dogzilla_gait.envs.randomization import SimOptions
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv, ResidualSettings
from dogzilla_gait.envs.settings import (
    EnvSettings,
    SpeedReward,
    StabilityReward,
    Termination,
    Timing,
)
from dogzilla_gait.envs.steer_env import DogzillaSteerEnv, SteerSettings
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies import command_gait

ENVS = (
    (DogzillaGaitEnv, GaitSettings),
    (DogzillaResidualEnv, ResidualSettings),
    (DogzillaSteerEnv, SteerSettings),
    (DogzillaCommandEnv, CommandSettings),
)


def defaults(cls: type) -> dict:
    return {
        name: p.default
        for name, p in inspect.signature(cls.__init__).parameters.items()
        if name != "self"
    }


@pytest.mark.parametrize("cls", [c for c, _ in ENVS], ids=lambda c: c.__name__)
def test_an_unknown_keyword_fails_as_python_says_it(cls):
    with pytest.raises(TypeError) as caught:
        cls(fall_tilt_deg=30.0, bogus=1)
    expected = f"{cls.__name__}.__init__() got an unexpected keyword argument 'bogus'"
    assert str(caught.value) == expected


def test_gym_make_takes_a_flat_keyword_into_its_group_and_attribute():
    register_envs()
    env = gymnasium.make(ENV_ID, fall_tilt_deg=30, latency_s=0.01, max_cycles=3)
    core = env.unwrapped
    assert core.settings.termination == Termination(fall_tilt_deg=30.0)
    assert type(core.settings.termination.fall_tilt_deg) is float  # a YAML int, as a float
    assert core.fall_tilt_deg == 30.0 and core.latency_s == 0.01 and core.max_cycles == 3
    assert core.settings.timing.latency_s == 0.01
    with pytest.raises(dataclasses.FrozenInstanceError):
        core.settings.timing.latency_s = 0.0  # type: ignore[misc]
    env.close()


def test_the_defaults_that_differ_per_env_are_each_envs():
    gait, residual = defaults(DogzillaGaitEnv), defaults(DogzillaResidualEnv)
    steer, command = defaults(DogzillaSteerEnv), defaults(DogzillaCommandEnv)
    assert (gait["latency_s"], residual["latency_s"], steer["latency_s"]) == (0.0, 0.04, 0.0)
    assert (gait["stability_weight"], residual["stability_weight"]) == (1000.0, 50.0)
    assert (gait["velocity_weight"], residual["velocity_weight"]) == (400.0, 20.0)
    assert (gait["phase_order"], steer["phase_order"]) == ("walk", "trot")
    assert (gait["beta"], gait["period_s"], steer["beta"], steer["period_s"]) == (
        0.75,
        0.6,
        0.6,
        0.4,
    )
    assert (gait["action_fields"], steer["action_fields"][:2]) == (
        ("xs_mm", "xg_mm", "zm_mm", "beta"),
        ("zm_mm", "beta"),
    )
    assert command["max_half_cycles"] == 20 and "render_mode" not in command
    assert "impratio" not in residual and "disturb" in residual


@pytest.mark.parametrize("cls, settings", ENVS, ids=lambda c: getattr(c, "__name__", ""))
def test_the_signature_is_the_groups_flattened(cls, settings):
    assert defaults(cls) == settings().keywords()
    assert settings.from_keywords(settings().keywords(), "here") == settings()
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    assert all(p.kind is p.KEYWORD_ONLY for p in params)


def test_the_steer_and_command_envs_hand_their_groups_to_the_cycle_machinery():
    steer = DogzillaSteerEnv(fall_tilt_deg=35, latency_s=0.02, max_cycles=3, gain_vx=1.5)
    assert isinstance(steer.settings, SteerSettings)
    assert (steer.fall_tilt_deg, steer.latency_s, steer.max_cycles) == (35.0, 0.02, 3)
    # the base gait: the gait env's defaults with the steering table's categorical fields
    assert steer.base_params.phase_order == "trot" and steer.base_params.period_s == 0.6
    assert steer.base_row["gain_vx"] == 1.5 and steer.base_row["beta"] == 0.6
    command = DogzillaCommandEnv(max_half_cycles=7, stability_weight=500)
    assert isinstance(command.settings, CommandSettings)
    assert (command.max_cycles, command.max_half_cycles, command.stability_weight) == (7, 7, 500)
    assert command.base_row["period_s"] == command_gait.PERIOD_S
    assert command.base_params.phase_order == command_gait.PHASE_ORDER


def test_config_values_are_taken_by_their_groups():
    options = {"latency_range_s": [0.05, 0.06]}
    settings = ResidualSettings.from_keywords({"randomize_options": options}, "here")
    assert settings.randomization.randomize_options == SimOptions(latency_range_s=(0.05, 0.06))
    for settings_cls, bad in (
        (GaitSettings, {"stability_ref_m": 0.2}),
        (GaitSettings, {"speed_error_clip_mps": 0.0}),
        (ResidualSettings, {"latency_s": -0.01}),
        (GaitSettings, {"target_speed_range_mps": (0.3, 0.1)}),
        (GaitSettings, {"render_quality": "best"}),
        (SteerSettings, {"tracking_error_clip": 0.0}),
        (CommandSettings, {"command_vx_range_mps": (0.3, -0.1)}),
    ):
        with pytest.raises(ConfigError):
            settings_cls.from_keywords(bad, "here")


def test_a_keyword_in_two_groups_and_a_change_the_target_lacks_are_refused():
    @dataclasses.dataclass(frozen=True)
    class Twice(EnvSettings):
        speed: SpeedReward = SpeedReward()
        other: StabilityReward = StabilityReward()

    with pytest.raises(TypeError, match="stability_ref_m"):
        Twice.keyword_table()
    with pytest.raises(TypeError, match="render_mode"):
        CommandSettings().keywords_for(ResidualSettings, render_mode=None)
    shared = SteerSettings(timing=Timing(latency_s=0.03)).keywords_for(GaitSettings)
    assert shared["latency_s"] == 0.03 and shared["target_speed_mps"] == 0.1
