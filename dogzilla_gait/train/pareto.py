"""The Pareto front of the gait space: speed, cost of transport and minimum stability margin.

One multi-objective Optuna study (NSGA-II or multi-objective TPE, Optuna's own samplers)
over the same search box as ``search`` (:meth:`ParetoSettings.space`, plus the phase
order and the swing shape as categorical parameters when the config lists several). A
trial runs one fixed parameter set through the evaluator
(:func:`~dogzilla_gait.envs.evaluate.evaluate_params`, the yardstick of every other
comparison in the project) and returns three of its metrics:

- ``mean_speed_mps``, maximised: the measured forward speed, m/s;
- ``cost_of_transport``, minimised: energy / (m g distance);
- ``stability_margin_min_m``, maximised: the unclipped static stability margin's minimum
  over the physics steps with a foot down, m.

A gait that falls, fails the realism gate (:mod:`dogzilla_gait.envs.realism`) or makes
no forward progress has no place on the front: its trial is failed (Optuna state FAIL,
the reason and the metrics in its user attributes), never scored. The front is Optuna's
own ``study.best_trials``. Reference gaits (the thesis gait, gait tables) go through the
same evaluator in the same world and are placed against it (:func:`dominated_by`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.envs import metrics as metric_names
from dogzilla_gait.envs import realism
from dogzilla_gait.envs.evaluate import evaluate_params
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.errors import ConfigError, ParameterError
from dogzilla_gait.policies.gait import GaitParams, check_samples_per_cycle
from dogzilla_gait.policies.gait_file import GaitFile
from dogzilla_gait.policies.servo_speed import joint_step_excess
from dogzilla_gait.tables import Column, format_table
from dogzilla_gait.train.policy import GAIT_FILE
from dogzilla_gait.train.search import trial_params, write_trials
from dogzilla_gait.train.stop import StopFlag
from dogzilla_gait.train.storage import make_storage, safe_url
from dogzilla_gait.train.studies import WORKER, claim_slot, make_sampler, tag_study
from dogzilla_gait.train.study_config import ParetoConfig

DB_FILE = "pareto.db"
JSON_FILE = "pareto.json"
PLOT_FILE = "pareto.png"
TABLE_FILE = "pareto.txt"
TRIALS_FILE = "trials.csv"
KIND = "dogzilla-gait/pareto"
# (metric, direction): the study's objectives, in the order of a trial's values.
OBJECTIVES: Tuple[Tuple[str, str], ...] = (
    (metric_names.MEAN_SPEED, "maximize"),
    (metric_names.COST_OF_TRANSPORT, "minimize"),
    (metric_names.MARGIN_MIN, "maximize"),
)
OBJECTIVE_NAMES: Tuple[str, ...] = tuple(name for name, _ in OBJECTIVES)
DIRECTIONS: Tuple[str, ...] = tuple(direction for _, direction in OBJECTIVES)


class GaitExcluded(Exception):
    """Raised inside a trial whose gait has no place on the front (Optuna fails it)."""


def exclusion(metrics: Dict[str, Any], limits: realism.RealismLimits) -> Optional[str]:
    """Why a gait's metrics have no place on the front, or None when they do.

    A fall, a failed realism gate, or no forward progress (the cost of transport is only
    defined for a gait that gets somewhere).
    """
    if metrics[metric_names.FALLS]:
        return "fell (" + ", ".join(metrics.get("termination_reasons") or ["fall"]) + ")"
    if realism.violations(metrics, limits):
        return "realism gate: " + realism.describe(metrics, limits)
    if metrics[metric_names.COST_OF_TRANSPORT] is None or metrics[metric_names.MEAN_SPEED] <= 0.0:
        return "no forward progress"
    if metrics[metric_names.MARGIN_MIN] is None:
        return "no foot on the ground"
    return None


def servo_speed_exclusion(params: GaitParams, sample_period_s: float) -> Optional[str]:
    """Why deploy would refuse the gait at this sample period (its joint step between two
    samples exceeds what the servos follow), or None; decided before any rollout."""
    excess = joint_step_excess(params, sample_period_s)
    if excess <= 0.0:
        return None
    return (
        f"servo speed: a joint would turn {100 * excess:.0f} % further per "
        f"{1000 * sample_period_s:g} ms sample than the servos follow"
    )


def objective_values(metrics: Dict[str, Any]) -> Tuple[float, ...]:
    """A metrics dict's values of :data:`OBJECTIVES`, in order."""
    return tuple(float(metrics[name]) for name in OBJECTIVE_NAMES)


