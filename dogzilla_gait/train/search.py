"""Direct search over gait parameters with Optuna: one study per target speed.

A trial is one fixed parameter set, run for a few cycles with
:meth:`DogzillaGaitEnv.step_params`; its value is the env's reward (thesis eqs. 32-34).
The best trial of each study becomes one row of the gait table in ``best_gait.json``.

Storage is an Optuna RDB URL (:mod:`dogzilla_gait.train.storage`): an SQLite file in the
output directory by default, any other URL (PostgreSQL, MySQL) to share studies between
workers. Trials carry a
heartbeat, so the trial of a worker that died is failed and re-queued (up to
``max_retry`` times) instead of staying RUNNING for ever. ``n_trials`` counts completed
trials of the study, so several workers on one storage stop together.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from dogzilla_gait.atomic import write_text_atomic
from dogzilla_gait.envs import realism
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.errors import ConfigError, ParameterError
from dogzilla_gait.policies.gait import PARAM_RANGES, GaitParams, check_samples_per_cycle
from dogzilla_gait.policies.servo_speed import joint_step_excess
from dogzilla_gait.train import policy
from dogzilla_gait.train.artifacts import write_run_json
from dogzilla_gait.train.stop import StopFlag
from dogzilla_gait.train.storage import make_storage, safe_url
from dogzilla_gait.train.studies import WORKER, claim_slot, make_sampler, tag_study
from dogzilla_gait.train.study_config import SearchConfig

DB_FILE = "search.db"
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

    A fall (or unstable simulation) ends the episode; as in the env's reward, the cycle
    costs the worst cycle cost W and ``fall_penalty``, and every scored cycle it cut off
    costs W, so falling early is never cheaper than walking badly.
    ``infos``, if given, collects the env's info of every scored cycle.

    Returns:
        ``(value, simulated seconds used, fell)``.
    """
    env.reset(seed=seed, options={"target_speed_mps": target_speed_mps})
    sim_s = consumed_sim_s(env)
    total = 0.0
    fell = False
    scored = cycles - warmup_cycles
    for cycle in range(cycles):
        _, reward, terminated, _, info = env.step_params(params)
        sim_s += consumed_sim_s(env)
        if cycle >= warmup_cycles:
            # the env charges the cycles up to its own max_cycles; count this run's instead
            total += float(reward) - info.get("reward_termination", 0.0)
            if infos is not None:
                infos.append(info)
        if terminated:
            fell = True
            total -= env.worst_cycle_cost * (cycles - 1 - max(cycle, warmup_cycles - 1))
            if cycle < warmup_cycles:
                total -= env.fall_penalty
            break
    return total / scored, sim_s, fell


def realism_gate(
    trial: Any, env: DogzillaGaitEnv, infos: List[Dict[str, Any]], value: float
) -> float:
    """A trial's value after the realism gate: a gait that fails it scores no better than
    one that falls in its first scored cycle (W for every scored cycle, and the penalty)."""
    failed = realism.violations(realism.cycle_metrics(infos), env.realism_limits)
    if not failed:
        return value
    trial.set_user_attr("realism_violations", list(failed))
    return min(value, -env.worst_cycle_cost - env.fall_penalty)


# A gait out of reach at some phase has an infinite excess; its score stays finite.
MAX_SERVO_SPEED_EXCESS = 10.0


def servo_speed_gate(trial: Any, env: DogzillaGaitEnv, params: GaitParams) -> Optional[float]:
    """The score of a gait deploy would refuse, without simulating it; None if deploy sends it.

    A gait whose joint step between two samples at the env's control period (deploy's
    sample period) exceeds what the servos follow
    (:func:`~dogzilla_gait.policies.servo_speed.joint_step_excess`) is rejected, not
    traded against speed: the robot cannot be sent it at all. It scores below a gait that
    falls in its first scored cycle (W for every scored cycle and the fall penalty) by its
    excess, so a sampler that models the scores (CMA-ES, TPE) is led back towards steps
    the servos can follow instead of meeting a flat wall.
    """
    excess = joint_step_excess(params, env.control_period_s)
    if excess <= 0.0:
        return None
    trial.set_user_attr("servo_speed_excess", excess)
    trial.set_user_attr("sim_s", 0.0)
    return -env.worst_cycle_cost - env.fall_penalty - min(excess, MAX_SERVO_SPEED_EXCESS)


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


@dataclass
class OpenSearch:
    """What a search works on, opened and checked before its first trial."""

    env: DogzillaGaitEnv
    space: Dict[str, Tuple[float, float]]
    storage: Any
    studies: List[Tuple[float, Any]]  # (target speed m/s, its Optuna study)

    def close(self) -> None:
        self.env.close()


