"""Shared Optuna studies: opening the storage, tagging and joining a study, sharing its
trials between workers, and reading it back from any machine (``dogzilla-gait study show``).

A search writes one study per target speed (``<name>-v<speed>``) and tags each with its
target speed, search box and the gait it starts from, so the best gait can be rebuilt
from the storage alone; a ``tune`` study is tagged ``kind: tune`` and holds PPO
hyperparameters.
"""

from __future__ import annotations

import json
import os
import socket
import time
from typing import Any, Dict, List, Optional, Tuple

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.tables import Column, format_table
from dogzilla_gait.train.storage import fail_stale_trials, safe_url

STATES = ("COMPLETE", "RUNNING", "WAITING", "FAIL", "PRUNED")


def make_sampler(kind: str, seed: int, population_size: int = 50) -> Any:
    """The Optuna sampler by name (CMA-ES by default).

    ``tpe`` also serves multi-objective studies; ``nsga2`` (NSGA-II, multi-objective, with
    ``population_size`` trials per generation) serves only those.
    """
    import optuna

    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(population_size=population_size, seed=seed)
    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True)
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ConfigError(f"sampler {kind!r} is unknown", "use cmaes, tpe, random or nsga2")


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
        fail_stale_trials(study)
        time.sleep(SLOT_POLL_S)


def matching_studies(storage: Any, name: str) -> List[str]:
    """Study names equal to ``name`` or of the form ``name-v<speed>``, sorted."""
    import optuna

    names = optuna.study.get_all_study_names(storage=storage)
    found = sorted(n for n in names if n == name or n.startswith(f"{name}-v"))
    if not found:
        listed = ", ".join(sorted(names)) or "none"
        raise ConfigError(
            f"no study named {name!r} (or {name}-v<speed>) in this storage",
            f"studies there: {listed}",
        )
    return found


def best_gait_of(study: Any) -> Optional[GaitParams]:
    """The gait of a search study's best trial (None for other studies or no trial)."""
    from dogzilla_gait.train.search import trial_params

    base = study.user_attrs.get("base_params")
    if not base or not _has_complete(study):
        return None
    return trial_params(GaitParams.from_dict(base), study.best_trial.params)


def _has_complete(study: Any) -> bool:
    from optuna.trial import TrialState

    return bool(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))


def summarize_study(study: Any) -> Dict[str, Any]:
    """Counts per trial state, the best trial and (search studies) the best gait."""
    counts = {state: 0 for state in STATES}
    retried = 0
    for trial in study.get_trials(deepcopy=False):
        counts[trial.state.name] = counts.get(trial.state.name, 0) + 1
        if "retry_history" in trial.system_attrs:
            retried += 1
    out: Dict[str, Any] = {
        "study": study.study_name,
        "kind": study.user_attrs.get("kind", "search"),
        "target_speed_mps": study.user_attrs.get("target_speed_mps"),
        "trials": counts,
        "retried_trials": retried,
        "best_value": None,
        "best_trial": None,
        "best_params": None,
    }
    if _has_complete(study):
        best = study.best_trial
        out.update(
            {"best_value": best.value, "best_trial": best.number, "best_params": best.params}
        )
        gait = best_gait_of(study)
        if gait is not None:
            out["best_gait"] = gait.to_dict()
            out["sample_period_s"] = study.user_attrs.get("sample_period_s")
            out["model_hash"] = study.user_attrs.get("model_hash")
    return out


def safe(url: str) -> str:
    """The storage URL with any password hidden."""
    return safe_url(url)


def show(storage: Any, name: str) -> List[Dict[str, Any]]:
    """Summaries of every study matching ``name`` (see :func:`matching_studies`)."""
    import optuna

    return [
        summarize_study(optuna.load_study(study_name=n, storage=storage))
        for n in matching_studies(storage, name)
    ]


def gait_table(summaries: List[Dict[str, Any]]) -> List[Any]:
    """``[(speed, GaitParams), ...]`` of the search studies that have a best gait."""
    rows = [
        (float(s["target_speed_mps"]), GaitParams.from_dict(s["best_gait"]))
        for s in summaries
        if s.get("best_gait") and s.get("target_speed_mps") is not None
    ]
    return sorted(rows, key=lambda row: row[0])


def _best_parameters(summary: Dict[str, Any]) -> str:
    params = summary.get("best_gait") or summary.get("best_params") or {}
    return ", ".join(
        f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
        for k, v in params.items()
        if k not in ("gait", "shape", "ys_mm", "yg_mm")
    )


SUMMARY_COLUMNS = (
    Column("study", "study", left=True),
    Column("speed", "target_speed_mps", "{:.3f}"),
    Column("done", lambda s: s["trials"]["COMPLETE"]),
    Column("run", lambda s: s["trials"]["RUNNING"]),
    Column("fail", lambda s: s["trials"]["FAIL"]),
    Column("retried", "retried_trials"),
    Column("best", "best_value", "{:.4f}"),
    Column("best parameters", _best_parameters, left=True),
)


def format_summaries(summaries: List[Dict[str, Any]]) -> str:
    """A small text table for the terminal."""
    return format_table(summaries, SUMMARY_COLUMNS)