def dominated_by(
    points: np.ndarray, front: np.ndarray, directions: Sequence[str] = DIRECTIONS
) -> np.ndarray:
    """Which front members dominate each point (Pareto dominance, vectorised).

    ``a`` dominates ``b`` when it is at least as good in every objective and better in one.

    Args:
        points: ``(n, k)`` objective values.
        front: ``(m, k)`` objective values.
        directions: ``"maximize"`` or ``"minimize"`` per objective.

    Returns:
        ``(n, m)`` bool: ``[i, j]`` is True when ``front[j]`` dominates ``points[i]``.
    """
    sign = np.array([-1.0 if d == "maximize" else 1.0 for d in directions])
    p = np.asarray(points, dtype=float).reshape(-1, len(sign))[:, None, :] * sign
    f = np.asarray(front, dtype=float).reshape(-1, len(sign))[None, :, :] * sign
    return np.all(f <= p, axis=2) & np.any(f < p, axis=2)


@dataclass
class OpenPareto:
    """What a Pareto study works on, opened and checked before its first trial."""

    env: DogzillaGaitEnv
    space: Dict[str, Tuple[float, float]]
    phase_orders: Tuple[str, ...]
    shapes: Tuple[str, ...]
    storage: Any
    study: Any

    def close(self) -> None:
        self.env.close()


def rollout_env(config: ParetoConfig, control_period_s: Optional[float] = None) -> DogzillaGaitEnv:
    """The env every trial and every reference gait is evaluated in (one world)."""
    kwargs = config.env_kwargs()
    kwargs["target_speed_range_mps"] = None
    kwargs["max_cycles"] = config.pareto.cycles
    if control_period_s is not None:
        kwargs["control_period_s"] = control_period_s
    return DogzillaGaitEnv(**kwargs)


def evaluate_gait(env: DogzillaGaitEnv, params: GaitParams, config: ParetoConfig) -> Dict[str, Any]:
    """The evaluator's metrics of one gait in the study's rollout (cycles, seed, V_ref)."""
    p = config.pareto
    return evaluate_params(
        env,
        params,
        p.target_speed_mps,
        episodes=1,
        seed=p.episode_seed,
        cycles=p.cycles,
        warmup_cycles=p.warmup_cycles,
    )


def open_pareto(config: ParetoConfig, storage_url: str, study_name: str) -> OpenPareto:
    """The env, the search box, the storage and the checked study.

    Raises:
        ConfigError: the storage does not open, or the study was made with another box,
            phase orders, swing shapes or objectives.
    """
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    p = config.pareto
    env = rollout_env(config)
    try:
        space = p.space(env.action_fields)
        phase_orders = tuple(p.phase_orders) or (env.base_params.phase_order,)
        shapes = tuple(p.shapes) or (env.base_params.shape,)
        storage = make_storage(storage_url, p.heartbeat_interval_s, p.grace_period_s, p.max_retry)
        study = optuna.create_study(
            study_name=study_name,
            storage=storage,
            directions=list(DIRECTIONS),
            sampler=make_sampler(p.sampler, config.seed, p.population_size),
            load_if_exists=True,
        )
        from dogzilla_gait.policies.gait_file import model_hash

        tags = {
            "kind": "pareto",
            "objectives": [list(o) for o in OBJECTIVES],
            "space": {k: list(v) for k, v in space.items()},
            "phase_orders": list(phase_orders),
            "shapes": list(shapes),
            "base_params": env.base_params.to_dict(),
            "sample_period_s": env.control_period_s,
            "model_hash": model_hash(),  # written last: marks the tags complete
        }
        checked = ("kind", "objectives", "space", "phase_orders", "shapes")
        tag_study(study, tags, checked=checked)
    except BaseException:
        env.close()
        raise
    return OpenPareto(env, space, phase_orders, shapes, storage, study)


