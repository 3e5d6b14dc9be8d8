"""The numpy actor without torch: hand-computed networks, the file schema, refusals, Python 3.8.

The torch comparison on a trained run lives in tests/train/test_policy_export.py; here every
expected number is worked out by hand from the formulas (VecNormalize's
clip((x - mean) / sqrt(var + eps), ±clip), then tanh/relu/elu/leaky-ReLU layers).
"""

from __future__ import annotations

import ast
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dogzilla_gait.errors import ArtifactError, DogzillaError, SafetyError
from dogzilla_gait.policies import actor as actor_module
from dogzilla_gait.policies.actor import (
    check_model_hash,
    load_policy,
    policy_from_arrays,
    save_policy,
)
from dogzilla_gait.policies.actor_net import ActorPolicy, NotFiniteError, action_to_values

ACTOR_PY = Path(actor_module.__file__)
EPS = 1e-8


def _metadata(activation: str = "tanh", hidden_layers: int = 1, normalized: bool = True) -> dict:
    return {
        "kind": "dogzilla-gait/policy",
        "schema_version": 1,
        "env_id": "DogzillaGait-v1",
        "model_hash": "0123456789abcdef",
        "control_period_s": 0.02,
        "acts_every": "gait_cycle",
        "observation": {
            "fields": [
                {"name": "roll_rad", "unit": "rad", "scale": 0.5, "privileged": False},
                {"name": "pitch_rad", "unit": "rad", "scale": 0.5, "privileged": False},
            ]
        },
        "action": {
            "map": "linear",
            "fields": [
                {"name": "xs_mm", "low": -35.0, "high": 5.0},
                {"name": "beta", "low": 0.5, "high": 0.9},
            ],
        },
        "network": {"hidden_layers": hidden_layers, "activation": activation},
        "normalization": {"enabled": normalized, "epsilon": EPS, "clip_obs": 5.0},
    }


def _f32(*rows) -> np.ndarray:
    return np.array(rows, dtype=np.float32)


def hand_policy(activation: str = "tanh", normalized: bool = True) -> ActorPolicy:
    """obs (2) -> hidden (2) -> action (2): W1 = diag(1, 2), b1 = (0, 0.5),
    Wa = [[1, 1], [2, -1]], ba = (0.1, 0); mean (1, 2), var (4, 0.25), clip 5."""
    return ActorPolicy(
        hidden=((_f32([1, 0], [0, 2]), _f32(0, 0.5)),),
        action_weight=_f32([1, 1], [2, -1]),
        action_bias=_f32(0.1, 0),
        action_low=_f32(-1, -1),
        action_high=_f32(1, 1),
        obs_mean=np.array([1.0, 2.0]) if normalized else None,
        obs_var=np.array([4.0, 0.25]) if normalized else None,
        metadata=_metadata(activation, normalized=normalized),
    )


def _normalized(obs) -> list:
    obs = [float(np.float32(v)) for v in obs]  # the env's observations are float32
    return [
        max(-5.0, min(5.0, (obs[0] - 1.0) / math.sqrt(4.0 + EPS))),
        max(-5.0, min(5.0, (obs[1] - 2.0) / math.sqrt(0.25 + EPS))),
    ]


def _hand_mean(obs, f) -> list:
    n = [float(np.float32(v)) for v in _normalized(obs)]  # SB3 feeds float32
    h = [f(n[0]), f(2.0 * n[1] + 0.5)]
    return [0.1 + h[0] + h[1], 2.0 * h[0] - h[1]]


ACTIVATIONS = {
    "tanh": math.tanh,
    "relu": lambda x: max(x, 0.0),
    "elu": lambda x: x if x > 0 else math.exp(x) - 1.0,
    "leaky_relu": lambda x: x if x >= 0 else 0.01 * x,
}
# Observations that put the pre-activations on both sides of 0 and past clip_obs.
OBSERVATIONS = [(3.0, 2.5), (0.0, 1.0), (-2.0, 1.8), (1.0, 2.0), (400.0, -90.0), (-1e6, 1e6)]


@pytest.mark.parametrize("activation", sorted(ACTIVATIONS))
def test_forward_pass_equals_the_hand_computed_network(activation):
    policy = hand_policy(activation)
    for obs in OBSERVATIONS:
        expected = _hand_mean(obs, ACTIVATIONS[activation])
        np.testing.assert_allclose(policy.mean_action(np.array(obs)), expected, atol=1e-12)
        clipped = [max(-1.0, min(1.0, v)) for v in expected]
        np.testing.assert_allclose(policy.act(np.array(obs)), clipped, atol=1e-12)
    # A batch gives the rows of single calls.
    batch = policy.act(np.array(OBSERVATIONS))
    assert batch.shape == (len(OBSERVATIONS), 2)
    np.testing.assert_allclose(batch[2], policy.act(np.array(OBSERVATIONS[2])), atol=0)


