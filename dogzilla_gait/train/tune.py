"""PPO hyperparameter tuning on short runs (Optuna), the way rl-baselines3-zoo tunes.

Each trial trains a short PPO run from a base train config with some hyperparameters
drawn from the search space, scores it by the run's best held-out evaluation score
(mean reward per cycle over the eval speeds, the same number ``train`` keeps its best
model by), and keeps the run directory. The best set is written as a complete,
ready-to-use train config (``best_ppo.yaml``). Any number of workers on any machines
join one study through a shared storage URL; trials carry heartbeats so a dead worker's
trial is failed and re-queued.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Literal, Optional, Sequence, Tuple

from dogzilla_gait.config import load_config, to_plain
from dogzilla_gait.errors import ConfigError

BEST_CONFIG_FILE = "best_ppo.yaml"
TRIALS_DIR = "trials"

# Hyperparameters a space may name: PPO config fields, plus net_arch ("64,64" strings).
_TUNABLE_FLOATS = (
    "learning_rate",
    "gamma",
    "gae_lambda",
    "ent_coef",
    "clip_range",
    "max_grad_norm",
)
_TUNABLE_INTS = ("n_steps", "batch_size", "n_epochs")
TUNABLE = _TUNABLE_FLOATS + _TUNABLE_INTS + ("net_arch", "log_std_init")


@dataclass(frozen=True)
class ParamSpace:
    """One hyperparameter's range: ``low``/``high`` (``log`` for a log scale) or ``choices``."""

    low: Optional[float] = None
    high: Optional[float] = None
    log: bool = False
    choices: Optional[Tuple[Any, ...]] = None

    def __post_init__(self) -> None:
        if self.choices is not None:
            if not self.choices or self.low is not None or self.high is not None:
                raise ValueError("give either choices or low/high")
        elif self.low is None or self.high is None or not self.low < self.high:
            raise ValueError("give low < high (or choices)")
        elif self.log and self.low <= 0:
            raise ValueError("a log range needs low > 0")


def _default_space() -> Dict[str, ParamSpace]:
    return {
        "learning_rate": ParamSpace(low=1e-4, high=3e-3, log=True),
        "n_steps": ParamSpace(choices=(64, 128, 256)),
        "gamma": ParamSpace(low=0.8, high=0.99),
        "ent_coef": ParamSpace(low=1e-6, high=1e-2, log=True),
        "clip_range": ParamSpace(low=0.1, high=0.3),
        "net_arch": ParamSpace(choices=("32,32", "64,64")),
    }


@dataclass(frozen=True)
class TuneSettings:
    """How the tuning study runs.

    Attributes:
        sampler: ``tpe`` (default), ``random`` or ``cmaes`` (continuous ranges only).
        n_trials: completed trials of the study; all workers stop when it has them.
        n_timesteps: PPO timesteps (gait cycles) of each trial's short run.
        study: study name.
        heartbeat_interval_s: Optuna heartbeat, so a killed worker's trial is failed.
        grace_period_s: seconds without heartbeat before that (None: 2x the interval).
        max_retry: how often a trial failed by a dead worker is re-queued.
        space: ``{name: {low, high, log} | {choices}}``; names from :data:`TUNABLE`.
    """

    sampler: Literal["tpe", "random", "cmaes"] = "tpe"
    n_trials: int = 20
    n_timesteps: int = 4000
    study: str = "tune"
    heartbeat_interval_s: int = 60
    grace_period_s: Optional[int] = None
    max_retry: int = 3
    space: Dict[str, ParamSpace] = field(default_factory=_default_space)

    def __post_init__(self) -> None:
        if self.n_trials < 1 or self.n_timesteps < 1:
            raise ValueError("n_trials and n_timesteps must be at least 1")
        unknown = sorted(set(self.space) - set(TUNABLE))
        if unknown:
            raise ValueError(f"space: unknown hyperparameter {unknown[0]!r} (allowed: {TUNABLE})")


@dataclass(frozen=True)
class TuneConfig:
    """Everything ``tune`` reads.

    Attributes:
        seed: seed of the sampler and of every trial's run.
        base_config: the train config the trials start from (YAML path).
        base_overrides: ``key=value`` overrides applied to it before the hyperparameters
            (e.g. a smaller evaluation for the short runs).
        tune: the study settings.
    """

    seed: int = 0
    base_config: str = "configs/quickstart.yaml"
    base_overrides: Tuple[str, ...] = ()
    tune: TuneSettings = TuneSettings()


def load_tune_config(path: Optional[str], overrides: Sequence[str] = ()) -> TuneConfig:
    """A tune YAML (plus ``--set`` overrides) as a validated :class:`TuneConfig`."""
    return load_config(TuneConfig, path or None, overrides)


def suggest(trial: Any, space: Dict[str, ParamSpace]) -> Dict[str, Any]:
    """Draw one hyperparameter set from ``space``."""
    values: Dict[str, Any] = {}
    for name, spec in space.items():
        if spec.choices is not None:
            values[name] = trial.suggest_categorical(name, list(spec.choices))
        elif name in _TUNABLE_INTS:
            values[name] = trial.suggest_int(name, int(spec.low), int(spec.high), log=spec.log)
        else:
            values[name] = trial.suggest_float(name, spec.low, spec.high, log=spec.log)
    return values


def hyperparameter_overrides(values: Dict[str, Any]) -> List[str]:
    """``--set`` strings that put a drawn set into a train config."""
    out = []
    for name, value in values.items():
        if name == "net_arch":
            out.append(f"ppo.policy_kwargs.net_arch=[{value}]")
        elif name == "log_std_init":
            out.append(f"ppo.policy_kwargs.log_std_init={value}")
        else:
            out.append(f"ppo.{name}={value}")
    return out