def open_search(config: SearchConfig, storage_url: str, study_prefix: str) -> OpenSearch:
    """The env, the search space, the storage and one checked study per target speed.

    Everything that can refuse a search (a space the env does not have, a storage that
    does not open, a study made with another config) fails here, before the first trial,
    so a caller can remove the output folder it made for nothing.

    Raises:
        ConfigError: any of those.
    """
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    s = config.search
    kwargs = config.env_kwargs()
    kwargs["target_speed_range_mps"] = None
    kwargs["max_cycles"] = s.cycles
    env = DogzillaGaitEnv(**kwargs)
    try:
        space = s.space(env.action_fields)
        storage = make_storage(storage_url, s.heartbeat_interval_s, s.grace_period_s, s.max_retry)
        studies = []
        for i, speed in enumerate(float(v) for v in config.eval.target_speeds_mps):
            study = optuna.create_study(
                study_name=study_name(study_prefix, speed),
                storage=storage,
                direction="maximize",
                sampler=make_sampler(s.sampler, config.seed + i),
                load_if_exists=True,
            )
            check_study(study, speed, space, env)
            studies.append((speed, study))
    except BaseException:
        env.close()
        raise
    return OpenSearch(env, space, storage, studies)


def run_search(
    config: SearchConfig,
    out_dir: Path,
    record: Dict[str, Any],
    opened: OpenSearch,
    study_prefix: str,
    n_trials: int,
    stop: Optional[StopFlag] = None,
    budget_sim_s: Optional[float] = None,
    progress: bool = True,
    on_trial: Optional[Callable[[], None]] = None,
) -> SearchResult:
    """Run (or continue) the studies of :func:`open_search`; write best_gait.json.

    Args:
        config: the search config.
        out_dir: the output directory (exists; config.yaml written by the caller).
        record: the run.json document (updated and rewritten here).
        opened: the env, space, storage and studies (closed here).
        study_prefix: study-name prefix.
        n_trials: completed trials per study to reach.
        stop: set it to stop after the current trial.
        budget_sim_s: total simulated seconds (split evenly between the studies).
        progress: show a progress bar.
        on_trial: called after every trial.
    """
    stop = stop or StopFlag()
    per_study_budget = None if budget_sim_s is None else budget_sim_s / len(opened.studies)
    bar = _progress_bar(
        progress, None if budget_sim_s is not None else n_trials * len(opened.studies)
    )
    t0 = time.perf_counter()
    sim_total = 0.0
    best: List[Dict[str, Any]] = []
    status = "finished"
    try:
        for speed, study in opened.studies:
            run = _StudyRun(config, opened, speed, study, n_trials, stop, per_study_budget)
            run.optimize(bar, on_trial)
            sim_total += run.spent_sim_s
            if stop.requested:
                status = "interrupted"
                break
            if run.budget_spent:
                status = "budget spent"
            best.append(run.best_row())
    finally:
        if bar is not None:
            bar.close()
        opened.close()
    wall = time.perf_counter() - t0
    gait_path = out_dir / policy.GAIT_FILE
    if best:
        write_best(config, out_dir, opened, study_prefix, best)
    record["status"] = status
    progress_doc = record.setdefault("progress", {})
    progress_doc["sim_s"] = round(float(progress_doc.get("sim_s", 0.0)) + sim_total, 3)
    progress_doc["wall_s"] = round(float(progress_doc.get("wall_s", 0.0)) + wall, 2)
    record["studies"] = [{k: v for k, v in b.items() if k != "params"} for b in best]
    write_run_json(out_dir, record)
    return SearchResult(gait_path, best, sim_total, wall, status)


def _progress_bar(show: bool, total: Optional[int]) -> Any:
    """A tqdm bar of completed trials (None when not shown)."""
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="trial", dynamic_ncols=True, mininterval=1.0)