def test_normalisation_is_vecnormalize_s_formula_and_clip():
    policy = hand_policy()
    for obs in OBSERVATIONS:
        np.testing.assert_allclose(
            policy.normalize(np.array(obs)), np.float32(_normalized(obs)), rtol=0, atol=0
        )
    # Without statistics the observation goes in as it is (float32).
    plain = hand_policy(normalized=False)
    assert plain.normalize(np.array([3.0, 2.5])).tolist() == [3.0, 2.5]
    h = [math.tanh(3.0), math.tanh(2.0 * 2.5 + 0.5)]
    expected = [0.1 + h[0] + h[1], 2.0 * h[0] - h[1]]
    np.testing.assert_allclose(plain.mean_action(np.array([3.0, 2.5])), expected, atol=1e-12)


def test_action_values_map_minus_one_to_low_and_one_to_high():
    low, high = np.array([-35.0, 0.5]), np.array([5.0, 0.9])
    np.testing.assert_allclose(action_to_values(np.array([-1.0, 1.0]), low, high), [-35.0, 0.9])
    np.testing.assert_allclose(action_to_values(np.array([0.0, 0.5]), low, high), [-15.0, 0.8])
    np.testing.assert_allclose(action_to_values(np.array([3.0, -7.0]), low, high), [5.0, 0.5])
    values = hand_policy().action_values(np.array([0.0, -1.0]))
    assert values == {"xs_mm": -15.0, "beta": 0.5}


def test_file_is_plain_arrays_and_round_trips(tmp_path):
    path = save_policy(tmp_path / "policy.npz", hand_policy())
    with np.load(path, allow_pickle=False) as npz:
        names = set(npz.files)
        assert all(npz[name].dtype != object for name in names)
        meta = json.loads(str(npz["metadata"]))
        assert npz["hidden_0_weight"].tolist() == [[1.0, 0.0], [0.0, 2.0]]
        assert npz["obs_var"].tolist() == [4.0, 0.25]
    assert names == {
        "metadata",
        "hidden_0_weight",
        "hidden_0_bias",
        "action_weight",
        "action_bias",
        "action_low",
        "action_high",
        "obs_mean",
        "obs_var",
    }
    assert meta["kind"] == "dogzilla-gait/policy" and meta["schema_version"] == 1
    loaded = load_policy(path)
    assert loaded.obs_fields == ["roll_rad", "pitch_rad"]
    assert loaded.action_fields == ["xs_mm", "beta"]
    assert loaded.model_hash == "0123456789abcdef" and loaded.control_period_s == 0.02
    expected = _hand_mean((3.0, 2.5), math.tanh)
    np.testing.assert_allclose(loaded.mean_action(np.array([3.0, 2.5])), expected, atol=1e-12)
    assert [p.name for p in tmp_path.iterdir()] == ["policy.npz"]  # no temporary left


def test_save_refuses_to_overwrite_and_leaves_nothing_when_invalid(tmp_path):
    path = save_policy(tmp_path / "policy.npz", hand_policy())
    before = path.read_bytes()
    with pytest.raises(ArtifactError, match="exists already"):
        save_policy(path, hand_policy("relu"))
    assert path.read_bytes() == before
    bad = hand_policy()
    bad.action_bias[0] = np.nan
    with pytest.raises(ArtifactError, match="action_bias"):
        save_policy(tmp_path / "bad.npz", bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.npz"]


def _write_arrays(path: Path, arrays: dict) -> Path:
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)
    return path


def _one_line(exc: DogzillaError) -> str:
    text = str(exc)
    assert "\n" not in text and exc.fix and exc.fix not in exc.cause
    return text


def _broken(change) -> dict:
    arrays = hand_policy().to_arrays()
    meta = json.loads(str(arrays["metadata"]))
    change(arrays, meta)
    arrays["metadata"] = np.array(json.dumps(meta))
    return arrays


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a, m: m.update(schema_version=2), "schema_version 2 is not supported"),
        (lambda a, m: m.update(kind="dogzilla-gait/gait"), "is not a policy file"),
        (lambda a, m: a.pop("action_weight"), "'action_weight' is missing"),
        (lambda a, m: a.pop("obs_var"), "'obs_var' is missing"),
        (lambda a, m: a.pop("hidden_0_weight"), "'hidden_0_weight' is missing"),
        (lambda a, m: a.update(extra=np.zeros(2)), "unexpected array 'extra'"),
        (lambda a, m: a["hidden_0_weight"].__setitem__((1, 1), np.nan), "holds NaN or inf"),
        (lambda a, m: a["obs_mean"].__setitem__(0, np.inf), "'obs_mean' holds NaN"),
        (lambda a, m: a.update(action_bias=np.zeros(3, np.float32)), "'action_bias' has shape"),
        (lambda a, m: a.update(hidden_0_weight=np.zeros((2, 3))), "'hidden_0_weight' has shape"),
        (lambda a, m: a.update(action_weight=np.zeros((2, 2), int)), "expected floating point"),
        (lambda a, m: a.update(obs_var=np.array([4.0, -1.0])), "negative variance"),
        (lambda a, m: m["network"].update(activation="gelu"), "activation 'gelu'"),
        (lambda a, m: m["network"].update(hidden_layers=2), "'hidden_1_weight' is missing"),
        (lambda a, m: m["action"].update(map="tanh"), "action map 'tanh'"),
        (lambda a, m: m.update(acts_every="sometimes"), "acts_every"),
        (lambda a, m: m.update(control_period_s=0), "control_period_s must be > 0"),
        (lambda a, m: m["action"]["fields"][0].update(low=9.0), "low 9.0 >= high 5.0"),
        (lambda a, m: m["observation"]["fields"].pop(), "'hidden_0_weight' has shape"),
        (lambda a, m: m["normalization"].pop("epsilon"), "normalization.epsilon"),
    ],
)
def test_bad_policy_files_are_refused_with_one_line(tmp_path, change, message):
    path = _write_arrays(tmp_path / "bad.npz", _broken(change))
    with pytest.raises(ArtifactError) as info:
        load_policy(path)
    assert message in _one_line(info.value)


