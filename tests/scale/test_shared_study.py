"""One search study shared by several workers on a real PostgreSQL server.

The server is Debian's PostgreSQL, started by this module on loopback in a temporary
directory and stopped afterwards (see postgres.py). Two `dogzilla-gait search` worker
processes join one study; one is killed with SIGKILL in the middle of a trial; the study
must still end with exactly the requested number of completed trials, the killed trial
failed and re-run once, and `study show` from a third process must report the best gait.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.scale.postgres import PostgresServer

pytestmark = pytest.mark.postgres

REPO = Path(__file__).resolve().parents[2]
N_TRIALS = 8
STUDY = "shared"


@pytest.fixture(scope="module")
def pg_url():
    server = PostgresServer()
    try:
        url = server.start()
        yield url
    finally:
        server.stop()


def worker(url: str, out: Path, extra=()) -> subprocess.Popen:
    cmd = [
        sys.executable, "-m", "dogzilla_gait", "search",
        "--config", str(REPO / "configs" / "search.yaml"),
        "--storage", url, "--study", STUDY, "--trials", str(N_TRIALS), "--out", str(out),
        "--no-progress",
        # one target speed; every trial about 2 s long (a corner of the box where no gait
        # falls or is refused, which would end its trial in a few ms), so that the kill
        # lands inside one
        "--set", "eval.target_speeds_mps=[0.1]", "--set", "eval.cycles=2",
        "--set", "search.cycles=100", "--set", "search.warmup_cycles=1",
        "--set", "search.ranges={xs_mm: [-16, -12], xg_mm: [10, 14], zm_mm: [10, 13], "
                 "beta: [0.78, 0.82]}",
        "--set", "env.period_s=1.2", "--set", "search.sampler=random",
        "--set", "search.heartbeat_interval_s=1", "--set", "search.grace_period_s=3",
        *extra,
    ]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


_STORAGES: dict = {}


def load(url: str):
    import optuna

    from dogzilla_gait.train.storage import make_storage

    # One storage per URL for the whole module: the test polls the study many times a
    # second, and a storage made per poll keeps its pooled connections until the garbage
    # collector runs (CI ran the server out of connections that way).
    if url not in _STORAGES:
        # the project's storage: it survives the workers' race to create the schema
        _STORAGES[url] = make_storage(url, heartbeat_interval_s=1, grace_period_s=3, max_retry=3)
    return optuna.load_study(study_name=f"{STUDY}-v0.100", storage=_STORAGES[url])


def wait_for_running_trial_of(url: str, pid: int, timeout_s: float = 120.0):
    """The number of a trial worker ``pid`` is running now, after it completed one."""
    import optuna
    from optuna.trial import TrialState

    deadline = time.time() + timeout_s
    while time.time() < deadline:
        try:
            study = load(url)
        except KeyError:  # not created yet
            time.sleep(0.2)
            continue
        except optuna.exceptions.OptunaError:
            time.sleep(0.2)
            continue
        mine = [
            t
            for t in study.get_trials(deepcopy=False)
            if str(t.user_attrs.get("worker", "")).endswith(f":{pid}")
        ]
        if any(t.state == TrialState.COMPLETE for t in mine):
            for t in mine:
                if t.state == TrialState.RUNNING:
                    return t.number
        time.sleep(0.1)
    raise AssertionError(f"worker {pid} never ran a trial")


def unfinished_trials_of(url: str, pid: int) -> list:
    """The numbers of worker ``pid``'s trials that did not complete (after its kill: the
    one it was running, whatever the storage says of it by now: RUNNING, or FAIL once
    the survivor saw its heartbeat stop)."""
    from optuna.trial import TrialState

    return [
        t.number
        for t in load(url).get_trials(deepcopy=False)
        if str(t.user_attrs.get("worker", "")).endswith(f":{pid}")
        and t.state in (TrialState.RUNNING, TrialState.FAIL)
    ]


def test_two_workers_one_killed_mid_trial_no_trial_lost_or_doubled(pg_url, tmp_path):
    from optuna.trial import TrialState

    victim = worker(pg_url, tmp_path / "victim")
    survivor = worker(pg_url, tmp_path / "survivor")
    try:
        wait_for_running_trial_of(pg_url, victim.pid)
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=30)
        # The trial the kill interrupted, read after it: the one seen running may have
        # completed between that look and the kill (on a loaded machine it did), and the
        # worker then died inside the next one.
        interrupted = unfinished_trials_of(pg_url, victim.pid)
        out, err = survivor.communicate(timeout=300)
    finally:
        for p in (victim, survivor):
            if p.poll() is None:
                p.kill()
    assert victim.returncode == -signal.SIGKILL
    assert survivor.returncode == 0, err

    study = load(pg_url)
    trials = study.get_trials(deepcopy=False)
    by_state = {s: [t for t in trials if t.state == s] for s in TrialState}
    complete = by_state[TrialState.COMPLETE]
    assert len(complete) == N_TRIALS, [(t.number, t.state.name) for t in trials]
    assert not by_state[TrialState.RUNNING] and not by_state[TrialState.WAITING]
    # the killed trial was failed (its worker stopped beating) and re-run exactly once
    assert len(interrupted) == 1, f"the kill landed between two trials: {interrupted}"
    killed_trial = interrupted[0]
    killed = next(t for t in trials if t.number == killed_trial)
    assert killed.state == TrialState.FAIL
    retries = [t for t in trials if killed_trial in t.system_attrs.get("retry_history", [])]
    assert len(retries) == 1 and retries[0].state == TrialState.COMPLETE
    # the re-run keeps what the killed trial had drawn (if it died between two
    # suggestions, the rest is drawn anew)
    assert killed.params.items() <= retries[0].params.items()
    # both workers did real work
    workers = {t.user_attrs.get("worker") for t in complete}
    assert any(w.endswith(f":{victim.pid}") for w in workers)
    assert any(w.endswith(f":{survivor.pid}") for w in workers)

    # a third process reads the results back
    show = subprocess.run(
        [
            sys.executable, "-m", "dogzilla_gait", "study", "show",
            "--storage", pg_url, "--study", STUDY,
            "--json", str(tmp_path / "show.json"), "--gait-out", str(tmp_path / "gait.json"),
        ],
        cwd=REPO, capture_output=True, text=True, timeout=120,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )  # fmt: skip
    assert show.returncode == 0, show.stderr
    summary = json.loads((tmp_path / "show.json").read_text())["studies"][0]
    assert summary["trials"]["COMPLETE"] == N_TRIALS
    assert summary["best_value"] == pytest.approx(study.best_value)
    best = summary["best_gait"]
    for name, value in study.best_trial.params.items():
        if name != "zm_mm":  # capped by the stance height, as the env caps it
            assert best[name] == pytest.approx(value)
    assert f"{STUDY}-v0.100" in show.stdout
    gait = subprocess.run(
        [sys.executable, "-m", "dogzilla_gait", "evaluate", "--gait", str(tmp_path / "gait.json"),
         "--cycles", "2"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )  # fmt: skip
    assert gait.returncode == 0, gait.stderr


def test_workers_starting_together_on_a_fresh_database_all_get_a_storage(pg_url):
    """Optuna's schema creation races on PostgreSQL; make_storage retries the loser."""
    import threading

    import sqlalchemy

    from dogzilla_gait.train.storage import make_storage

    admin = sqlalchemy.create_engine(pg_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(sqlalchemy.text("CREATE DATABASE race"))
    admin.dispose()
    url = pg_url.rsplit("/", 1)[0] + "/race"
    results, start = [], threading.Barrier(4)

    def open_storage() -> None:
        start.wait()
        try:
            results.append(make_storage(url, 60, None, 0))
        except Exception as exc:  # noqa: BLE001  (the assertion below reports it)
            results.append(exc)

    threads = [threading.Thread(target=open_storage) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert len(results) == 4
    assert not [r for r in results if isinstance(r, Exception)], results
    for storage in results:
        storage.engine.dispose()