@dataclass
class ParetoResult:
    """What a Pareto study produced: its front and how its trials ended."""

    front: List[Dict[str, Any]]
    completed: List[Dict[str, Any]]
    excluded: List[Dict[str, Any]]
    sim_s: float
    wall_s: float
    status: str


def trial_gait(trial: Any, base: GaitParams) -> GaitParams:
    """The gait a trial's parameters (the box, and the phase order and shape if searched)
    describe."""
    return trial_params(base, dict(trial.params))


def run_pareto(
    config: ParetoConfig,
    opened: OpenPareto,
    n_trials: int,
    stop: Optional[StopFlag] = None,
    progress: bool = True,
) -> ParetoResult:
    """Run (or continue) the study of :func:`open_pareto` to ``n_trials`` completed trials.

    Raises:
        ConfigError: no gait of the study stayed up and passed the realism gate.
    """
    import optuna
    from optuna.trial import TrialState

    stop = stop or StopFlag()
    env, study = opened.env, opened.study
    categories = _categories(opened)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_trials, unit="trial", dynamic_ncols=True, mininterval=1.0)
    spent = {"sim_s": 0.0}
    t0 = time.perf_counter()

    def objective(trial: optuna.Trial) -> Tuple[float, ...]:
        return _score_trial(trial, config, opened, categories, n_trials, spent)

    def after(study: optuna.Study, trial: Any) -> None:
        if bar is not None and trial.state == TrialState.COMPLETE:
            bar.update(1)
        if stop.requested:
            study.stop()

    done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    if bar is not None:
        bar.update(min(done, n_trials))
    try:
        if done < n_trials and not stop.requested:
            _optimize_quietly(study, objective, n_trials, after)
    finally:
        if bar is not None:
            bar.close()
        opened.close()
    wall = time.perf_counter() - t0
    status = "interrupted" if stop.requested else "finished"
    return _pareto_result(study, env.base_params, spent["sim_s"], wall, status)


def _categories(opened: OpenPareto) -> Dict[str, Sequence[Any]]:
    """The categorical parameters with more than one choice (name -> choices)."""
    return {
        name: choices
        for name, choices in (("phase_order", opened.phase_orders), ("shape", opened.shapes))
        if len(choices) > 1
    }


def _score_trial(
    trial: Any,
    config: ParetoConfig,
    opened: OpenPareto,
    categories: Dict[str, Sequence[Any]],
    n_trials: int,
    spent: Dict[str, float],
) -> Tuple[float, ...]:
    """One trial: its gait sampled, checked, simulated and scored (or pruned or excluded)."""
    import optuna

    env, space = opened.env, opened.space
    claim_slot(trial, n_trials)
    trial.set_user_attr("worker", WORKER)
    values: Dict[str, Any] = {k: trial.suggest_float(k, lo, hi) for k, (lo, hi) in space.items()}
    for name, choices in categories.items():
        values[name] = trial.suggest_categorical(name, choices)
    try:
        params = trial_params(env.base_params, values)
        check_samples_per_cycle(params, env.control_period_s, "trial")
    except ParameterError as exc:
        raise optuna.TrialPruned(exc.cause) from None
    refused = servo_speed_exclusion(params, env.control_period_s)
    if refused is not None:  # deploy could not send it: not simulated, off the front
        trial.set_user_attr("sim_s", 0.0)
        trial.set_user_attr("excluded", refused)
        raise GaitExcluded(refused)
    metrics = evaluate_gait(env, params, config)
    sim_s = _rollout_sim_s(metrics, params, env)
    spent["sim_s"] += sim_s
    trial.set_user_attr("sim_s", sim_s)
    trial.set_user_attr("metrics", _plain_metrics(metrics))
    reason = exclusion(metrics, env.realism_limits)
    if reason is not None:
        trial.set_user_attr("excluded", reason)
        raise GaitExcluded(reason)
    return objective_values(metrics)


