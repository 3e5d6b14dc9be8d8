"""Direct search over gait parameters with Optuna: one study per target speed.

A trial is one fixed parameter set, run for a few cycles with
:meth:`DogzillaGaitEnv.step_params`; its value is the env's reward (thesis eqs. 32-34).
The best trial of each study becomes one row of the gait table in ``best_gait.json``.

Storage is an Optuna RDB URL: an SQLite file in the output directory by default, any
other URL (PostgreSQL, MySQL) to share studies between workers. Trials carry a
heartbeat, so the trial of a worker that died is failed and re-queued (up to
``max_retry`` times) instead of staying RUNNING for ever. ``n_trials`` counts completed
trials of the study, so several workers on one storage stop together.
"""

from __future__ import annotations

import csv
import io
import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from dogzilla_gait.config import to_plain
from dogzilla_gait.envs import realism
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.errors import ConfigError, ParameterError
from dogzilla_gait.policies.gait import PARAM_RANGES, GaitParams, check_samples_per_cycle
from dogzilla_gait.train import policy as P
from dogzilla_gait.train.artifacts import write_run_json, write_text_atomic, write_yaml_atomic
from dogzilla_gait.train.config import SearchConfig
from dogzilla_gait.train.ppo import StopFlag

DB_FILE = "search.db"
STORAGE_ATTEMPTS = 6
TRIALS_FILE = "trials.csv"


def consumed_sim_s(env: DogzillaGaitEnv) -> float:
    """Simulated seconds of the env's last rollout (a reset's settling or one cycle)."""
    rollout = env.last_rollout
    return 0.0 if rollout is None else len(rollout["ctrl"]) * env.dt


def trial_params(base: GaitParams, values: Dict[str, float]) -> GaitParams:
    """``base`` with the searched values; the step height is capped as the env caps it.

    Raises:
        ParameterError: the combination is not a valid gait.
    """
    changes = dict(values)
    if "zm_mm" in changes or "zn_mm" in changes:
        zn = changes.get("zn_mm", base.zn_mm)
        changes["zm_mm"] = min(changes.get("zm_mm", base.zm_mm), zn - PARAM_RANGES["zn_mm"][0])
    return base.replace(**changes)


def score_params(
    env: DogzillaGaitEnv,
    params: GaitParams,
    target_speed_mps: float,
    cycles: int,
    warmup_cycles: int,
    seed: int,
    infos: Optional[List[Dict[str, Any]]] = None,
) -> Tuple[float, float, bool]:
    """The objective of one parameter set: mean reward of the cycles after the warm-up.

    A fall ends the episode; every scored cycle it cut off counts ``-fall_penalty``, so
    falling early is never cheaper than walking badly. ``infos``, if given, collects the
    env's info of every scored cycle.

    Returns:
        ``(value, simulated seconds used, fell)``.
    """
    env.reset(seed=seed, options={"target_speed_mps": target_speed_mps})
    sim_s = consumed_sim_s(env)
    rewards: List[float] = []
    fell = False
    for cycle in range(cycles):
        _, reward, terminated, _, info = env.step_params(params)
        sim_s += consumed_sim_s(env)
        if cycle >= warmup_cycles:
            rewards.append(float(reward))
            if infos is not None:
                infos.append(info)
        if terminated:
            fell = True
            break
    scored = cycles - warmup_cycles
    rewards += [-env.fall_penalty] * (scored - len(rewards))
    return float(np.mean(rewards)), sim_s, fell


def realism_gate(
    trial: Any, env: DogzillaGaitEnv, infos: List[Dict[str, Any]], value: float
) -> float:
    """A trial's value after the realism gate: a gait that fails it scores like a fall."""
    failed = realism.violations(realism.cycle_metrics(infos), env.realism_limits)
    if not failed:
        return value
    trial.set_user_attr("realism_violations", list(failed))
    return min(value, -env.fall_penalty)


def make_sampler(kind: str, seed: int) -> Any:
    """The Optuna sampler by name (CMA-ES by default)."""
    import optuna

    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True)
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ConfigError(f"sampler {kind!r} is unknown", "use cmaes, tpe or random")


