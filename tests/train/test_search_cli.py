"""``search``: Optuna studies in SQLite, the objective, the gait table it writes."""

from __future__ import annotations

import csv
import json
import re

import pytest

from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import load_gait_file, model_hash
from dogzilla_gait.train import search, studies
from tests.train.conftest import TINY_SEARCH, cli, write_yaml


@pytest.fixture(scope="module")
def search_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("search")
    config = write_yaml(root / "tiny_search.yaml", TINY_SEARCH)
    out = root / "out"
    proc = cli("search", "--config", str(config), "--out", str(out), "--trials", "4")
    return config, out, proc


def test_search_writes_a_gait_table_from_sqlite(search_run):
    _, out, _ = search_run
    assert (out / "search.db").is_file()
    gait = load_gait_file(out / "best_gait.json")
    assert gait.speeds == [0.05, 0.10]
    assert gait.model_hash == model_hash() and gait.sample_period_s == pytest.approx(0.02)
    with open(out / "trials.csv", newline="") as handle:
        trials = list(csv.DictReader(handle))
    for study in ("search-v0.050", "search-v0.100"):
        done = [t for t in trials if t["study"] == study and t["state"] == "COMPLETE"]
        assert len(done) == 4
        best = max(done, key=lambda t: float(t["value"]))
        row = gait.params_for_speed(float(study.split("-v")[1]))
        assert row.xs_mm == pytest.approx(float(best["xs_mm"]), abs=1e-3)
        assert row.beta == pytest.approx(float(best["beta"]), abs=1e-3)
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "finished" and record["storage"].startswith("sqlite:///")
    # every simulated trial: 0.3 s settling + 2 cycles of 0.6 s; a trial the servo-speed
    # gate rejected (a joint step at 20 ms the servos cannot follow) is not simulated
    simulated = [t for t in trials if t["state"] == "COMPLETE" and float(t["sim_s"]) > 0]
    assert 0 < len(simulated) <= 8
    assert record["progress"]["sim_s"] == pytest.approx(len(simulated) * 1.5, abs=0.05)


def test_search_and_study_show_print_no_warning_a_user_cannot_act_on(search_run):
    """Optuna calls heartbeats "experimental"; the project relies on them on purpose."""
    _, out, proc = search_run
    shown = cli("study", "show", "--storage", f"sqlite:///{out / 'search.db'}", "--study", "search")
    for stderr in (proc.stderr, shown.stderr):
        assert "Warning" not in stderr, stderr
    # the bar counts completed trials: 4 per study, 2 studies
    counts = re.findall(r"(\d+)/(\d+) ", proc.stderr.replace("\r", "\n"))
    assert counts and counts[-1] == ("8", "8"), proc.stderr[-500:]


def test_search_gait_loads_in_evaluate(search_run):
    _, out, _ = search_run
    proc = cli("evaluate", "--gait", str(out / "best_gait.json"), "--cycles", "2")
    assert "0.100" in proc.stdout


def test_search_resume_adds_trials_and_new_dir_is_refused(search_run, tmp_path):
    import shutil

    config, out, _ = search_run
    again = cli("search", "--config", str(config), "--out", str(out), check=False)
    assert again.returncode == 2 and "exists already" in again.stderr
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    # the copied run.json points at the original database: name the copy's explicitly
    url = f"sqlite:///{copy / 'search.db'}"
    cli(
        "search", "--resume", "--out", str(copy), "--storage", url, "--trials", "6", "--no-progress"
    )
    with open(copy / "trials.csv", newline="") as handle:
        trials = list(csv.DictReader(handle))
    assert sum(t["state"] == "COMPLETE" and t["study"] == "search-v0.050" for t in trials) == 6


def test_objective_counts_a_fall_against_every_lost_cycle():
    # A 0.1 degree tilt limit makes the first cycle a fall.
    env = DogzillaGaitEnv(max_cycles=3, fall_tilt_deg=0.1)
    params = GaitParams(period_s=0.6)
    value, sim_s, fell = search.score_params(env, params, 0.1, cycles=3, warmup_cycles=1, seed=0)
    # both scored cycles cut off at the worst cycle cost (the env's docstring formula),
    # and the fall penalty once, over the two scored cycles
    worst = 400.0 * 0.5**2 + 1000.0 * 0.09**2
    assert fell and value == pytest.approx((-2 * worst - env.fall_penalty) / 2)
    assert sim_s == pytest.approx(0.3 + 0.6, abs=0.01)  # settling and the one cycle it ran
    env.close()


def test_objective_is_the_mean_reward_after_warmup():
    env = DogzillaGaitEnv(max_cycles=3)
    params = GaitParams(xs_mm=-20, xg_mm=20, zm_mm=15, beta=0.75, period_s=0.6)
    value, sim_s, fell = search.score_params(env, params, 0.1, cycles=3, warmup_cycles=1, seed=0)
    env.reset(seed=0, options={"target_speed_mps": 0.1})
    rewards = [env.step_params(params)[1] for _ in range(3)]
    assert not fell and value == pytest.approx(sum(rewards[1:]) / 2)
    assert sim_s == pytest.approx(0.3 + 3 * 0.6, abs=0.01)
    env.close()


def test_trial_params_caps_step_height_like_the_env():
    base = GaitParams(zn_mm=100.0)
    p = search.trial_params(base, {"zm_mm": 30.0})
    assert p.zm_mm == pytest.approx(25.0)  # the foot may rise to z = 75 mm, no higher


def _new_study():
    import optuna

    return optuna.create_study(storage=optuna.storages.InMemoryStorage())


TAGS = {"target_speed_mps": 0.1, "space": {"xs_mm": [-35.0, 5.0]}, "model_hash": "abc"}


def test_tag_study_waits_for_a_worker_still_writing_the_tags():
    """CI once saw a worker read a study tagged half-way by the other and refuse it."""
    import threading

    study = _new_study()
    study.set_user_attr("target_speed_mps", 0.1)  # the other worker is mid-way
    finish = threading.Timer(0.3, lambda: [study.set_user_attr(k, TAGS[k]) for k in TAGS])
    finish.start()
    try:
        studies.tag_study(study, TAGS, checked=("target_speed_mps", "space"))
    finally:
        finish.join()
    assert study.user_attrs == TAGS


def test_tag_study_refuses_a_study_made_with_another_space():
    from dogzilla_gait.errors import ConfigError

    study = _new_study()
    studies.tag_study(study, TAGS, checked=("target_speed_mps", "space"))
    other = dict(TAGS, space={"xs_mm": [-20.0, 5.0]})
    with pytest.raises(ConfigError, match="was made for") as err:
        studies.tag_study(study, other, checked=("target_speed_mps", "space"))
    assert "--study" in err.value.fix


def test_study_show_of_a_missing_sqlite_file_creates_nothing(tmp_path):
    db = tmp_path / "none.db"
    result = cli("study", "show", "--storage", f"sqlite:///{db}", "--study", "x", check=False)
    assert result.returncode == 2 and "no SQLite database at" in result.stderr
    assert not db.exists()