def trial_config(config: TuneConfig, values: Dict[str, Any]) -> Any:
    """The train config of one trial: base + overrides + hyperparameters + budget."""
    from dogzilla_gait.train import config as config_lib

    overrides = list(config.base_overrides) + hyperparameter_overrides(values)
    overrides += [f"ppo.n_timesteps={config.tune.n_timesteps}", f"seed={config.seed}"]
    train_config = config_lib.load(config_lib.TrainConfig, config.base_config, overrides)
    ppo = train_config.ppo
    # A minibatch larger than one rollout is not PPO any more; shrink it to fit.
    rollout = ppo.n_steps * ppo.n_envs
    if ppo.batch_size > rollout:
        train_config = dataclasses.replace(
            train_config, ppo=dataclasses.replace(ppo, batch_size=rollout)
        )
    return train_config


def run_tune(
    config: TuneConfig,
    out_dir: Path,
    study: Any,
    n_trials: int,
    command: str,
    stop: Any = None,
) -> Dict[str, Any]:
    """Run the tuning study of :func:`open_tune_study`; write ``best_ppo.yaml``; summarise."""
    import optuna
    from optuna.trial import TrialState

    from dogzilla_gait.train.stop import StopFlag

    study_name = study.study_name
    stop = stop or StopFlag()
    trials_dir = out_dir / TRIALS_DIR
    trials_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def after(study: optuna.Study, trial: Any) -> None:
        done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
        print(
            f"tune: trial {trial.number} {trial.state.name} value={trial.value} "
            f"({done}/{n_trials} complete)",
            flush=True,
        )
        if stop.requested:
            study.stop()

    study.optimize(
        make_objective(config, trials_dir, command, stop),
        callbacks=[optuna.study.MaxTrialsCallback(n_trials, states=(TrialState.COMPLETE,)), after],
    )
    completed = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    summary: Dict[str, Any] = {
        "study": study_name,
        "completed_trials": len(completed),
        "wall_s": round(time.perf_counter() - t0, 2),
        "status": "interrupted" if stop.requested else "finished",
    }
    if completed:
        best = study.best_trial
        write_best_config(config, best, len(completed), study_name, out_dir / BEST_CONFIG_FILE)
        summary.update(
            {"best_trial": best.number, "best_value": best.value, "best_params": best.params}
        )
    return summary


def open_tune_study(config: TuneConfig, storage_url: str, study_name: str) -> Any:
    """The tuning study, created or joined and checked, before any trial runs.

    Raises:
        ConfigError: the sampler cannot draw the space, the storage does not open, or
            the study was made for something else.
    """
    import optuna

    from dogzilla_gait.train.storage import make_storage
    from dogzilla_gait.train.studies import make_sampler, tag_study

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    s = config.tune
    if s.sampler == "cmaes" and any(p.choices is not None for p in s.space.values()):
        raise ConfigError(
            "the cmaes sampler cannot draw categorical hyperparameters",
            "use sampler: tpe or random, or give ranges instead of choices",
        )
    storage = make_storage(storage_url, s.heartbeat_interval_s, s.grace_period_s, s.max_retry)
    study = optuna.create_study(
        study_name=study_name,
        storage=storage,
        direction="maximize",
        sampler=make_sampler(s.sampler, config.seed),
        load_if_exists=True,
    )
    tag_study(study, {"base_config": config.base_config, "kind": "tune"}, checked=("kind",))
    return study


def make_objective(config: TuneConfig, trials_dir: Path, command: str, stop: Any) -> Any:
    """The study's objective: one short PPO run per trial, scored by its best evaluation."""
    import optuna

    from dogzilla_gait.train import ppo as ppo_lib

    def objective(trial: optuna.Trial) -> float:
        values = suggest(trial, config.tune.space)
        try:
            train_config = trial_config(config, values)
        except ConfigError as exc:
            raise optuna.TrialPruned(exc.cause) from None
        run_dir = trials_dir / f"trial_{trial.number:04d}"
        record = ppo_lib.train(train_config, run_dir, command, stop=stop, progress=False)
        trial.set_user_attr("run_dir", str(run_dir))
        trial.set_user_attr("sim_s", record.get("progress", {}).get("sim_s"))
        if record.get("status") == "interrupted":
            raise optuna.TrialPruned("interrupted")
        score = record.get("progress", {}).get("best_score")
        if score is None:
            raise optuna.TrialPruned("the run made no evaluation")
        return float(score)

    return objective


def write_best_config(
    config: TuneConfig, best: Any, completed: int, study_name: str, path: Path
) -> None:
    """The best trial's hyperparameters as a ready train config (the base config's length)."""
    import yaml

    from dogzilla_gait.atomic import write_text_atomic
    from dogzilla_gait.train import config as config_lib

    best_config = trial_config(config, best.params)
    # The ready config trains as long as the base config asks, not the short budget.
    base = config_lib.load(config_lib.TrainConfig, config.base_config, list(config.base_overrides))
    best_config = dataclasses.replace(
        best_config, ppo=dataclasses.replace(best_config.ppo, n_timesteps=base.ppo.n_timesteps)
    )
    header = (
        f"# Best PPO hyperparameters of study {study_name} (trial {best.number}, "
        f"score {best.value:.4f}, {completed} trials of {config.tune.n_timesteps} "
        f"timesteps)\n# Train with: dogzilla-gait train --config {path}\n"
    )
    body = yaml.safe_dump(to_plain(best_config), sort_keys=False, default_flow_style=None)
    write_text_atomic(path, header + body)
