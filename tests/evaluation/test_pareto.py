"""``pareto``: a multi-objective Optuna study of speed, cost of transport and minimum margin.

The front is checked against every completed trial read back from Optuna's own storage
with a few lines of numpy (not the module's dominance function); a gait known to fall in
its first cycle is queued into the study and must end failed, off the front.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from dogzilla_gait.envs.evaluate import evaluate_params
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.policies.gait_file import load_gait_file
from dogzilla_gait.train import pareto
from tests.train.conftest import REPO, cli

TINY = {
    "seed": 1,
    "env": {"action_fields": ["xs_mm", "xg_mm", "zm_mm", "beta", "period_s"]},
    "pareto": {
        "population_size": 4,
        "n_trials": 6,
        "cycles": 2,
        "warmup_cycles": 1,
        "phase_orders": ["walk", "trot"],
        "shapes": ["rectangle", "ellipse"],
    },
}
# A trot with a 30 mm step and duty factor 0.56 on a 1.06 s cycle: the body tips over in
# the first cycle (tilt beyond the env's 40 deg), in the nominal world.
FALLING = {
    "xs_mm": 1.78,
    "xg_mm": 23.57,
    "zm_mm": 29.97,
    "beta": 0.56,
    "period_s": 1.06,
    "phase_order": "trot",
    "shape": "rectangle",
}
STUDY = "pareto"
# maximise speed, minimise cost of transport, maximise the minimum margin
SIGNS = np.array([-1.0, 1.0, -1.0])  # turns every objective into one to minimise


def completed_values(url):
    """Trial numbers and objective values of every COMPLETE trial, from Optuna's storage."""
    import optuna

    study = optuna.load_study(study_name=STUDY, storage=url)
    done = [t for t in study.get_trials() if t.state.name == "COMPLETE"]
    return [t.number for t in done], np.array([t.values for t in done]), study


@pytest.fixture(scope="module")
def pareto_run(tmp_path_factory):
    import optuna

    root = tmp_path_factory.mktemp("pareto")
    config = root / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    url = f"sqlite:///{root / 'study.db'}"
    study = optuna.create_study(
        study_name=STUDY, storage=url, directions=["maximize", "minimize", "maximize"]
    )
    study.enqueue_trial(FALLING)  # trial 0
    out = root / "out"
    proc = cli(
        "pareto",
        "--config",
        str(config),
        "--out",
        str(out),
        "--storage",
        url,
        "--reference",
        "configs/gaits/fast.json",
        "--no-progress",
    )
    doc = json.loads((out / pareto.JSON_FILE).read_text())
    return root, out, url, doc, proc


def test_the_front_is_exactly_the_non_dominated_completed_trials(pareto_run):
    _, _, url, doc, _ = pareto_run
    numbers, values, _ = completed_values(url)
    assert len(numbers) == TINY["pareto"]["n_trials"]
    f = values * SIGNS
    # trial i is dominated when some trial is no worse everywhere and better somewhere
    no_worse = np.all(f[None, :, :] <= f[:, None, :], axis=2)
    better = np.any(f[None, :, :] < f[:, None, :], axis=2)
    dominated = np.any(no_worse & better, axis=1)
    expected = {n for n, d in zip(numbers, dominated) if not d}
    front = {row["trial"] for row in doc["front"]}
    assert front == expected and front
    for row in doc["front"]:
        i = numbers.index(row["trial"])
        assert [row["objectives"][m] for m in pareto.OBJECTIVE_NAMES] == pytest.approx(values[i])
        # the objectives are the evaluator's own metrics of that rollout
        assert row["objectives"]["mean_speed_mps"] == row["metrics"]["mean_speed_mps"]
        assert row["objectives"]["cost_of_transport"] == row["metrics"]["cost_of_transport"]
    assert doc["trials"]["completed"] == len(numbers)


def test_a_gait_that_falls_is_a_failed_trial_and_off_the_front(pareto_run):
    _, _, url, doc, _ = pareto_run
    _, _, study = completed_values(url)
    fallen = study.trials[0]
    assert fallen.params["phase_order"] == "trot"
    assert fallen.params["beta"] == pytest.approx(FALLING["beta"])
    assert fallen.state.name == "FAIL" and fallen.values is None
    assert fallen.user_attrs["excluded"].startswith("fell")
    assert {"trial": 0, "reason": fallen.user_attrs["excluded"]} in doc["excluded"]
    assert 0 not in {row["trial"] for row in doc["front"]}
    assert 0 not in {row["trial"] for row in doc["completed"]}
    for row in doc["front"]:  # nothing on the front fell or fails the realism gate
        m = row["metrics"]
        assert m["falls"] == 0
        assert m["contact_slip_mm"] <= 5.0
        assert abs(m["mean_speed_mps"]) <= 1.1 * abs(m["kinematic_speed_mps"]) + 1e-12


def test_the_searched_swing_shape_is_the_one_the_rollout_walked(pareto_run):
    _, _, url, doc, _ = pareto_run
    numbers, values, study = completed_values(url)
    shapes = {study.trials[n].params["shape"] for n in numbers}
    assert shapes == {"rectangle", "ellipse"}  # both searched (seed 1)
    row = next(r for r in doc["completed"] if r["shape"] == "ellipse")
    trial = study.trials[row["trial"]]
    params = dict(trial.params)
    base = DogzillaGaitEnv(**TINY["env"]).base_params
    speeds = {}
    for shape in ("ellipse", "rectangle"):
        env = DogzillaGaitEnv(max_cycles=2, **TINY["env"])
        try:
            gait = base.replace(**dict(params, shape=shape))
            speeds[shape] = evaluate_params(env, gait, 0.15, seed=0, cycles=2)["mean_speed_mps"]
        finally:
            env.close()
    # the stored objective is the ellipse's rollout, not the rectangle's
    assert row["mean_speed_mps"] == pytest.approx(speeds["ellipse"], rel=1e-9)
    assert speeds["rectangle"] != pytest.approx(speeds["ellipse"], rel=1e-3)


