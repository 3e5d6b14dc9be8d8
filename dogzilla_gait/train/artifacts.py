"""Run directories' parts: atomic writes, the resolved config, and ``run.json`` provenance
(the directory itself, made or resumed: :class:`~dogzilla_gait.train.run_dir.RunDir`).

Every file goes through a temporary file in the same directory and a rename, so a
reader (or a crash) never sees half a file. A run directory that exists is refused
unless the caller resumes it.
"""

from __future__ import annotations

import datetime as _dt
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, Sequence, Union

from dogzilla_gait.atomic import write_json_atomic, write_text_atomic
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.provenance import git_revision, machine, now_iso, versions
from dogzilla_gait.reading import read_json_object

if TYPE_CHECKING:
    from dogzilla_gait.train.config import TrainConfig

RUN_KIND = "dogzilla-gait/run"


def write_yaml_atomic(path: Union[str, Path], data: Any) -> Path:
    """Write plain data as YAML atomically (keys in the order given)."""
    import yaml

    return write_text_atomic(path, yaml.safe_dump(data, sort_keys=False, default_flow_style=None))


def new_run_dir(path: Union[str, Path]) -> Path:
    """Create an empty run directory; refuse one that already holds files.

    Raises:
        ArtifactError: the directory exists and is not empty.
    """
    p = Path(path)
    if p.exists() and (not p.is_dir() or any(p.iterdir())):
        raise ArtifactError(
            f"run directory {p} exists already",
            "choose another --out, or pass --resume to continue that run",
        )
    p.mkdir(parents=True, exist_ok=True)
    return p


def require_run_dir(
    path: Union[str, Path], fix: str = "pass a directory made by `dogzilla-gait train`"
) -> Path:
    """The run directory ``path``, checked to exist (the one check every reader uses).

    Raises:
        ArtifactError: ``path`` is not a directory; ``fix`` says what to pass instead.
    """
    p = Path(path)
    if not p.is_dir():
        raise ArtifactError(f"run directory {p} does not exist", fix)
    return p


def require_resumable(
    path: Union[str, Path], names: Sequence[str], fix: str = "pass a run directory made by `train`"
) -> Path:
    """The directory ``path`` of a run to resume, checked to hold the files ``names``.

    Raises:
        ArtifactError: the first missing file, named; ``fix`` says what to pass instead.
    """
    p = Path(path)
    for name in names:
        if not (p / name).exists():
            raise ArtifactError(f"{p} has no {name}: nothing to resume", fix)
    return p


def default_run_dir(prefix: str) -> Path:
    """``runs/<prefix>-<YYYYmmdd-HHMMSS>`` (relative to the working directory)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{prefix}-{stamp}"


def run_record(command: str, seed: int, **extra: Any) -> Dict[str, Any]:
    """The provenance document of a new run (written as ``run.json``)."""
    doc: Dict[str, Any] = {
        "schema_version": 1,
        "kind": RUN_KIND,
        "command": command,
        "argv": list(sys.argv),
        "cwd": os.getcwd(),
        "git": git_revision(),
        "seed": int(seed),
        "started": now_iso(),
        "machine": machine(),
        "versions": versions(),
        "model_hash": _model_hash(),
    }
    doc.update(extra)
    return doc


def calibration_record(config: Any) -> Dict[str, Any]:
    """``model_hash`` and ``calibration`` of a run record: the model its ``env.calibration``
    (a calibration file, or none) builds, so a gait tuned on it names that robot."""
    from dogzilla_gait.policies.gait_file import model_hash

    calibration = config.env_kwargs().get("calibration")
    return {"model_hash": model_hash(calibration=calibration), "calibration": calibration}


def _model_hash() -> str:
    """Hash of the robot model this run trains on (what its gaits are tuned on)."""
    from dogzilla_gait.policies.gait_file import model_hash

    return model_hash()


def write_run_json(run_dir: Union[str, Path], doc: Dict[str, Any]) -> Path:
    """(Re)write ``run.json`` atomically."""
    return write_json_atomic(Path(run_dir) / "run.json", doc, overwrite=True)


def read_json(path: Union[str, Path], what: str) -> Dict[str, Any]:
    """Read a JSON object; missing or corrupt raises ArtifactError naming ``what``."""
    return read_json_object(
        Path(path), what, ArtifactError, "check the run directory", "the run directory is damaged"
    )


def start_run(config: TrainConfig, run_dir: Path, command: str) -> Dict[str, Any]:
    """Write config.yaml and run.json of a new training run; return the record."""
    from dogzilla_gait.train.run_dir import RunDir

    return RunDir.create(run_dir, config, command, progress={}).record


def resume_record(run_dir: Path, command: str) -> Dict[str, Any]:
    """The record of a training run to resume, with this resumption (and the step count it
    resumes from) noted."""
    from dogzilla_gait.train.policy import CONFIG_FILE, MODEL_FILE, RUN_FILE
    from dogzilla_gait.train.run_dir import RunDir

    run = RunDir.reopen(run_dir, command, (CONFIG_FILE, RUN_FILE, MODEL_FILE))
    run.record["resumed"][-1]["from_timesteps"] = run.record.get("progress", {}).get("timesteps")
    return run.record