def _optimize_quietly(study: Any, objective: Any, n_trials: int, after: Any) -> None:
    """Optimise to ``n_trials`` completed trials, Optuna's per-failure warnings off."""
    import optuna
    from optuna.trial import TrialState

    # Optuna logs every failed trial as a warning with a traceback; an excluded gait is
    # an expected outcome whose reason pareto.json keeps, so its log is kept quiet.
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    try:
        study.optimize(
            objective,
            catch=(GaitExcluded,),
            callbacks=[
                optuna.study.MaxTrialsCallback(n_trials, states=(TrialState.COMPLETE,)),
                after,
            ],
        )
    finally:
        optuna.logging.set_verbosity(verbosity)


def _pareto_result(
    study: Any, base: GaitParams, sim_s: float, wall_s: float, status: str
) -> ParetoResult:
    """The study's front, completed and excluded trials; ConfigError when none completed."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    completed = [_trial_row(t, base) for t in trials if t.state == TrialState.COMPLETE]
    excluded = [
        {"trial": t.number, "reason": t.user_attrs["excluded"]}
        for t in trials
        if t.state == TrialState.FAIL and "excluded" in t.user_attrs
    ]
    if not completed:
        raise ConfigError(
            f"no gait of study {study.study_name} stayed up and passed the realism gate "
            f"({len(excluded)} excluded)",
            "raise --trials or narrow pareto.ranges to gaits that walk",
        )
    front = [_trial_row(t, base) for t in study.best_trials]
    front.sort(key=lambda row: row["objectives"][metric_names.MEAN_SPEED])
    return ParetoResult(front, completed, excluded, sim_s, wall_s, status)


def _rollout_sim_s(metrics: Dict[str, Any], params: GaitParams, env: DogzillaGaitEnv) -> float:
    """Simulated seconds of one evaluated episode: settling plus the cycles run."""
    return env.settle_s + int(metrics["cycles"]) * params.period_s


def _plain_metrics(metrics: Dict[str, Any]) -> Dict[str, Any]:
    """The metrics without the parameters (a trial keeps those as its own params)."""
    return {k: v for k, v in metrics.items() if k != "params"}


def _trial_row(trial: Any, base: GaitParams) -> Dict[str, Any]:
    return {
        "trial": trial.number,
        "params": trial_gait(trial, base).to_dict(),
        "objectives": dict(zip(OBJECTIVE_NAMES, trial.values)),
        "metrics": trial.user_attrs.get("metrics", {}),
    }


def evaluate_references(
    config: ParetoConfig, gaits: Sequence[Tuple[str, GaitFile]], front: List[Dict[str, Any]]
) -> List[Dict[str, Any]]:
    """Every row of the reference gait files, evaluated like a trial and placed on the front.

    Each file is run at its own sample period (as ``evaluate --gait`` and ``deploy`` run
    it), in the study's world, cycles and seed. A reference row records which front
    trials dominate it (none: it lies on the front or beyond it) and, like a trial,
    whether it would have been excluded.
    """
    front_values = np.array([[row["objectives"][n] for n in OBJECTIVE_NAMES] for row in front])
    rows: List[Dict[str, Any]] = []
    for path, gait in gaits:
        table = list(gait.per_speed) or [(gait.target_speed_mps, gait.params)]
        env = rollout_env(config, control_period_s=gait.sample_period_s)
        try:
            for speed, params in table:
                metrics = evaluate_gait(env, params, config)
                reason = exclusion(metrics, env.realism_limits)
                row: Dict[str, Any] = {
                    "file": str(path),
                    "label": _label(path, speed, len(table)),
                    "target_speed_mps": speed,
                    "sample_period_s": gait.sample_period_s,
                    "params": params.to_dict(),
                    "metrics": _plain_metrics(metrics),
                    "excluded": reason,
                    "objectives": None,
                    "dominated_by": None,
                }
                if reason is None:
                    values = np.array(objective_values(metrics))
                    beaten = dominated_by(values[None], front_values)[0]
                    row["objectives"] = dict(zip(OBJECTIVE_NAMES, values.tolist()))
                    row["dominated_by"] = [front[j]["trial"] for j in np.flatnonzero(beaten)]
                rows.append(row)
        finally:
            env.close()
    return rows


def reference_name(path: str) -> str:
    """A reference file's name on the plot: its stem (a run's gait table: the run's folder)."""
    p = Path(path)
    return p.parent.name if p.name == GAIT_FILE and p.parent.name else p.stem


