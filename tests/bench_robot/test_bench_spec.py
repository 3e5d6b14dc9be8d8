"""The bench robot's spec: JSON and ``random:SEED``, every bad input one line with a fix."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dogzilla_gait.bench_robot.spec import (
    FIELDS,
    PER_SERVO,
    RANGES,
    BenchSpec,
    draw_spec,
    load_spec,
)
from dogzilla_gait.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
CLI = REPO / ".venv" / "bin" / "dogzilla-gait"


def test_random_seed_is_deterministic_and_seeds_differ():
    assert load_spec("random:7") == load_spec("random:7")
    assert load_spec("random:7") != load_spec("random:8")
    a, b = draw_spec(7), draw_spec(8)
    assert a.backlash_rad != b.backlash_rad and a.l2_m != b.l2_m


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_drawn_robot_lies_in_the_documented_ranges(seed):
    spec = draw_spec(seed)
    for name, (low, high) in RANGES.items():
        values = np.atleast_1d(getattr(spec, name))
        if name in ("kp_nm_per_rad", "kd_nms_per_rad"):  # a robot-wide value, ±15 % per servo
            low, high = 0.85 * low, 1.15 * high
        assert np.all((values >= low) & (values <= high)), name
        assert len(values) == (12 if name in PER_SERVO else 1)


def test_a_json_spec_sets_fields_and_keeps_the_rest(tmp_path):
    path = tmp_path / "robot.json"
    path.write_text(
        json.dumps({"backlash_rad": 0.01, "zero_offset_deg": list(range(12)), "l2_m": 0.061})
    )
    spec = load_spec(str(path))
    assert spec.backlash_rad == (0.01,) * 12
    assert spec.zero_offset_deg == tuple(float(v) for v in range(12))
    assert spec.l2_m == 0.061 and spec.l3_m == BenchSpec().l3_m
    # what to_json writes is a spec again, the same one
    again = tmp_path / "again.json"
    again.write_text(json.dumps(draw_spec(5).to_json()))
    assert load_spec(str(again)) == draw_spec(5)
    assert set(draw_spec(5).to_json()) == set(FIELDS)


BAD_SPECS = [
    ({"backlash_gap": 0.01}, "unknown key 'backlash_gap'"),
    ({"backlash_rad": -0.01}, "backlash_rad: -0.01 is outside [0, 0.2]"),
    ({"coulomb_nm": [0.01] * 11}, "coulomb_nm: 11 values, not 12"),
    ({"stall_torque_nm": "strong"}, "stall_torque_nm: 'strong' is not a number"),
    ({"supply_v": math.nan}, "supply_v: nan is not finite"),
    ({"l2_m": 0.0}, "l2_m: 0 is outside (0, 0.1]"),
    ({"seed": -1}, "seed: -1 is not an integer >= 0"),
    ({"contact_dmin": 0.99, "contact_dmax": 0.9}, "contact_dmin 0.99 is above contact_dmax 0.9"),
]


@pytest.mark.parametrize("doc, message", BAD_SPECS)
def test_bad_specs_are_config_errors_naming_the_key(tmp_path, doc, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError) as info:
        load_spec(str(path))
    assert message in info.value.cause and info.value.fix
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "robot, message",
    [
        ("random:x", "the seed is not an integer"),
        ("random:-3", "the seed is not an integer"),
        ("/nonexistent/robot.json", "cannot read robot spec"),
    ],
)
def test_bad_robot_names_are_config_errors(robot, message):
    with pytest.raises(ConfigError, match=message):
        load_spec(robot)


def run_emulate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(CLI), "emulate", "--pty", "--duration", "5", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=str(REPO),
    )


@pytest.mark.parametrize("doc, message", BAD_SPECS[:5])
def test_the_cli_refuses_a_bad_spec_in_one_line_before_the_pty(tmp_path, doc, message):
    pytest.importorskip("mujoco")
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    result = run_emulate("--sim", "--robot", str(path))
    assert result.returncode == 2
    cause, *fix = result.stderr.strip().splitlines()  # the project's error: cause, then fix
    assert message in cause and "Traceback" not in result.stderr
    assert len(fix) == 1 and "fix:" in fix[0]
    assert "PTY " not in result.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--robot", "random:1"], "--robot need --sim"),
        (["--sim", "--robot", "random:1", "--slope-deg", "5"], "--slope-deg cannot be combined"),
        (["--sim", "--robot", "random:1", "--foot-friction", "1,1,1,1"], "--foot-friction cannot"),
        (["--sim", "--robot", "random:one"], "the seed is not an integer"),
    ],
)
def test_the_cli_refuses_robot_options_that_do_not_fit(args, message):
    pytest.importorskip("mujoco")
    result = run_emulate(*args)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert "PTY " not in result.stdout
