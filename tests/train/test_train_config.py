"""Train and search configs: frozen, validated, errors that name the key and the file."""

from __future__ import annotations

import dataclasses

import pytest
import torch.nn as nn

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.train import config, study_config
from tests.train.conftest import REPO, cli, write_yaml


def test_shipped_configs_load():
    for name in ("quickstart", "ppo"):
        cfg = config.load(config.TrainConfig, REPO / "configs" / f"{name}.yaml")
        assert cfg.env.target_speed_range_mps is not None  # one policy for every speed
        assert cfg.eval.target_speeds_mps == (0.05, 0.10, 0.15, 0.20)
    search = config.load(study_config.SearchConfig, REPO / "configs" / "search.yaml")
    assert search.search.sampler == "cmaes"
    fast = config.load(study_config.SearchConfig, REPO / "configs" / "fast.yaml")
    assert fast.env.phase_order == "trot" and "period_s" in fast.env.action_fields
    assert fast.eval.target_speeds_mps == (0.05, 0.10, 0.15, 0.20, 0.25, 0.30)


def test_config_is_frozen():
    cfg = config.TrainConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.ppo.n_steps = 3  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.env.max_cycles = 3  # type: ignore[misc]


def test_unknown_ppo_key_names_key_file_and_allowed(tmp_path):
    path = write_yaml(tmp_path / "bad.yaml", {"ppo": {"n_stepz": 64}})
    with pytest.raises(ConfigError) as err:
        config.load(config.TrainConfig, path)
    assert "n_stepz" in err.value.cause and str(path) in err.value.cause
    assert "n_steps" in err.value.fix and "batch_size" in err.value.fix


def test_unknown_env_key_lists_the_env_arguments(tmp_path):
    path = write_yaml(tmp_path / "bad.yaml", {"env": {"target_speed": 0.1}})
    with pytest.raises(ConfigError) as err:
        config.load(config.TrainConfig, path)
    assert "env.target_speed" in err.value.cause or "'target_speed'" in err.value.cause
    assert "target_speed_mps" in err.value.fix and "velocity_weight" in err.value.fix


def test_ill_typed_value_names_key(tmp_path):
    path = write_yaml(tmp_path / "bad.yaml", {"ppo": {"n_steps": "many"}})
    with pytest.raises(ConfigError, match=r"ppo\.n_steps = 'many' is not an integer"):
        config.load(config.TrainConfig, path)
    with pytest.raises(ConfigError, match="activation_fn"):
        config.load(config.TrainConfig, None, ["ppo.policy_kwargs.activation_fn=swish"])


def test_unknown_key_inside_normalize_mapping_is_named():
    with pytest.raises(ConfigError, match="norm_obz"):
        config.load(config.TrainConfig, None, ["ppo.normalize={norm_obz: true}"])


def test_env_values_checked_by_the_env():
    with pytest.raises(ConfigError, match="action_fields"):
        config.load(config.TrainConfig, None, ["env.action_fields=[xs_mm, knee]"])


def test_batch_size_must_fit_the_rollout():
    with pytest.raises(ConfigError, match="batch_size"):
        config.load(
            config.TrainConfig, None, ["ppo.n_steps=16", "ppo.n_envs=2", "ppo.batch_size=64"]
        )


def test_schedules_zoo_notation():
    assert config.schedule(3e-4) == pytest.approx(3e-4)
    lin = config.schedule("lin_3e-4")
    assert lin(1.0) == pytest.approx(3e-4) and lin(0.5) == pytest.approx(1.5e-4)
    with pytest.raises(ConfigError, match="learning_rate"):
        config.load(config.TrainConfig, None, ["ppo.learning_rate=exp_3"])


def test_policy_kwargs_to_sb3():
    kwargs = config.PolicyKwargs(
        net_arch={"pi": (32,), "vf": (64, 64)}, activation_fn="relu"
    ).to_sb3()
    assert kwargs["net_arch"] == {"pi": [32], "vf": [64, 64]}
    assert kwargs["activation_fn"] is nn.ReLU
    with pytest.raises(ConfigError, match="net_arch"):
        config.load(config.TrainConfig, None, ["ppo.policy_kwargs.net_arch=[64, -1]"])


def test_normalize_true_means_defaults():
    assert config.PPOConfig(normalize=True).normalize_config == config.NormalizeConfig()
    assert config.PPOConfig(normalize=False).normalize_config is None


def test_search_ranges_checked():
    with pytest.raises(ConfigError, match="knee"):
        config.load(study_config.SearchConfig, None, ["search.ranges={knee: [0, 1]}"])
    with pytest.raises(ConfigError, match="beta"):  # below 0.5
        config.load(study_config.SearchConfig, None, ["search.ranges={beta: [0.2, 0.9]}"])
    cfg = config.load(study_config.SearchConfig, None, ["search.ranges={period_s: [0.5, 1.0]}"])
    assert cfg.search.space(("xs_mm",)) == {"period_s": (0.5, 1.0)}
    assert study_config.SearchConfig().search.space(("xs_mm", "beta")) == {
        "xs_mm": (-35.0, 5.0),
        "beta": (0.5, 0.9),
    }


def test_cli_bad_key_fails_fast_without_traceback(tmp_path):
    path = write_yaml(tmp_path / "bad.yaml", {"ppo": {"n_stepz": 64}})
    out = tmp_path / "run"
    proc = cli("train", "--config", str(path), "--out", str(out), check=False, timeout=60)
    assert proc.returncode == 2
    assert "n_stepz" in proc.stderr and str(path) in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()  # nothing was created for a config that does not load
    proc = cli("search", "--config", str(path), "--out", str(out), check=False, timeout=60)
    assert proc.returncode == 2 and "ppo" in proc.stderr and "Traceback" not in proc.stderr