def make_storage(
    url: str, heartbeat_interval_s: int, grace_period_s: Optional[int], max_retry: int
) -> Any:
    """An RDB storage with heartbeats and retry of trials whose worker died."""
    import optuna
    import sqlalchemy.exc

    engine_kwargs: Dict[str, Any] = {}
    if url.startswith("sqlite"):
        engine_kwargs["connect_args"] = {"timeout": 60}  # several local workers may wait
    for attempt in range(STORAGE_ATTEMPTS):
        try:
            return optuna.storages.RDBStorage(
                url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=heartbeat_interval_s,
                grace_period=grace_period_s,
                heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(
                    max_retry=max_retry
                ),
            )
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError) as exc:
            # Workers started together on a fresh database race to create Optuna's
            # tables (PostgreSQL: "duplicate key ... pg_type_typname_nsp_index"); the
            # loser finds them made on its next try.
            error: Exception = exc
            time.sleep(0.2 * (attempt + 1))
        except Exception as exc:  # bad URL, missing driver, unreachable server
            error = exc
            break
    cause = f"{type(error).__name__}: {error}"
    if not isinstance(error, sqlalchemy.exc.SQLAlchemyError) and error.__cause__ is not None:
        error = error.__cause__  # Optuna wraps SQLAlchemy's errors in its own
        cause += f" ({type(error).__name__}: {error})"
    if not isinstance(error, sqlalchemy.exc.OperationalError):
        fix = "pass an RDB URL such as sqlite:///runs/x/search.db or postgresql://user@host/db"
    elif url.startswith("sqlite"):
        fix = "check that the database file's folder exists and is writable"
    else:
        fix = (
            "check that the database server is running, reachable from this machine, and"
            " has a free connection (PostgreSQL: max_connections)"
        )
    raise ConfigError(f"cannot open Optuna storage {safe_url(url)}: {cause}", fix) from None


