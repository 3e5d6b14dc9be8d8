"""One run directory: its resolved config, its record (``run.json``), resume and stop.

``train``, ``search``, ``pareto`` and ``tune`` each make one: :meth:`RunDir.create` refuses
a folder that holds files and writes ``config.yaml`` and ``run.json`` first;
:meth:`RunDir.reopen` checks the files a resumed run needs and notes the resumption in
its record. The run's :class:`~dogzilla_gait.train.stop.StopFlag` is what Ctrl-C sets
inside :meth:`RunDir.stopping`: the job stops at its next env step or trial, and its
record says how it ended (:meth:`RunDir.finish`).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterator, Sequence, Union

from dogzilla_gait.config import to_plain
from dogzilla_gait.provenance import git_revision
from dogzilla_gait.train.artifacts import (
    calibration_record,
    new_run_dir,
    read_json,
    require_resumable,
    run_record,
    write_run_json,
    write_yaml_atomic,
)
from dogzilla_gait.train.policy import CONFIG_FILE, RUN_FILE
from dogzilla_gait.train.stop import StopFlag, stop_on_sigint


@dataclass
class RunDir:
    """A run directory and its record.

    Attributes:
        path: the directory.
        record: the ``run.json`` document (written by :meth:`save` and :meth:`finish`).
        stop: set to stop the run at its next env step or trial.
    """

    path: Path
    record: Dict[str, Any]
    stop: StopFlag = field(default_factory=StopFlag)

    @classmethod
    def create(
        cls,
        path: Union[str, Path],
        config: Any,
        command: str,
        calibration: bool = True,
        **extra: Any,
    ) -> RunDir:
        """A new run directory holding ``config.yaml`` (``config`` resolved) and ``run.json``.

        Args:
            path: the directory to make (an empty one may exist).
            config: the run's frozen config dataclass, with a ``seed``.
            command: the command line, for the record.
            calibration: record the model hash of the config's ``env.calibration`` (the
                config has an env).
            **extra: more fields of the record (e.g. ``storage``).

        Raises:
            ArtifactError: the directory holds files already.
        """
        run_path = new_run_dir(path)
        write_yaml_atomic(run_path / CONFIG_FILE, to_plain(config))
        if calibration:
            extra.update(calibration_record(config))
        run = cls(run_path, run_record(command, config.seed, status="starting", **extra))
        run.save()
        return run

    @classmethod
    def reopen(
        cls,
        path: Union[str, Path],
        command: str,
        needs: Sequence[str] = (CONFIG_FILE,),
        fix: str = "pass a run directory made by `train`",
        **note: Any,
    ) -> RunDir:
        """The run directory ``path`` to resume, its record noting this resumption.

        Args:
            path: the run directory.
            command: the command line of the resumption.
            needs: the files it must hold (``run.json`` is read in any case).
            fix: what to pass instead, when a file is missing.
            **note: more fields of the resumption's entry in ``record["resumed"]``.

        Raises:
            ArtifactError: a file of ``needs`` is missing, or ``run.json`` is missing or
                damaged.
        """
        run_path = require_resumable(path, needs, fix)
        record = read_json(run_path / RUN_FILE, "run record")
        entry = {"command": command, "git": git_revision(), **note}
        record.setdefault("resumed", []).append(entry)
        return cls(run_path, record)

    @property
    def config_path(self) -> Path:
        """The run's resolved config, ``config.yaml``."""
        return self.path / CONFIG_FILE

    def load_config(self, schema: Any, overrides: Sequence[str] = ()) -> Any:
        """The run's config as ``schema`` (a train or study config class), ``overrides``
        applied (``KEY=VALUE``)."""
        from dogzilla_gait.train import config as train_config

        return train_config.load(schema, self.config_path, list(overrides))

    def write_config(self, config: Any) -> Path:
        """Rewrite ``config.yaml`` with ``config`` (a resumed run told to go on longer)."""
        return write_yaml_atomic(self.config_path, to_plain(config))

    def save(self) -> Path:
        """(Re)write ``run.json`` atomically."""
        return write_run_json(self.path, self.record)

    def finish(self, status: str, **fields: Any) -> Path:
        """Record how the run ended (``finished``, ``interrupted``, ...) and ``fields``."""
        self.record["status"] = status
        self.record.update(fields)
        return self.save()

    @contextlib.contextmanager
    def stopping(self, what: str) -> Iterator[StopFlag]:
        """While inside, the first Ctrl-C sets :attr:`stop` (``what`` says what happens
        next); the second aborts at once."""
        with stop_on_sigint(self.stop, what):
            yield self.stop
