"""No command leaves a half-made output folder when it fails before its work.

A folder left behind by a failed start (config.yaml and run.json, no results) makes the
retry fail with "exists already". Each command that writes a run or report folder is
made to fail in its set-up here, and the folder must not be there afterwards.
"""

from __future__ import annotations

import socket

import pytest

from dogzilla_gait.atomic import undone_on_error
from dogzilla_gait.errors import ConfigError
from tests.train.conftest import REPO, TINY_TRAIN, cli, write_yaml

THESIS_GAIT = REPO / "configs" / "gaits" / "thesis.json"


def closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    return f"postgresql://postgres@127.0.0.1:{port}/gaits"


def failed(*args: str) -> str:
    """Run a command that must fail cleanly; its stderr."""
    proc = cli(*args, check=False)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    return proc.stderr


def test_undone_on_error_removes_what_the_block_made(tmp_path):
    target = tmp_path / "a" / "b" / "run"
    with pytest.raises(ConfigError):
        with undone_on_error(target):
            target.mkdir(parents=True)
            (target / "config.yaml").write_text("x")
            (target / "tb").mkdir()
            raise ConfigError("the storage refused", "")
    assert list(tmp_path.iterdir()) == []  # and the parents it made


def test_undone_on_error_keeps_what_was_there(tmp_path):
    (tmp_path / "mine.txt").write_text("keep")
    with pytest.raises(KeyboardInterrupt):
        with undone_on_error(tmp_path):
            (tmp_path / "run.json").write_text("{}")
            raise KeyboardInterrupt
    assert [p.name for p in tmp_path.iterdir()] == ["mine.txt"]
    with undone_on_error(tmp_path / "ok"):
        (tmp_path / "ok").mkdir()
    assert (tmp_path / "ok").is_dir()  # no error: nothing undone


def test_train_that_fails_on_its_config_leaves_no_folder(tmp_path):
    out = tmp_path / "run"
    stderr = failed(
        "train", "--config", "configs/quickstart.yaml", "--out", str(out),
        "--set", "env.target_speed_range_mps=[0.3, 0.1]",
    )  # fmt: skip
    assert "reversed" in stderr and not out.exists()


def test_train_that_fails_building_its_model_leaves_no_folder(tmp_path, monkeypatch):
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train import ppo

    def build(self, resume):
        raise ConfigError("the model cannot be built here", "")

    monkeypatch.setattr(ppo.Trainer, "build", build)
    config = train_config.load(
        train_config.TrainConfig, write_yaml(tmp_path / "tiny.yaml", TINY_TRAIN)
    )
    out = tmp_path / "runs" / "tiny"
    with pytest.raises(ConfigError, match="cannot be built"):
        ppo.train(config, out, "dogzilla-gait train", progress=False)
    assert not (tmp_path / "runs").exists()


def test_tune_whose_storage_refuses_it_leaves_no_folder(tmp_path):
    out = tmp_path / "tune"
    stderr = failed(
        "tune", "--config", "configs/tune.yaml", "--out", str(out), "--storage", closed_port_url()
    )
    assert "nothing accepts connections" in stderr and not out.exists()


@pytest.mark.parametrize(
    "flag, message",
    [("--search-config", "search config"), ("--ppo-config", "PPO config"), ("--baseline", "")],
)
def test_bench_optimizers_with_a_missing_input_leaves_no_folder(tmp_path, flag, message):
    out = tmp_path / "bench"
    stderr = failed("bench", "optimizers", "--out", str(out), flag, str(tmp_path / "missing.file"))
    assert message in stderr and "missing.file" in stderr and not out.exists()


def test_evaluate_with_a_bad_gait_file_makes_no_report_folder(tmp_path):
    report = tmp_path / "reports" / "r1"
    stderr = failed("evaluate", "--gait", str(tmp_path / "none.json"), "--report", str(report))
    assert "none.json" in stderr and not (tmp_path / "reports").exists()


def test_evaluate_of_a_damaged_run_makes_no_report_folder(tmp_path):
    (tmp_path / "config.yaml").write_text("ppo: {n_timesteps: -1}\n")
    (tmp_path / "run.json").write_text("{}")
    failed("evaluate", str(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.yaml", "run.json"]


def test_analyze_with_a_bad_gait_file_leaves_no_folder(tmp_path):
    out = tmp_path / "figs"
    stderr = failed("analyze", "--out", str(out), "--gait", str(tmp_path / "none.json"))
    assert "none.json" in stderr and not out.exists()
    failed("analyze", "--out", str(out), "--samples", "0")
    assert not out.exists()


def test_pareto_whose_storage_or_reference_refuses_it_leaves_no_folder(tmp_path):
    out = tmp_path / "fronts" / "p1"
    args = ("pareto", "--config", "configs/pareto.yaml", "--out", str(out))
    stderr = failed(*args, "--storage", closed_port_url())
    assert "nothing accepts connections" in stderr and not (tmp_path / "fronts").exists()
    stderr = failed(*args, "--reference", str(tmp_path / "missing.json"))
    assert "missing.json" in stderr and not (tmp_path / "fronts").exists()