def safe_url(url: str) -> str:
    """The URL with any password hidden (for logs and run.json)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url.split("@")[-1] if "@" in url else url


def study_name(prefix: str, speed: float) -> str:
    """``<prefix>-v<speed>``, e.g. ``search-v0.100``."""
    return f"{prefix}-v{speed:.3f}"


@dataclass
class SearchResult:
    """What a search produced."""

    gait_path: Path
    best: List[Dict[str, Any]]
    sim_s: float
    wall_s: float
    status: str


def run_search(
    config: SearchConfig,
    out_dir: Path,
    record: Dict[str, Any],
    storage_url: str,
    study_prefix: str,
    n_trials: int,
    stop: Optional[StopFlag] = None,
    budget_sim_s: Optional[float] = None,
    progress: bool = True,
    on_trial: Optional[Callable[[], None]] = None,
) -> SearchResult:
    """Run (or continue) one study per eval target speed; write best_gait.json.

    Args:
        config: the search config.
        out_dir: the output directory (exists; config.yaml written by the caller).
        record: the run.json document (updated and rewritten here).
        storage_url: Optuna RDB URL.
        study_prefix: study-name prefix.
        n_trials: completed trials per study to reach.
        stop: set it to stop after the current trial.
        budget_sim_s: total simulated seconds (split evenly between the studies).
        progress: show a progress bar.
        on_trial: called after every trial.
    """
    import warnings

    import optuna
    from optuna.trial import TrialState

    # Heartbeats are "experimental" in Optuna; they are what multi-worker runs need.
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    stop = stop or StopFlag()
    s = config.search
    speeds = [float(v) for v in config.eval.target_speeds_mps]
    kwargs = config.env_kwargs()
    kwargs["target_speed_range_mps"] = None
    kwargs["max_cycles"] = s.cycles
    env = DogzillaGaitEnv(**kwargs)
    space = s.space(env.action_fields)
    storage = make_storage(storage_url, s.heartbeat_interval_s, s.grace_period_s, s.max_retry)
    per_study_budget = None if budget_sim_s is None else budget_sim_s / len(speeds)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=None if budget_sim_s is not None else n_trials * len(speeds),
            unit="trial",
            dynamic_ncols=True,
            mininterval=1.0,
        )
    t0 = time.perf_counter()
    sim_total = 0.0
    best: List[Dict[str, Any]] = []
    status = "finished"
    try:
        for i, speed in enumerate(speeds):
            name = study_name(study_prefix, speed)
            study = optuna.create_study(
                study_name=name,
                storage=storage,
                direction="maximize",
                sampler=make_sampler(s.sampler, config.seed + i),
                load_if_exists=True,
            )
            check_study(study, speed, space, env)
            spent = {"sim_s": 0.0}

            def objective(
                trial: optuna.Trial, speed: float = speed, spent: Dict[str, float] = spent
            ) -> float:
                claim_slot(trial, n_trials)
                trial.set_user_attr("worker", WORKER)
                values = {k: trial.suggest_float(k, lo, hi) for k, (lo, hi) in space.items()}
                try:
                    params = trial_params(env.base_params, values)
                    check_samples_per_cycle(params, env.control_period_s, "trial")
                except ParameterError as exc:
                    raise optuna.TrialPruned(exc.cause) from None
                seed = s.episode_seed + (trial.number if s.vary_episode_seed else 0)
                infos: List[Dict[str, Any]] = []
                value, sim_s, fell = score_params(
                    env, params, speed, s.cycles, s.warmup_cycles, seed, infos
                )
                if s.realism == "reject":
                    value = realism_gate(trial, env, infos, value)
                spent["sim_s"] += sim_s
                trial.set_user_attr("sim_s", sim_s)
                trial.set_user_attr("fell", fell)
                return value

            def after(
                study: optuna.Study,
                trial: Any,
                spent: Dict[str, float] = spent,
                speed: float = speed,
            ) -> None:
                if bar is not None:
                    bar.update(1)
                    if study.best_trials:
                        bar.set_postfix(
                            {"v": f"{speed:.2f}", "best": f"{study.best_value:.3f}"}, refresh=False
                        )
                if on_trial is not None:
                    on_trial()
                if stop.requested or (
                    per_study_budget is not None and spent["sim_s"] >= per_study_budget
                ):
                    study.stop()

            done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
            if bar is not None:
                bar.update(min(done, n_trials))
            if done < n_trials and not stop.requested:
                # No per-worker count: MaxTrialsCallback stops every worker when the
                # study (shared by all of them) has n_trials completed trials.
                study.optimize(
                    objective,
                    callbacks=[
                        optuna.study.MaxTrialsCallback(n_trials, states=(TrialState.COMPLETE,)),
                        after,
                    ],
                )
            sim_total += spent["sim_s"]
            if stop.requested:
                status = "interrupted"
                break
            if per_study_budget is not None and spent["sim_s"] >= per_study_budget:
                status = "budget spent"
            completed = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if not completed:
                raise ConfigError(
                    f"study {name} has no completed trial", "raise --trials or widen the ranges"
                )
            top = study.best_trial
            best.append(
                {
                    "target_speed_mps": speed,
                    "study": name,
                    "trial": top.number,
                    "value": top.value,
                    "params": trial_params(env.base_params, top.params),
                    "completed_trials": len(completed),
                }
            )
    finally:
        if bar is not None:
            bar.close()
        env.close()
    wall = time.perf_counter() - t0
    gait_path = out_dir / P.GAIT_FILE
    if best:
        write_trials(
            out_dir / TRIALS_FILE,
            storage,
            [study_name(study_prefix, b["target_speed_mps"]) for b in best],
        )
        doc = P.gait_document(
            [(b["target_speed_mps"], b["params"]) for b in best],
            sample_period_s=env.control_period_s,
            source=f"{s.sampler} search {out_dir} (studies {study_prefix}-v*)",
            metadata={
                "studies": [{k: v for k, v in b.items() if k != "params"} for b in best],
                "objective": {
                    "cycles": s.cycles,
                    "warmup_cycles": s.warmup_cycles,
                    "episode_seed": s.episode_seed,
                    "realism": s.realism,
                },
                "space": {k: list(v) for k, v in space.items()},
            },
            eval_speeds=[b["target_speed_mps"] for b in best],
            eval_episodes=config.eval.episodes,
            eval_seed=config.eval.seed,
            eval_cycles=config.eval.cycles,
        )
        from dogzilla_gait.policies.gait_file import write_json_atomic

        write_json_atomic(gait_path, doc, overwrite=True)
    record["status"] = status
    progress_doc = record.setdefault("progress", {})
    progress_doc["sim_s"] = round(float(progress_doc.get("sim_s", 0.0)) + sim_total, 3)
    progress_doc["wall_s"] = round(float(progress_doc.get("wall_s", 0.0)) + wall, 2)
    record["studies"] = [{k: v for k, v in b.items() if k != "params"} for b in best]
    write_run_json(out_dir, record)
    return SearchResult(gait_path, best, sim_total, wall, status)


def check_study(
    study: Any, speed: float, space: Dict[str, Tuple[float, float]], env: DogzillaGaitEnv
) -> None:
    """Tag a new study with its speed and space; refuse to continue a different one.

    A new study also records the gait its trials start from, the sample period and the
    model hash, so ``study show`` can rebuild the best gait from the storage alone.
    """
    from dogzilla_gait.policies.gait_file import model_hash

    tags = {
        "target_speed_mps": speed,
        "space": {k: list(v) for k, v in space.items()},
        "base_params": env.base_params.to_dict(),
        "sample_period_s": env.control_period_s,
        "model_hash": model_hash(),  # written last: marks the tags complete
    }
    tag_study(study, tags, checked=("target_speed_mps", "space"))


TAG_WAIT_S = 15.0


def tag_study(study: Any, tags: Dict[str, Any], checked: Tuple[str, ...]) -> None:
    """Write ``tags`` on a new study, or check that a joined study's ``checked`` tags agree.

    Optuna stores study attributes one by one. The last tag marks the set complete: a
    worker that joins while another is still writing waits for it (up to TAG_WAIT_S)
    instead of reading half the tags. Two workers tagging a new study at once both read
    back what was stored last; if their tags differ, the one that lost refuses.
    """
    last = list(tags)[-1]
    attrs = study.user_attrs
    if not attrs:
        for key, value in tags.items():
            study.set_user_attr(key, value)
        attrs = study.user_attrs
    deadline = time.monotonic() + TAG_WAIT_S
    while last not in attrs and time.monotonic() < deadline:
        time.sleep(0.1)
        attrs = study.user_attrs
    theirs = {k: attrs.get(k) for k in checked}
    mine = {k: tags[k] for k in checked}
    if json.dumps(theirs, sort_keys=True) != json.dumps(mine, sort_keys=True):
        raise ConfigError(
            f"study {study.study_name} was made for {theirs}, not {mine}",
            "pass another --study name or the config the study was made with",
        )


SLOT_POLL_S = 0.5
WORKER = f"{socket.gethostname()}:{os.getpid()}"  # who ran a trial (shared studies)


def claim_slot(trial: Any, n_trials: int) -> None:
    """Let a trial run only if it can be one of the study's first ``n_trials`` completions.

    Workers sharing a study stop when it has ``n_trials`` completed trials, but near the
    end several of them could start trials at once and overshoot. A trial may run while
    the completed trials plus the running ones started before it (lower numbers) are
    fewer than ``n_trials``. Otherwise it waits: when they complete it is pruned (the
    study is done); when one of their workers dies, the surviving workers fail its stale
    trial here (heartbeats), Optuna re-queues it, and this trial gives its slot to the
    re-queued one, which the same worker picks up next. A re-queued trial always goes
    before a new one. So the study ends with exactly ``n_trials`` completed trials, and
    a killed trial is re-run once instead of being lost.

    Raises:
        optuna.TrialPruned: the slot is taken (the trial did no work).
    """
    import optuna
    from optuna.trial import TrialState

    study = trial.study
    while True:
        trials = study.get_trials(deepcopy=False)
        complete = sum(t.state == TrialState.COMPLETE for t in trials)
        ahead = sum(t.state == TrialState.RUNNING and t.number < trial.number for t in trials)
        if complete >= n_trials:
            raise optuna.TrialPruned("the study has all its trials")
        if any(t.state == TrialState.WAITING for t in trials):
            raise optuna.TrialPruned("a re-queued trial goes first")
        if complete + ahead < n_trials:
            return
        optuna.storages.fail_stale_trials(study)
        time.sleep(SLOT_POLL_S)


def write_trials(path: Path, storage: Any, names: List[str]) -> None:
    """trials.csv: every trial of the studies (state, value, parameters, sim seconds)."""
    import optuna

    rows: List[Dict[str, Any]] = []
    keys: List[str] = []
    for name in names:
        study = optuna.load_study(study_name=name, storage=storage)
        for t in study.get_trials(deepcopy=False):
            row = {
                "study": name,
                "trial": t.number,
                "state": t.state.name,
                "value": t.value,
                "sim_s": t.user_attrs.get("sim_s"),
            }
            row.update(t.params)
            rows.append(row)
            keys += [k for k in t.params if k not in keys]
    header = ["study", "trial", "state", "value", "sim_s"] + keys
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=header, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buf.getvalue())


def start_search_dir(
    config: SearchConfig,
    out_dir: Path,
    resume: bool,
    command: str,
    storage_url: str,
    study_prefix: str,
) -> Dict[str, Any]:
    """Create (or reopen with ``resume``) a search directory; return its run record."""
    from dogzilla_gait.train.artifacts import git_revision, new_run_dir, read_json, run_record

    if resume:
        record = read_json(out_dir / P.RUN_FILE, "run record")
        record.setdefault("resumed", []).append({"command": command, "git": git_revision()})
        return record
    new_run_dir(out_dir)
    write_yaml_atomic(out_dir / P.CONFIG_FILE, to_plain(config))
    record = run_record(
        command,
        config.seed,
        status="starting",
        storage=safe_url(storage_url),
        study_prefix=study_prefix,
    )
    write_run_json(out_dir, record)
    return record
