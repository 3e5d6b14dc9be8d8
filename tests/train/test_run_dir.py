"""``RunDir``: a new run directory, a resumed one (as today's runs write them), and stop."""

from __future__ import annotations

import json
import os
import signal
from dataclasses import dataclass
from typing import Any, Dict

import pytest
import yaml

from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.train.run_dir import RunDir


@dataclass(frozen=True)
class _Config:
    seed: int = 7
    trials: int = 3

    def env_kwargs(self) -> Dict[str, Any]:
        return {"calibration": None}


def test_create_writes_the_config_and_the_record_and_refuses_a_full_folder(tmp_path):
    out = tmp_path / "run"
    run = RunDir.create(out, _Config(), "dogzilla-gait search --out run", storage="sqlite:///x")
    assert yaml.safe_load((out / "config.yaml").read_text()) == {"seed": 7, "trials": 3}
    record = json.loads((out / "run.json").read_text())
    assert record == run.record
    assert record["seed"] == 7 and record["status"] == "starting"
    assert record["command"] == "dogzilla-gait search --out run"
    assert record["storage"] == "sqlite:///x" and record["calibration"] is None
    with pytest.raises(ArtifactError, match="exists already"):
        RunDir.create(out, _Config(seed=8), "again")
    assert json.loads((out / "run.json").read_text())["seed"] == 7  # untouched


def test_a_config_without_an_env_records_no_calibration(tmp_path):
    run = RunDir.create(tmp_path / "tune", _Config(), "tune", calibration=False, study="t")
    assert "calibration" not in run.record and run.record["study"] == "t"


def test_a_run_directory_of_today_reopens_and_notes_its_resumption(tmp_path):
    # written as `train` writes it: the resolved config and a record with its progress
    (tmp_path / "config.yaml").write_text("seed: 3\ntrials: 5\n")
    old = {"schema_version": 1, "seed": 3, "status": "interrupted", "progress": {"sim_s": 12.5}}
    (tmp_path / "run.json").write_text(json.dumps(old))
    run = RunDir.reopen(tmp_path, "dogzilla-gait search --resume", step=256)
    assert run.path == tmp_path
    assert {k: run.record[k] for k in old} == old
    assert len(run.record["resumed"]) == 1
    assert run.record["resumed"][0]["command"] == "dogzilla-gait search --resume"
    assert run.record["resumed"][0]["step"] == 256
    run.finish("finished", progress={"sim_s": 20.0})
    saved = json.loads((tmp_path / "run.json").read_text())
    assert saved["status"] == "finished" and saved["progress"] == {"sim_s": 20.0}
    assert saved["resumed"][0]["command"] == "dogzilla-gait search --resume"
    again = RunDir.reopen(tmp_path, "third")
    assert [r["command"] for r in again.record["resumed"]] == [
        "dogzilla-gait search --resume",
        "third",
    ]


def test_reopen_names_the_missing_file_and_the_fix(tmp_path):
    (tmp_path / "run.json").write_text("{}")
    with pytest.raises(ArtifactError) as caught:
        RunDir.reopen(tmp_path, "x", fix="pass a directory made by `search`")
    assert caught.value.cause == f"{tmp_path} has no config.yaml: nothing to resume"
    assert caught.value.fix == "pass a directory made by `search`"
    with pytest.raises(ArtifactError, match="model.zip"):
        RunDir.reopen(tmp_path, "x", needs=("run.json", "model.zip"))


def test_ctrl_c_inside_stopping_sets_the_flag_and_the_handler_goes_after(tmp_path, capsys):
    run = RunDir.create(tmp_path / "run", _Config(), "train")
    before = signal.getsignal(signal.SIGINT)
    with run.stopping("stopping after this trial") as stop:
        assert stop is run.stop and not stop.requested
        os.kill(os.getpid(), signal.SIGINT)
    assert run.stop.requested
    assert "stopping after this trial" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is before