class _StudyRun:
    """One study of a search: its objective, its callback, its budget and its best row."""

    def __init__(
        self,
        config: SearchConfig,
        opened: OpenSearch,
        speed: float,
        study: Any,
        n_trials: int,
        stop: StopFlag,
        budget_sim_s: Optional[float],
    ) -> None:
        self.config = config
        self.env = opened.env
        self.space = opened.space
        self.speed = speed
        self.study = study
        self.n_trials = n_trials
        self.stop = stop
        self.budget_sim_s = budget_sim_s
        self.spent_sim_s = 0.0

    @property
    def budget_spent(self) -> bool:
        """The study used its share of the simulated-time budget."""
        return self.budget_sim_s is not None and self.spent_sim_s >= self.budget_sim_s

    def objective(self, trial: Any) -> float:
        """One trial: claim a slot, draw parameters, score them (thesis eqs. 32-34)."""
        import optuna

        s = self.config.search
        claim_slot(trial, self.n_trials)
        trial.set_user_attr("worker", WORKER)
        values = {k: trial.suggest_float(k, lo, hi) for k, (lo, hi) in self.space.items()}
        try:
            params = trial_params(self.env.base_params, values)
            check_samples_per_cycle(params, self.env.control_period_s, "trial")
        except ParameterError as exc:
            raise optuna.TrialPruned(exc.cause) from None
        refused = servo_speed_gate(trial, self.env, params)
        if refused is not None:
            return refused
        seed = s.episode_seed + (trial.number if s.vary_episode_seed else 0)
        infos: List[Dict[str, Any]] = []
        value, sim_s, fell = score_params(
            self.env, params, self.speed, s.cycles, s.warmup_cycles, seed, infos
        )
        if s.realism == "reject":
            value = realism_gate(trial, self.env, infos, value)
        self.spent_sim_s += sim_s
        trial.set_user_attr("sim_s", sim_s)
        trial.set_user_attr("fell", fell)
        return value

    def optimize(self, bar: Any, on_trial: Optional[Callable[[], None]]) -> None:
        """Run trials until the study has ``n_trials`` completed ones, a stop or the budget."""
        import optuna
        from optuna.trial import TrialState

        def after(study: Any, trial: Any) -> None:
            if bar is not None and trial.state == TrialState.COMPLETE:
                bar.update(1)  # the total counts completed trials, not pruned slots
                if study.best_trials:
                    bar.set_postfix(
                        {"v": f"{self.speed:.2f}", "best": f"{study.best_value:.3f}"},
                        refresh=False,
                    )
            if on_trial is not None:
                on_trial()
            if self.stop.requested or self.budget_spent:
                study.stop()

        done = len(self.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        if bar is not None:
            bar.update(min(done, self.n_trials))
        if done < self.n_trials and not self.stop.requested:
            # No per-worker count: MaxTrialsCallback stops every worker when the study
            # (shared by all of them) has n_trials completed trials.
            self.study.optimize(
                self.objective,
                callbacks=[
                    optuna.study.MaxTrialsCallback(self.n_trials, states=(TrialState.COMPLETE,)),
                    after,
                ],
            )

    def best_row(self) -> Dict[str, Any]:
        """The study's best trial as a gait-table row (ConfigError when none completed)."""
        from optuna.trial import TrialState

        name = self.study.study_name
        completed = self.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if not completed:
            raise ConfigError(
                f"study {name} has no completed trial", "raise --trials or widen the ranges"
            )
        top = self.study.best_trial
        if "servo_speed_excess" in top.user_attrs:
            raise ConfigError(
                f"study {name}: every completed trial turns a joint faster than the servos "
                f"follow at {self.env.control_period_s:g} s per sample",
                "raise --trials, allow longer periods (search.ranges.period_s) or a lower "
                "step height",
            )
        return {
            "target_speed_mps": self.speed,
            "study": name,
            "trial": top.number,
            "value": top.value,
            "params": trial_params(self.env.base_params, top.params),
            "completed_trials": len(completed),
        }


def write_best(
    config: SearchConfig,
    out_dir: Path,
    opened: OpenSearch,
    study_prefix: str,
    best: List[Dict[str, Any]],
) -> None:
    """trials.csv and best_gait.json (one row per study's best trial)."""
    from dogzilla_gait.atomic import write_json_atomic

    s = config.search
    write_trials(
        out_dir / TRIALS_FILE,
        opened.storage,
        [study_name(study_prefix, b["target_speed_mps"]) for b in best],
    )
    doc = policy.gait_document(
        [(b["target_speed_mps"], b["params"]) for b in best],
        calibration=config.env_kwargs().get("calibration"),
        sample_period_s=opened.env.control_period_s,
        source=f"{s.sampler} search {out_dir} (studies {study_prefix}-v*)",
        metadata={
            "studies": [{k: v for k, v in b.items() if k != "params"} for b in best],
            "objective": {
                "cycles": s.cycles,
                "warmup_cycles": s.warmup_cycles,
                "episode_seed": s.episode_seed,
                "realism": s.realism,
                "servo_speed": "reject",
            },
            "space": {k: list(v) for k, v in opened.space.items()},
        },
        eval_speeds=[b["target_speed_mps"] for b in best],
        eval_episodes=config.eval.episodes,
        eval_seed=config.eval.seed,
        eval_cycles=config.eval.cycles,
    )
    write_json_atomic(out_dir / policy.GAIT_FILE, doc, overwrite=True)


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
        "model_hash": model_hash(calibration=env.calibration),  # last: the tags are complete
    }
    tag_study(study, tags, checked=("target_speed_mps", "space"))


def write_trials(
    path: Path, storage: Any, names: List[str], value_names: Sequence[str] = ("value",)
) -> None:
    """trials.csv: every trial of the studies (state, value, parameters, sim seconds).

    A multi-objective study names its objectives in ``value_names`` (one column each).
    """
    import optuna

    rows: List[Dict[str, Any]] = []
    keys: List[str] = []
    for name in names:
        study = optuna.load_study(study_name=name, storage=storage)
        for t in study.get_trials(deepcopy=False):
            row = {"study": name, "trial": t.number, "state": t.state.name}
            row.update(zip(value_names, t.values or [None] * len(value_names)))
            row["sim_s"] = t.user_attrs.get("sim_s")
            row.update(t.params)
            rows.append(row)
            keys += [k for k in t.params if k not in keys]
    header = ["study", "trial", "state", *value_names, "sim_s"] + keys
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
    from dogzilla_gait.train.run_dir import RunDir

    if resume:
        return RunDir.reopen(out_dir, command, needs=()).record
    return RunDir.create(
        out_dir, config, command, storage=safe_url(storage_url), study_prefix=study_prefix
    ).record
