"""The envs' shared core: one settings rule, the early-end charge, the TG's gait file."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from dogzilla_gait.envs.base import CoreSettings, ended_terms
from dogzilla_gait.envs.residual_env import resolve_gait_path
from dogzilla_gait.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = dict(
    target_speed_mps=0.1,
    target_speed_range_mps=None,
    stability_ref_m=0.01,
    fall_penalty=10.0,
    control_period_s=0.02,
    settle_s=0.3,
    fall_tilt_deg=40.0,
    min_base_height_m=0.05,
    margin_floor_m=-0.05,
    margin_ceiling_m=0.10,
    speed_error_clip_mps=0.5,
    latency_s=0.0,
    randomize=False,
    randomize_options=None,
)


def test_settings_are_frozen_and_checked_once_for_both_envs():
    settings = CoreSettings.pick({**SETTINGS, "unrelated_keyword": 1})
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.latency_s = 1.0  # type: ignore[misc]
    for bad in (
        {"stability_ref_m": 0.2},
        {"speed_error_clip_mps": 0.0},
        {"latency_s": -0.01},
        {"target_speed_range_mps": (0.3, 0.1)},
    ):
        with pytest.raises(ConfigError):
            CoreSettings(**{**SETTINGS, **bad})


def test_an_early_end_costs_the_worst_step_the_penalty_and_each_cut_off_step():
    terms = ended_terms({"velocity": 1.0, "stability": 2.0}, fall_penalty=10.0, cut_off=3)
    assert terms == {"velocity": -1.0, "stability": -2.0, "fall": -10.0, "termination": -9.0}
    assert ended_terms({"velocity": 1.0}, 10.0, cut_off=-2)["termination"] == 0.0


def test_the_gait_file_is_found_from_the_package_or_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no configs/ here: the shipped gait is the package's
    shipped = ROOT / "dogzilla_gait/policies/gaits/fast.json"
    assert resolve_gait_path("configs/gaits/fast.json") == shipped
    (tmp_path / "mine.json").write_text("{}")
    assert resolve_gait_path("mine.json") == Path("mine.json")
    with pytest.raises(ConfigError, match="gait_file="):
        resolve_gait_path("configs/gaits/no-such-table.json")
