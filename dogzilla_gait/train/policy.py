"""A trained run, loaded: its config, env, observation statistics and policy.

``load_run(run_dir)`` is what ``evaluate RUN_DIR``, videos and reports build on.
``TrainedRun.predict`` applies the VecNormalize observation statistics saved with the
model, so the policy sees observations scaled exactly as in training.

A policy chooses gait parameters every cycle; what deploy replays is one fixed gait per
target speed, the policy's *steady state*: run it deterministically at that speed and
average the parameters it chose over the last cycles (:func:`steady_state_params`).
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, List, Literal, Optional, Sequence, Tuple, Union

import numpy as np

from dogzilla_gait.envs import metrics as metric_names
from dogzilla_gait.envs.evaluate import Chooser, evaluate_gait_file, evaluate_params
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.errors import ArtifactError, ConfigError
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import GaitFile, gait_file_from_dict, model_hash

# Files of a run directory (see dogzilla_gait/train/ppo.py for who writes them).
CONFIG_FILE = "config.yaml"
RUN_FILE = "run.json"
MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
BEST_MODEL_FILE = "best_model.zip"
BEST_VECNORM_FILE = "best_vecnormalize.pkl"
GAIT_FILE = "best_gait.json"
METRICS_FILE = "metrics.csv"
CURVE_FILE = "learning_curve.png"
CHECKPOINT_DIR = "checkpoints"
TENSORBOARD_DIR = "tb"


@dataclass(frozen=True)
class ObsNormalizer:
    """VecNormalize's observation scaling as plain arrays: clip((obs - mean) / std, ±clip)."""

    mean: np.ndarray
    var: np.ndarray
    epsilon: float
    clip_obs: float

    @classmethod
    def from_vecnormalize(cls, vecnorm: Any) -> Optional[ObsNormalizer]:
        """A snapshot of a VecNormalize's statistics (None if it does not scale observations)."""
        if not getattr(vecnorm, "norm_obs", False):
            return None
        rms = vecnorm.obs_rms
        return cls(
            mean=np.array(rms.mean, dtype=np.float64),
            var=np.array(rms.var, dtype=np.float64),
            epsilon=float(vecnorm.epsilon),
            clip_obs=float(vecnorm.clip_obs),
        )

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        scaled = (np.asarray(obs, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)


def load_normalizer(path: Union[str, Path]) -> Optional[ObsNormalizer]:
    """Read a ``vecnormalize.pkl`` (our own artifact, a pickle by SB3's design).

    Raises:
        ArtifactError: missing, unreadable or not VecNormalize statistics.
    """
    p = Path(path)
    try:
        with open(p, "rb") as handle:
            vecnorm = pickle.load(handle)
    except OSError as exc:
        raise ArtifactError(
            f"cannot read normalisation statistics {p}: {exc.strerror or exc}",
            "the run directory is incomplete; retrain or resume it",
        ) from None
    except Exception as exc:  # a damaged pickle raises almost anything
        raise ArtifactError(
            f"{p} is corrupt ({type(exc).__name__}: {exc})", "retrain or resume the run"
        ) from None
    if not hasattr(vecnorm, "obs_rms") or not hasattr(vecnorm, "clip_obs"):
        raise ArtifactError(f"{p} holds no VecNormalize statistics", "retrain or resume the run")
    return ObsNormalizer.from_vecnormalize(vecnorm)


def policy_chooser(
    model: Any, normalizer: Optional[ObsNormalizer], env: DogzillaGaitEnv
) -> Chooser:
    """A ``chooser(obs, params) -> params`` for :func:`evaluate_params` (deterministic policy)."""

    def choose(obs: np.ndarray, params: GaitParams) -> GaitParams:
        x = normalizer(obs) if normalizer is not None else np.asarray(obs, dtype=np.float32)
        action, _ = model.predict(x, deterministic=True)
        return env.action_to_params(action)

    return choose


def average_params(chosen: Sequence[GaitParams], base: GaitParams) -> GaitParams:
    """The mean of each numeric gait parameter (names and shapes taken from ``base``)."""
    if not chosen:
        return base
    numeric = {
        f.name: round(float(np.mean([getattr(p, f.name) for p in chosen])), 4)
        for f in fields(GaitParams)
        if isinstance(getattr(base, f.name), (int, float))
    }
    return base.replace(**numeric)


def steady_state_params(
    env: DogzillaGaitEnv,
    chooser: Chooser,
    target_speed_mps: float,
    seed: int,
    cycles: int = 10,
    average_last: int = 5,
) -> Tuple[GaitParams, Dict[str, Any]]:
    """Run a policy at one target speed; average the parameters of its last cycles.

    Returns:
        ``(params, metrics)``: the averaged parameters and the evaluator's metrics of the
        policy run itself (it chose per cycle).
    """
    chosen: List[GaitParams] = []

    def recording(obs: np.ndarray, params: GaitParams) -> GaitParams:
        choice = chooser(obs, params)
        chosen.append(choice)
        return choice

    metrics = evaluate_params(
        env,
        env.base_params,
        target_speed_mps,
        episodes=1,
        seed=seed,
        cycles=cycles,
        chooser=recording,
    )
    return average_params(chosen[-average_last:], env.base_params), metrics


def gait_document(
    table: Sequence[Tuple[float, GaitParams]],
    sample_period_s: float,
    source: str,
    metadata: Dict[str, Any],
    eval_speeds: Sequence[float],
    eval_episodes: int,
    eval_seed: int,
    eval_cycles: int,
    calibration: Optional[str] = None,
) -> Dict[str, Any]:
    """A ``best_gait.json`` document: the gait table, each row with its evaluator metrics.

    The metrics are those of ``evaluate --gait`` on this very file (same function, same
    seeds) on the model it was tuned on, so the file says what it achieves. With a
    ``calibration`` (the env's ``calibration`` file) that model is this robot's: the file's
    ``model_hash`` names it and ``metadata.calibration`` says which file it was.
    """
    if calibration is not None:
        metadata = dict(metadata, calibration=str(calibration))
    gait = GaitFile(
        params=table[0][1],
        model_hash=model_hash(calibration=calibration),
        sample_period_s=sample_period_s,
        target_speed_mps=table[0][0] if len(table) == 1 else None,
        per_speed=tuple(table),
        source=source,
        metadata=dict(metadata),
    )
    report = evaluate_gait_file(
        gait,
        list(eval_speeds),
        episodes=eval_episodes,
        seed=eval_seed,
        cycles=eval_cycles,
        env_kwargs={"calibration": calibration} if calibration is not None else None,
    )
    rows = report.get("per_speed", [report])
    doc = gait.to_dict()
    keep = [
        k
        for k in metric_names.METRIC_KEYS
        if k not in (metric_names.TARGET_SPEED, metric_names.KINEMATIC_SPEED)
    ]
    keep += [metric_names.MEAN_REWARD, metric_names.FLAGS]
    by_speed = {round(r[metric_names.TARGET_SPEED], 6): r for r in rows}
    for entry in doc["per_speed"]:
        found = by_speed.get(round(entry["target_speed_mps"], 6))
        if found is not None:
            entry["metrics"] = {k: found.get(k) for k in keep}
    doc.setdefault("metadata", {})["evaluation"] = {
        "episodes": eval_episodes,
        "seed": eval_seed,
        "cycles": eval_cycles,
    }
    gait_file_from_dict(doc, where="generated gait")  # what we write must load
    return doc


@dataclass
class TrainedRun:
    """A training run loaded from its directory.

    Attributes:
        run_dir: the directory.
        config: the resolved :class:`~dogzilla_gait.train.config.TrainConfig`.
        env_kwargs: keyword arguments of the training env.
        model: the SB3 PPO model (CPU).
        normalizer: the saved observation statistics (None if the run did not normalise).
        which: ``"best"`` or ``"last"``: which saved model this is.
        record: the run's ``run.json``.
    """

    run_dir: Path
    config: Any
    env_kwargs: Dict[str, Any]
    model: Any
    normalizer: Optional[ObsNormalizer]
    which: str
    record: Dict[str, Any] = field(default_factory=dict)

    def make_env(self, **overrides: Any) -> Any:
        """A new env like the training env (its ``env.id``); ``overrides`` replace arguments."""
        return self.config.make_env(**overrides)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the policy saw it in training."""
        if self.normalizer is None:
            return np.asarray(obs, dtype=np.float32)
        return self.normalizer(obs)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The action (in [-1, 1]^k) for a raw env observation (one or a batch)."""
        action, _ = self.model.predict(self.normalize(obs), deterministic=deterministic)
        return np.asarray(action)

    def chooser(self, env: DogzillaGaitEnv) -> Chooser:
        """A ``chooser`` for :func:`~dogzilla_gait.envs.evaluate.evaluate_params`."""
        return policy_chooser(self.model, self.normalizer, env)


def load_run(
    run_dir: Union[str, Path], which: Literal["auto", "best", "last"] = "auto"
) -> TrainedRun:
    """Load a run directory written by ``dogzilla-gait train``.

    Args:
        run_dir: the run directory.
        which: ``"best"`` (best_model.zip, chosen by held-out evaluation), ``"last"``
            (model.zip, the latest state) or ``"auto"`` (best if there is one).

    Raises:
        ArtifactError: a file is missing or corrupt, or the model does not fit the env.
    """
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train.artifacts import read_json, require_run_dir

    run = require_run_dir(run_dir)
    try:
        config = train_config.load(train_config.TrainConfig, run / CONFIG_FILE)
    except ConfigError as exc:
        raise ArtifactError(
            f"{run / CONFIG_FILE} is not a valid train config: {exc.cause}",
            "the run directory is damaged",
        ) from None
    record = read_json(run / RUN_FILE, "run record")
    if which == "auto":
        which = "best" if (run / BEST_MODEL_FILE).exists() else "last"
    if which not in ("best", "last"):
        raise ArtifactError(
            f"which = {which!r} is not a saved model", "use 'best', 'last' or 'auto'"
        )
    model_path = run / (BEST_MODEL_FILE if which == "best" else MODEL_FILE)
    stats_path = run / (BEST_VECNORM_FILE if which == "best" else VECNORM_FILE)
    model = load_model(model_path)
    normalizer = load_normalizer(stats_path) if config.ppo.normalize_config else None
    env_kwargs = config.env_kwargs()
    probe = config.make_env()
    try:
        if model.observation_space.shape != probe.observation_space.shape or (
            model.action_space.shape != probe.action_space.shape
        ):
            raise ArtifactError(
                f"{model_path} was trained for observation {model.observation_space.shape} / "
                f"action {model.action_space.shape}, the env now has "
                f"{probe.observation_space.shape} / {probe.action_space.shape}",
                "retrain with this version of the env",
            )
        if normalizer is not None and normalizer.mean.shape != probe.observation_space.shape:
            raise ArtifactError(
                f"{stats_path} does not fit the observation space", "retrain the run"
            )
    finally:
        probe.close()
    return TrainedRun(run, config, env_kwargs, model, normalizer, which, record)


def load_model(path: Union[str, Path]) -> Any:
    """Load an SB3 PPO zip on the CPU; missing or corrupt raises ArtifactError."""
    from stable_baselines3 import PPO

    p = Path(path)
    if not p.is_file():
        raise ArtifactError(f"{p} is missing", "the run has no such model yet; train or resume it")
    try:
        return PPO.load(p, device="cpu")
    except Exception as exc:  # zip, pickle and torch errors alike
        raise ArtifactError(
            f"{p} is corrupt ({type(exc).__name__}: {exc})", "retrain or resume the run"
        ) from None