def test_files_that_are_not_policies_are_refused(tmp_path):
    cases = {
        "missing.npz": None,
        "text.npz": b"not an archive at all",
        "array.npy": "npy",
        "pickled.npz": "object",
        "nometa.npz": "nometa",
    }
    for name, content in cases.items():
        path = tmp_path / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        elif content == "npy":
            np.save(path, np.zeros(3))
        elif content == "object":
            arrays = hand_policy().to_arrays()
            arrays["action_low"] = np.array([{"evil": 1}, None], dtype=object)
            _write_arrays(path, arrays)
        elif content == "nometa":
            arrays = hand_policy().to_arrays()
            del arrays["metadata"]
            _write_arrays(path, arrays)
        with pytest.raises(ArtifactError) as info:
            load_policy(path)
        _one_line(info.value)
    # A metadata entry that is not a JSON string.
    arrays = hand_policy().to_arrays()
    arrays["metadata"] = np.zeros(2)
    with pytest.raises(ArtifactError, match="one JSON string"):
        policy_from_arrays(arrays)


def test_model_hash_mismatch_is_refused_unless_allowed():
    policy = hand_policy()
    check_model_hash(policy, "0123456789abcdef")  # the same model: fine
    with pytest.raises(ArtifactError) as info:
        check_model_hash(policy, "fedcba9876543210")
    assert "0123456789abcdef" in _one_line(info.value) and "fedcba9876543210" in str(info.value)
    check_model_hash(policy, "fedcba9876543210", allow_mismatch=True)


@pytest.mark.filterwarnings("ignore:overflow encountered", "ignore:invalid value encountered")
def test_nan_in_or_out_raises_a_safety_error():
    # Finite float32 weights whose products overflow even float64 after eight ReLU layers
    # (5 * 3e38**8 > 1.8e308), and inf - inf is NaN at the output.
    layer = (_f32([3e38, 0], [3e38, 0]), _f32(0, 0))
    overflow = ActorPolicy(
        hidden=(layer,) * 8,
        action_weight=_f32([3e38, -3e38], [0, 0]),
        action_bias=_f32(0, 0),
        action_low=_f32(-1, -1),
        action_high=_f32(1, 1),
        obs_mean=np.array([0.0, 0.0]),
        obs_var=np.array([1.0, 1.0]),
        metadata=_metadata("relu", hidden_layers=8),
    )
    assert np.isfinite(overflow.act(np.array([-5.0, 0.0]))).all()  # relu(-) = 0: fine
    with pytest.raises(NotFiniteError, match="not finite") as info:
        overflow.act(np.array([5.0, 0.0]))
    assert isinstance(info.value, SafetyError)
    _one_line(info.value)
    with pytest.raises(NotFiniteError, match="pitch_rad is nan"):
        hand_policy().act(np.array([0.1, np.nan]))
    with pytest.raises(NotFiniteError, match="roll_rad is inf"):
        hand_policy().act(np.array([[0.1, 0.2], [np.inf, 0.0]]))


def test_wrong_observation_shape_is_refused():
    with pytest.raises(ArtifactError, match="observations of 2 entries"):
        hand_policy().act(np.zeros(3))
    with pytest.raises(ArtifactError, match="observations of 2 entries"):
        hand_policy().act(np.zeros((2, 2, 2)))


def test_actor_module_runs_on_the_robot_s_python():
    """Python 3.8 (vermin), and imports only numpy, the standard library and the robot side."""
    proc = subprocess.run(
        [
            sys.executable,
            str(Path(sys.executable).parent / "vermin"),  # the dev extra's console script
            "-t=3.8-",
            "--violations",
            "--no-tips",
            "--eval-annotations",
            str(ACTOR_PY),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    tree = ast.parse(ACTOR_PY.read_text(encoding="utf-8"))
    assert isinstance(tree.body[1], ast.ImportFrom) and tree.body[1].module == "__future__"
    robot_side = ("dogzilla_gait.policies", "dogzilla_gait.atomic", "dogzilla_gait.errors")
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            modules = [node.module or ""]
        else:
            continue
        for module in modules:
            top = module.split(".")[0]
            assert (
                top in sys.stdlib_module_names or top == "numpy" or module.startswith(robot_side)
            ), module