def test_reference_gaits_are_evaluated_alike_and_placed_on_the_front(pareto_run):
    _, _, _, doc, _ = pareto_run
    labels = [r["label"] for r in doc["references"]]
    assert labels[0] == "thesis"
    assert labels[1:] == [f"fast {v:.2f}" for v in (0.05, 0.10, 0.15, 0.20, 0.25, 0.30)]
    # the thesis gait, run here in the same world, cycles and seed at its own sample period
    thesis = load_gait_file(REPO / "configs" / "gaits" / "thesis.json")
    env = DogzillaGaitEnv(control_period_s=thesis.sample_period_s, max_cycles=2)
    try:
        mine = evaluate_params(env, thesis.params, 0.15, seed=0, cycles=2, warmup_cycles=1)
    finally:
        env.close()
    placed = doc["references"][0]["metrics"]
    for key in ("mean_speed_mps", "cost_of_transport", "stability_margin_min_m"):
        assert placed[key] == pytest.approx(mine[key], rel=1e-9)
    front = np.array([[r["objectives"][m] for m in pareto.OBJECTIVE_NAMES] for r in doc["front"]])
    for ref in doc["references"]:
        if ref["excluded"] is not None:
            assert ref["dominated_by"] is None
            continue
        x = np.array([ref["objectives"][m] for m in pareto.OBJECTIVE_NAMES]) * SIGNS
        beats = np.all(front * SIGNS <= x, axis=1) & np.any(front * SIGNS < x, axis=1)
        assert ref["dominated_by"] == [doc["front"][j]["trial"] for j in np.flatnonzero(beats)]


def test_pareto_writes_plot_table_and_trials(pareto_run):
    _, out, _, doc, proc = pareto_run
    from matplotlib.image import imread

    image = imread(out / pareto.PLOT_FILE)
    assert image.shape[0] > 400 and image.shape[1] > 600
    table = (out / pareto.TABLE_FILE).read_text()
    assert "on the front" in table and "thesis" in table and table in proc.stdout + "\n"
    trials = (out / pareto.TRIALS_FILE).read_text().splitlines()
    assert trials[0].startswith("study,trial,state,mean_speed_mps,cost_of_transport,")
    assert doc["kind"] == "dogzilla-gait/pareto" and doc["status"] == "finished"
    assert "Warning" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_a_bad_config_or_a_refused_study_leaves_no_folder(pareto_run, tmp_path):
    root, _, url, _, _ = pareto_run
    bad = tmp_path / "bad.yaml"
    for key, name in (("phase_orders", "gallop"), ("shapes", "circle")):
        bad.write_text(yaml.safe_dump({"pareto": {key: [name]}}))
        proc = cli("pareto", "--config", str(bad), "--out", str(tmp_path / "a"), check=False)
        assert proc.returncode != 0 and name in proc.stderr
        assert not (tmp_path / "a").exists()
    # the study of the fixture was made with another search box: refused after the
    # folder's first files were written, which go again
    other = dict(TINY, env={"action_fields": ["xs_mm", "xg_mm"]})
    config = tmp_path / "other.yaml"
    config.write_text(yaml.safe_dump(other))
    out = tmp_path / "b" / "c"
    proc = cli("pareto", "--config", str(config), "--out", str(out), "--storage", url, check=False)
    assert proc.returncode != 0 and "was made for" in proc.stderr
    assert not (tmp_path / "b").exists()


def test_dominated_by_on_hand_made_points():
    front = np.array([[0.2, 5.0, -0.01], [0.1, 2.0, -0.02]])
    points = np.array(
        [
            [0.15, 6.0, -0.03],  # worse than the first in all three
            [0.2, 5.0, -0.01],  # equal to the first: not dominated
            [0.05, 2.0, -0.02],  # slower than the second, equal otherwise
            [0.3, 1.0, 0.0],  # better than both
        ]
    )
    assert pareto.dominated_by(points, front).tolist() == [
        [True, False],
        [False, False],
        [False, True],
        [False, False],
    ]


def test_the_report_shows_the_front_of_a_pareto_json(pareto_run, tmp_path):
    from tests.evaluation.conftest import gait_file

    _, out, _, doc, _ = pareto_run
    gait = gait_file(tmp_path)
    report = tmp_path / "report"
    args = ["evaluate", "--gait", str(gait), "--cycles", "2", "--video-size", "160x120"]
    refused = cli(*args, "--report", str(report), "--pareto", str(gait), check=False)
    assert refused.returncode != 0 and "is not a pareto.json" in refused.stderr
    assert not report.exists()
    cli(
        *args,
        "--render-quality",
        "fast",
        "--report",
        str(report),
        "--pareto",
        str(out / pareto.JSON_FILE),
    )
    page = (report / "report.html").read_text()
    assert "<h2>Pareto front</h2>" in page and 'src="pareto.png"' in page
    assert (report / "pareto.png").stat().st_size > 10_000
    for row in doc["front"]:
        assert f"trial {row['trial']}</td>" in page
    for ref in doc["references"]:
        assert f">{ref['label']}</td>" in page