def _label(path: str, speed: Optional[float], rows: int) -> str:
    """The file's name and, for a row of a table, the row's target speed."""
    name = reference_name(path)
    return name if rows == 1 or speed is None else f"{name} {speed:.2f}"


def pareto_document(
    config: ParetoConfig,
    result: ParetoResult,
    references: List[Dict[str, Any]],
    study_name: str,
    storage_url: str,
    sample_period_s: float,
) -> Dict[str, Any]:
    """The pareto.json document: the front, every completed trial's objectives, the
    excluded trials' reasons, and the reference gaits placed on the front."""
    from dogzilla_gait.policies.gait_file import model_hash

    p = config.pareto
    return {
        "schema_version": 1,
        "kind": KIND,
        "objectives": [{"metric": name, "direction": d} for name, d in OBJECTIVES],
        "study": study_name,
        "storage": safe_url(storage_url),
        "sampler": p.sampler,
        "status": result.status,
        "rollout": {
            "cycles": p.cycles,
            "warmup_cycles": p.warmup_cycles,
            "episode_seed": p.episode_seed,
            "target_speed_mps": p.target_speed_mps,
            "sample_period_s": sample_period_s,
            "realism_limits": {
                "speed_factor": config.env.realism_speed_factor,
                "slip_mm": config.env.realism_slip_mm,
            },
        },
        "model_hash": model_hash(),
        "trials": {
            "completed": len(result.completed),
            "excluded": len(result.excluded),
            "on_front": len(result.front),
        },
        "front": result.front,
        "references": references,
        "completed": [
            {
                "trial": row["trial"],
                **row["objectives"],
                "phase_order": row["params"]["phase_order"],
                "shape": row["params"]["shape"],
            }
            for row in result.completed
        ],
        "excluded": result.excluded,
    }


def _reference_place(row: Dict[str, Any]) -> str:
    if row.get("excluded"):
        return "excluded: " + row["excluded"]
    beaten = row.get("dominated_by") or []
    return f"dominated by {len(beaten)}" if beaten else "on the front"


TABLE_COLUMNS = (
    Column("gait", "gait", left=True),
    Column("order", lambda r: r["params"]["phase_order"], left=True),
    Column("shape", lambda r: r["params"]["shape"], left=True),
    Column("speed m/s", lambda r: r["metrics"].get(metric_names.MEAN_SPEED), "{:.3f}"),
    Column("CoT", lambda r: r["metrics"].get(metric_names.COST_OF_TRANSPORT), "{:.2f}"),
    Column(
        "min margin mm", lambda r: r["metrics"].get(metric_names.MARGIN_MIN), "{:.1f}", scale=1000.0
    ),
    Column("slip mm", lambda r: r["metrics"].get(metric_names.CONTACT_SLIP), "{:.1f}"),
    Column("tilt deg", lambda r: r["metrics"].get(metric_names.MAX_TILT), "{:.1f}"),
    Column("T s", lambda r: r["params"]["period_s"], "{:.2f}"),
    Column("beta", lambda r: r["params"]["beta"], "{:.2f}"),
    Column("xs mm", lambda r: r["params"]["xs_mm"], "{:.1f}"),
    Column("xg mm", lambda r: r["params"]["xg_mm"], "{:.1f}"),
    Column("zm mm", lambda r: r["params"]["zm_mm"], "{:.1f}"),
    Column("place", "place", left=True),
)


def format_front(doc: Dict[str, Any]) -> str:
    """The front (by speed) and the reference gaits as one text table."""
    rows = [dict(r, gait=f"trial {r['trial']}", place="on the front") for r in doc["front"]]
    rows += [dict(r, gait=r["label"], place=_reference_place(r)) for r in doc["references"]]
    return format_table(rows, TABLE_COLUMNS)


def write_trials_csv(path: Path, storage_url: str, study_name: str, config: ParetoConfig) -> None:
    """trials.csv of the study: state, the three objectives, parameters, sim seconds."""
    p = config.pareto
    storage = make_storage(storage_url, p.heartbeat_interval_s, p.grace_period_s, p.max_retry)
    write_trials(path, storage, [study_name], OBJECTIVE_NAMES)
