"""What ``evaluate`` scores: a gait file or a trained run's policy as a report
:class:`~dogzilla_gait.evaluation.report.Subject`, and the target speeds it is judged at.

A trained run is loaded with project errors for every failure (:func:`load_trained_run`);
a subject's envs can be moved onto a calibration's model or another physics timestep.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, List, Optional

from dogzilla_gait.errors import ArtifactError, ConfigError, DogzillaError


def with_calibration(subject: Any, path: str) -> Any:
    """The subject with every env it makes on the model of this calibration file; its
    report names that model (``evaluated_model_hash``) and the file."""
    import dataclasses

    from dogzilla_gait.policies.calibration import load_calibration
    from dogzilla_gait.policies.gait_file import model_hash

    calibration = load_calibration(path)
    current = model_hash(calibration=calibration)
    if subject.model_hash and subject.model_hash != current:
        print(
            f"warning: {subject.name} was tuned on model {subject.model_hash}, the model of "
            f"{path} is {current}",
            file=sys.stderr,
        )
    make = subject.make_env
    source = dict(subject.source, calibration=str(path), evaluated_model_hash=current)
    return dataclasses.replace(
        subject, make_env=lambda **kw: make(**kw, calibration=calibration), source=source
    )


def with_timestep(subject: Any, timestep_s: float) -> Any:
    """The subject with every env it makes at this physics timestep."""
    import dataclasses

    from dogzilla_gait.envs.physics import check_timestep

    dt = check_timestep(timestep_s, "--physics-timestep")
    make = subject.make_env
    return dataclasses.replace(subject, make_env=lambda **kw: make(**kw, physics_timestep_s=dt))


def gait_subject(path: str, speeds: Optional[List[float]], calibrated: bool = False):
    """A gait file as something to evaluate, and its default target speeds (the model
    hash is checked by :func:`with_calibration` when it is ``calibrated``)."""
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
    from dogzilla_gait.evaluation.report import Subject
    from dogzilla_gait.policies.gait_file import load_gait_file, model_hash

    gait = load_gait_file(path)
    current = model_hash()
    if gait.model_hash and gait.model_hash != current and not calibrated:
        print(
            f"warning: {path} was tuned on model {gait.model_hash}, this is {current}",
            file=sys.stderr,
        )

    def make_env(**overrides: Any) -> Any:
        return DogzillaGaitEnv(control_period_s=gait.sample_period_s, **overrides)

    subject = Subject(
        name=f"gait {path}",
        kind="gait",
        make_env=make_env,
        params_for_speed=gait.params_for_speed,
        model_hash=gait.model_hash,
        source={"gait_file": str(path)},
    )
    return subject, speeds or gait.speeds or [0.10]


def load_trained_run(
    run_dir: Path,
    which: str = "auto",
    fix: str = "pass a directory made by `dogzilla-gait train`, or --gait FILE.json",
) -> Any:
    """``dogzilla_gait.train.policy.load_run`` with project errors for every failure.

    Raises:
        ArtifactError: the directory is missing (``fix`` says what to pass instead), holds
            no run, or the run cannot be loaded (damaged).
        ConfigError: the train extra (stable-baselines3, torch) is not installed.
    """
    try:
        from dogzilla_gait.train.artifacts import require_run_dir
        from dogzilla_gait.train.policy import CONFIG_FILE, RUN_FILE, load_run
    except ImportError as exc:
        raise ConfigError(
            f"loading a trained run needs dogzilla_gait.train.policy ({exc})",
            f"install the train extra, or evaluate its gait file: --gait {run_dir}/best_gait.json",
        ) from None
    require_run_dir(run_dir, fix)
    if not (run_dir / RUN_FILE).exists() and not (run_dir / CONFIG_FILE).exists():
        # Not a damaged run: no run at all (an empty folder, a report folder, a typo).
        raise ArtifactError(
            f"{run_dir} has no {RUN_FILE} or {CONFIG_FILE}: not a run directory",
            "give a run directory made by `dogzilla-gait train`, or a gait file: --gait FILE.json",
        )
    try:
        return load_run(run_dir, which=which)
    except DogzillaError:
        raise
    except Exception as exc:  # a corrupt zip/pickle/YAML surfaces as many exception types
        raise ArtifactError(
            f"cannot load the run in {run_dir}: {type(exc).__name__}: {exc}",
            "re-run training, or evaluate its gait file with --gait",
        ) from None


def run_speeds(run: Any) -> List[float]:
    """The target speeds a run is judged at: its held-out evaluation speeds (config
    ``eval.target_speeds_mps``), else its training speed or the ends and middle of its range."""
    speeds = getattr(getattr(getattr(run, "config", None), "eval", None), "target_speeds_mps", None)
    if speeds:
        return [float(v) for v in speeds]
    kwargs = dict(getattr(run, "env_kwargs", {}) or {})
    span = kwargs.get("target_speed_range_mps")
    if span:
        lo, hi = (float(v) for v in span)
        return [lo, (lo + hi) / 2.0, hi] if hi > lo else [lo]
    return [float(kwargs.get("target_speed_mps", 0.10))]


def require_cycle_policy(run: Any, what: str) -> None:
    """Refuse a run whose policy acts every control tick where one per gait cycle is needed.

    Raises:
        ConfigError: the run trained DogzillaResidual-v0 (or another per-tick env).
    """
    if getattr(run.config, "env_id", "DogzillaGait-v1") != "DogzillaGait-v1":
        raise ConfigError(
            f"{what} needs a policy that chooses a gait every cycle; {run.run_dir} trained "
            f"{run.config.env_id}, whose policy acts every control tick",
            f"export its policy instead: dogzilla-gait export {run.run_dir} --policy policy.npz",
        )


def policy_subject(run: Any, run_dir: Path, speeds: Optional[List[float]]):
    """A trained run's policy as something to evaluate, and its default target speeds."""
    from dogzilla_gait.evaluation.report import Subject

    require_cycle_policy(run, "evaluate RUN_DIR")
    probe = run.make_env()
    base = probe.base_params  # where a cycle starts; the policy replaces it every cycle
    probe.close()

    def steady_params(chosen: List[Any]) -> Any:
        # The definition the run's best_gait.json uses (train.policy.steady_state_params).
        from dogzilla_gait.train.policy import average_params

        last = run.config.gait_export.average_last
        return average_params(chosen[-last:], base)

    record = getattr(run, "record", {}) or {}
    subject = Subject(
        name=f"run {run_dir} ({getattr(run, 'which', '?')} model)",
        kind="policy",
        make_env=run.make_env,
        params_for_speed=lambda _speed: base,
        make_chooser=run.chooser,
        steady_params=steady_params,
        model_hash=record.get("model_hash"),
        source={"run_dir": str(run_dir), "model": getattr(run, "which", None)},
    )
    return subject, speeds or run_speeds(run)
