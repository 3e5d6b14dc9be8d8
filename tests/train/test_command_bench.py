"""``bench commands``: a table walked through the command env as deploy would walk it, and one
evaluator for table and policy, its statistics recomputed from the per-episode numbers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from dogzilla_gait.envs.command_env import DogzillaCommandEnv
from dogzilla_gait.policies import command_gait
from dogzilla_gait.policies.command_table import ROW_FIELDS, load_steering
from dogzilla_gait.policies.steer import Twist
from dogzilla_gait.train import command_eval
from dogzilla_gait.train.command_eval import (
    HeldOut,
    TableController,
    run_episode,
    score_controller,
    table_action,
)
from tests.train.conftest import cli

TABLE = "configs/gaits/steer.json"


@pytest.fixture(scope="module")
def table():
    return load_steering(TABLE)


def test_a_node_walks_the_row_the_table_holds(table):
    # at a node the table's interpolated strokes are the row's gains times the command:
    # the same action as the command gait's own conversion of that row
    for node, row in table.rows.items():
        if not row.reachable:
            continue
        action = table_action(table, row.command)
        expected = command_gait.row_action(row.command, dict(zip(ROW_FIELDS, row.values)))
        np.testing.assert_allclose(action, expected, atol=1e-6, err_msg=str(node))


def test_between_nodes_the_env_runs_the_tables_strokes(table):
    # inside the action's bounds the command env's half cycle has exactly the strokes
    # deploy would send for the table at that command (thesis eq. 13 per leg)
    command = Twist(0.13, 0.02, 0.4)
    _, strokes = table.gait_for(command)
    gait = command_gait.half_cycle_gait(command, table_action(table, command))
    want = np.stack([strokes.xg_mm - strokes.xs_mm, strokes.yg_mm - strokes.ys_mm], axis=1)
    np.testing.assert_allclose(gait.strokes_mm, want, atol=1e-3)


def test_a_refused_command_is_scored_as_not_walked(table):
    env = DogzillaCommandEnv(max_half_cycles=6)
    corner = Twist(0.3, 0.1, -1.5)  # an unreachable node of the shipped table
    episode = run_episode(env, TableController(table), corner, seed=1)
    assert episode["refused"] and not episode["fell"]
    assert episode["vx_error_mps"] == pytest.approx(0.3)
    assert episode["wz_error_radps"] == pytest.approx(1.5)
    # the tracking error is the mean of each axis' error over its half-range of the box
    half = np.array(env.half_ranges)
    assert episode["tracking"] == pytest.approx(np.mean(np.array([0.3, 0.1, 1.5]) / half))


def test_marking_time_on_a_zero_command_tracks_it():
    class MarkTime:  # no correction of a zero command's zero strokes: stepping on the spot
        def start(self, command):
            return True

        def act(self, obs):
            return np.zeros(command_gait.ACTION_SIZE, dtype=np.float32)

    scored = score_controller(MarkTime(), HeldOut(((0.0, 0.0, 0.0),), ("flat",), 8))
    (episode,) = scored["flat"]
    assert episode["vx_error_mps"] < 0.04 and episode["wz_error_radps"] < 0.15
    assert not episode["fell"] and not episode["refused"]


def test_held_out_commands_fill_the_box_and_repeat():
    box = ((-0.15, 0.3), (-0.1, 0.1), (-1.5, 1.5))
    commands = np.array(command_eval.held_out_commands(box, 400))
    assert commands.shape == (400, 3)
    low, high = np.array(box).T
    assert np.all(commands >= low) and np.all(commands <= high)
    # uniform draws: each axis' mean within 4 standard errors of the box's centre
    se = (high - low) / np.sqrt(12 * 400)
    assert np.all(np.abs(commands.mean(axis=0) - (low + high) / 2) < 4 * se)
    assert command_eval.held_out_commands(box, 5) == command_eval.held_out_commands(box, 5)


def test_bench_commands_short(tmp_path):
    out, doc_path = tmp_path / "cb", tmp_path / "cb.json"
    cli(
        "bench", "commands", "--short", "--seeds", "2", "--json", str(doc_path),
        "--out", str(out), "--no-progress", timeout=600,
    )  # fmt: skip
    doc = json.loads(doc_path.read_text())
    assert doc["worlds"] == ["flat", "randomized", "disturbed", "rough"] and doc["seeds"] == 2
    assert len(doc["commands"]) == 3 and doc["half_cycles"] == 6
    for method in ("grid", "policy"):
        for seed in ("0", "1"):
            cost = doc["costs"][method][seed]
            assert 0 < cost["sim_s"] <= 1.1 * doc["budget_sim_s"] + 5
    for row in doc["rows"]:
        per_seed = [
            np.mean([e["tracking"] for e in doc["episodes"][row["method"]][s][row["world"]]])
            for s in ("0", "1")
        ]
        x = np.array(per_seed)
        half = stats.t.ppf(0.975, 1) * stats.sem(x)
        assert row["tracking"] == pytest.approx(x.mean())
        assert row["tracking_ci"] == pytest.approx(half)
    for world, ratio in doc["ratios"].items():
        by = {r["method"]: r for r in doc["rows"] if r["world"] == world}
        assert ratio == pytest.approx(by["policy"]["tracking"] / by["grid"]["tracking"])


def test_bench_commands_refuses_bad_input_before_any_folder(tmp_path):
    out = tmp_path / "never"
    proc = cli("bench", "commands", "--budget", "0", "--out", str(out), check=False)
    assert proc.returncode != 0 and "--budget" in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()
    proc = cli("bench", "commands", "--worlds", "moon", "--out", str(out), check=False)
    assert proc.returncode != 0 and "moon" in proc.stderr and not out.exists()


@pytest.mark.slow
@pytest.mark.timeout(6 * 3600)
def test_the_policy_tracks_better_than_the_grid_at_equal_budget(tmp_path):
    # the full bench (hours on 2 cores): in disturbed and rough held-out worlds the
    # policy's mean tracking error is at most 0.8 x the grid's and it falls no more often;
    # on flat nominal ground it is within 10 % of the grid's
    doc_path = tmp_path / "commands.json"
    cli("bench", "commands", "--json", str(doc_path), "--out", str(tmp_path / "runs"),
        "--no-progress", timeout=6 * 3600)  # fmt: skip
    doc = json.loads(doc_path.read_text())
    by = {(r["world"], r["method"]): r for r in doc["rows"]}
    for world in ("disturbed", "rough"):
        assert doc["ratios"][world] <= 0.8, world
        assert by[(world, "policy")]["falls"] <= by[(world, "grid")]["falls"], world
    assert doc["ratios"]["flat"] <= 1.1
