"""The steering search: ``search --config`` with a ``steer:`` section writes a v2 table.

A short search (a 2 x 1 x 2 grid, a few trials per node) through the command line; the
table it writes is read back with ``load_steering`` and held to the mirror (a left turn's
strokes are a right turn's, leg for leg across the body) and to the limits (a node the
legs cannot reach is unreachable, with the reason). The full grid is in the slow tier.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.command_table import ROW_FIELDS, CommandTable, load_steering
from dogzilla_gait.policies.kinematics import LEG_LIMIT_MM, LEG_NAMES
from dogzilla_gait.policies.steer import Twist
from dogzilla_gait.train import steer_search
from tests.train.conftest import REPO, cli, write_yaml

# (0.5 m/s, 3 rad/s): the outer feet's strokes are beyond LEG_LIMIT at every period long
# enough for the servos (the numbers checked below, not by the search).
SHORT = {
    "seed": 2,
    "env": {
        "command_vx_range_mps": [-0.15, 0.5],
        "command_wz_range_radps": [-3.0, 3.0],
        "phase_order": "trot",
        "shape": "ellipse",
    },
    "steer": {
        "grid": {"vx_mps": [0.1, 0.5], "vy_mps": [0.0], "wz_radps": [-3.0, 3.0]},
        "n_trials": 6,
        "cycles": 2,
        "warmup_cycles": 1,
        "workers": 2,
    },
}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("steer")
    config = write_yaml(root / "short_steer.yaml", SHORT)
    out = root / "out"
    t0 = time.perf_counter()
    proc = cli("search", "--config", str(config), "--out", str(out), timeout=120)
    return out, proc, time.perf_counter() - t0


def test_the_short_search_writes_a_table_that_loads_with_every_node(short_run):
    out, proc, wall_s = short_run
    table = load_steering(out / steer_search.TABLE_FILE)
    assert isinstance(table, CommandTable)
    assert table.axes == ((0.1, 0.5), (0.0,), (-3.0, 3.0))
    assert sorted(table.rows) == [(i, 0, k) for i in range(2) for k in range(2)]
    assert table.shape == "ellipse" and table.phase_order == "trot"
    summary = json.loads((out / steer_search.SUMMARY_FILE).read_text())
    assert len(summary["nodes"]) == 4 and sum(n["searched"] for n in summary["nodes"]) == 2
    ok = [n for n in summary["nodes"] if n["status"] == "ok"]
    assert ok and all("wz_error_rms_radps" in n["metrics"] for n in ok)
    assert "steering table" in proc.stdout and wall_s < 60


def test_the_mirrored_node_walks_the_mirror_image(short_run):
    out, _, _ = short_run
    table = load_steering(out / steer_search.TABLE_FILE)
    left, right = table.rows[(0, 0, 1)], table.rows[(0, 0, 0)]
    assert left.reachable and right.reachable
    assert right.metrics["mirrored"] and not left.metrics["mirrored"]
    fields = dict(zip(ROW_FIELDS, left.values))
    mirrored = dict(zip(ROW_FIELDS, right.values))
    assert mirrored == {**fields, "y_centre_mm": -fields["y_centre_mm"]}
    # leg for leg across the body (FL <-> FR, RL <-> RR) the strokes are mirrored in y
    _, s_left = table.gait_for(Twist(0.1, 0.0, 3.0))
    _, s_right = table.gait_for(Twist(0.1, 0.0, -3.0))
    swap = [LEG_NAMES.index(n) for n in ("FR", "FL", "RR", "RL")]
    np.testing.assert_allclose(s_right.xs_mm, s_left.xs_mm[swap], atol=1e-9)
    np.testing.assert_allclose(s_right.xg_mm, s_left.xg_mm[swap], atol=1e-9)
    np.testing.assert_allclose(s_right.ys_mm, -s_left.ys_mm[swap], atol=1e-9)


def test_a_node_beyond_the_legs_is_unreachable_with_the_reason(short_run):
    out, _, _ = short_run
    table = load_steering(out / steer_search.TABLE_FILE)
    for k in (0, 1):
        row = table.rows[(1, 0, k)]
        assert not row.reachable and row.values is None
        assert "leg limit" in row.reason and "servos" in row.reason
    # independent of the search: an outer foot (0.054 m beside the body's axis, from
    # the model's hip y) moves at vx + wz * 0.054 = 0.66 m/s, so over the stroke time
    # beta * T (beta >= 0.5) it fits the 70 mm of LEG_LIMIT x only for T <= 0.21 s,
    # about ten 20 ms samples, where the reason says the servos cannot follow
    foot_mps = 0.5 + 3.0 * 0.0541
    longest_period_s = (LEG_LIMIT_MM[0, 1] - LEG_LIMIT_MM[0, 0]) / 1000 / foot_mps / 0.5
    assert longest_period_s == pytest.approx(0.2115, abs=1e-3)


def test_the_default_grid_is_at_least_5_by_3_by_5_and_the_mirror_halves_it():
    grid = steer_search.SteerSearchConfig().steer.grid
    assert [len(a) for a in grid.axes] == [5, 3, 5]
    waves = steer_search.waves(grid)
    searched = [n for wave in waves for n in wave]
    assert len(searched) == len(set(searched)) == (75 - 5) // 2 + 5
    # every searched node after the first wave has a neighbour in an earlier wave
    done = set(waves[0])
    for wave in waves[1:]:
        for node in wave:
            assert set(steer_search.neighbours(grid, node)) & done
        done |= set(wave)


def test_the_shipped_config_loads():
    config = steer_search.load_steer_config(str(REPO / "configs" / "steer.yaml"))
    assert config.steer.workers == 2 and config.env.shape == "ellipse"


@pytest.mark.parametrize(
    "override, match",
    [
        ("env.command_vx_range_mps=[-0.15,0.9]", "vx_mps range .* not inside"),
        ("steer.grid.wz_radps=[-1.5,0.0,2.0]", "symmetric"),
        ("steer.grid.vx_mps=[0.0,0.4]", "leaves the env's command box"),
        ("steer.colour=red", "unknown key steer.'colour'"),
    ],
)
def test_bad_configs_are_one_line_config_errors(override, match):
    with pytest.raises(ConfigError, match=match) as caught:
        steer_search.load_steer_config(None, [override])
    assert "\n" not in str(caught.value)


def test_a_bad_steer_config_fails_on_the_command_line_in_one_line(tmp_path):
    bad = write_yaml(tmp_path / "bad.yaml", {**SHORT, "steer": {"colour": "red"}})
    proc = cli("search", "--config", str(bad), "--out", str(tmp_path / "o"), check=False)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    cause, fix = proc.stderr.strip().splitlines()  # the project's one-line cause, and a fix
    assert cause.startswith("dogzilla-gait: error:") and "colour" in cause
    assert fix.strip().startswith("fix:")
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_the_full_grid_fills_in_15_minutes_on_two_cores(tmp_path):
    out = tmp_path / "steer"
    t0 = time.perf_counter()
    cli("search", "--config", "configs/steer.yaml", "--out", str(out), timeout=1800)
    wall_s = time.perf_counter() - t0
    table = load_steering(out / steer_search.TABLE_FILE)
    assert len(table.rows) == 75 and wall_s < 15 * 60
    assert sum(row.reachable for row in table.rows.values()) >= 60
