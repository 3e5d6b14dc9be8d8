"""Exported policies: the PPO actor as plain arrays, and its forward pass in numpy.

The robot has no torch and never unpickles, so ``dogzilla-gait export RUN_DIR --policy
policy.npz`` writes the actor (hidden layers, action layer, activation) and the
VecNormalize observation statistics as plain numeric arrays in an ``.npz`` that loads with
``numpy.load(..., allow_pickle=False)``; this module reads and checks it, and
:mod:`~dogzilla_gait.policies.actor_net` computes what SB3's
``model.predict(vecnormalize.normalize_obs(obs), deterministic=True)`` computes.

File schema (version 1), one array per entry::

    metadata          0-d unicode array: a JSON object (below)
    obs_mean, obs_var (n_obs,) float64   VecNormalize's running mean and variance
                                         (only when normalization.enabled)
    hidden_I_weight   (h_I, h_{I-1}) float32, I = 0 .. hidden_layers-1 (h_{-1} = n_obs)
    hidden_I_bias     (h_I,) float32
    action_weight     (n_act, h_last) float32   the action net: the Gaussian's mean
    action_bias       (n_act,) float32
    action_low, action_high  (n_act,) float32  the action box predict() clips to

    metadata = {
      "kind": "dogzilla-gait/policy", "schema_version": 1,
      "env_id": "DogzillaGait-v1",
      "model_hash": "3f2a...",         # the MuJoCo model it was trained on (or null)
      "control_period_s": 0.02,        # how often a joint target is sent, s
      "acts_every": "gait_cycle",      # or "control_tick": when the policy is asked
      "observation": {"fields": [{"name": "target_speed_mps", "unit": "m/s",
                                  "scale": 0.2, "privileged": false}, ...]},
      "action": {"map": "linear", "fields": [{"name": "xs_mm", "low": -35.0, "high": 5.0}, ...]},
      "network": {"hidden_layers": 2, "activation": "tanh"},
      "normalization": {"enabled": true, "epsilon": 1e-08, "clip_obs": 10.0},
      "base_params": {...},            # optional: the gait values the action does not set
      "source": {...}                  # optional: run directory, model, versions
    }

Observation entry i is the physical reading divided by ``fields[i].scale`` (the env's own
scaling, before VecNormalize); ``privileged`` marks a simulator-only value the robot cannot
read. An action component a in [-1, 1] means ``low + (a + 1) / 2 · (high - low)`` of its
field (:func:`~dogzilla_gait.policies.actor_net.action_to_values`).
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path
from typing import Any, Dict, List, Mapping, Tuple, Union, cast

import numpy as np

from dogzilla_gait.atomic import atomic_path
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.policies.actor_net import (
    ACTIVATIONS,
    ACTS_EVERY,
    KIND,
    METADATA_KEY,
    SCHEMA_VERSION,
    ActorPolicy,
)

_REEXPORT = "re-export it: dogzilla-gait export RUN_DIR --policy FILE.npz"


# ---------------------------------------------------------------------- validation
def _fail(where: str, cause: str) -> ArtifactError:
    return ArtifactError(f"{where}: {cause}", _REEXPORT)


def _mapping(doc: Any, key: str, where: str) -> Dict[str, Any]:
    value = doc.get(key) if isinstance(doc, dict) else None
    if not isinstance(value, dict):
        raise _fail(where, f"metadata {key!r} must be an object")
    return value


def _real(value: Any, what: str, where: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(where, f"{what} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise _fail(where, f"{what} must be > 0, got {value!r}")
    return float(value)


def _field_list(section: Dict[str, Any], keys: Tuple[str, ...], what: str, where: str) -> List[Any]:
    entries = section.get("fields")
    if not isinstance(entries, list) or not entries:
        raise _fail(where, f"metadata {what}.fields must be a non-empty list")
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            raise _fail(where, f"metadata {what}.fields[{i}] needs a name")
        missing = [k for k in keys if k not in entry]
        if missing:
            raise _fail(where, f"{what} field {entry['name']!r} has no {missing[0]!r}")
    return entries


def check_metadata(doc: Any, where: str = "policy file") -> Dict[str, Any]:
    """Validate the metadata object of a policy file; return it.

    Raises:
        ArtifactError: wrong kind or schema version, a missing or ill-typed entry.
    """
    if not isinstance(doc, dict):
        raise _fail(where, "metadata is not a JSON object")
    if doc.get("kind") != KIND:
        raise ArtifactError(
            f"{where}: kind {doc.get('kind')!r} is not a policy file (expected {KIND!r})",
            "pass a file written by `dogzilla-gait export RUN_DIR --policy FILE.npz`",
        )
    version = doc.get("schema_version")
    if version != SCHEMA_VERSION:
        raise ArtifactError(
            f"{where}: schema_version {version!r} is not supported (expected {SCHEMA_VERSION})",
            "re-export the policy with this version of dogzilla-gait",
        )
    if not isinstance(doc.get("env_id"), str):
        raise _fail(where, "metadata env_id must be a string")
    if doc.get("model_hash") is not None and not isinstance(doc.get("model_hash"), str):
        raise _fail(where, "metadata model_hash must be a string or null")
    period = _real(doc.get("control_period_s"), "control_period_s", where, positive=True)
    if period > 1.0:
        raise _fail(where, f"control_period_s = {period} s is above 1 s")
    if doc.get("acts_every") not in ACTS_EVERY:
        raise _fail(where, f"acts_every {doc.get('acts_every')!r} is not one of {ACTS_EVERY}")
    observation = _mapping(doc, "observation", where)
    for entry in _field_list(observation, ("unit", "scale", "privileged"), "observation", where):
        _real(entry["scale"], f"scale of {entry['name']}", where, positive=True)
    action = _mapping(doc, "action", where)
    if action.get("map") != "linear":
        raise _fail(where, f"action map {action.get('map')!r} is unknown (expected 'linear')")
    for entry in _field_list(action, ("low", "high"), "action", where):
        low = _real(entry["low"], f"low of {entry['name']}", where)
        high = _real(entry["high"], f"high of {entry['name']}", where)
        if not low < high:
            raise _fail(where, f"action field {entry['name']!r} has low {low} >= high {high}")
    network = _mapping(doc, "network", where)
    layers = network.get("hidden_layers")
    if isinstance(layers, bool) or not isinstance(layers, int) or layers < 0:
        raise _fail(where, f"network.hidden_layers must be an integer >= 0, got {layers!r}")
    if network.get("activation") not in ACTIVATIONS:
        raise _fail(where, f"activation {network.get('activation')!r} is not one of {ACTIVATIONS}")
    norm = _mapping(doc, "normalization", where)
    if not isinstance(norm.get("enabled"), bool):
        raise _fail(where, "normalization.enabled must be true or false")
    if norm["enabled"]:
        _real(norm.get("epsilon"), "normalization.epsilon", where, positive=True)
        _real(norm.get("clip_obs"), "normalization.clip_obs", where, positive=True)
    return doc


def _array(arrays: Mapping[str, np.ndarray], name: str, shape: Tuple[int, ...], where: str):
    if name not in arrays:
        raise _fail(where, f"array {name!r} is missing")
    value = np.asarray(arrays[name])
    if value.dtype.kind != "f":
        raise _fail(where, f"array {name!r} has dtype {value.dtype}, expected floating point")
    if value.shape != shape:
        raise _fail(where, f"array {name!r} has shape {value.shape}, expected {shape}")
    if not np.isfinite(value).all():
        raise _fail(where, f"array {name!r} holds NaN or inf")
    return value


def policy_from_arrays(arrays: Mapping[str, np.ndarray], where: str = "policy file") -> ActorPolicy:
    """Validate the arrays of a policy file and build the :class:`ActorPolicy`.

    Raises:
        ArtifactError: wrong schema, a missing, unknown, ill-shaped or non-finite array.
    """
    if METADATA_KEY not in arrays:
        raise ArtifactError(
            f"{where} has no {METADATA_KEY!r} entry: not a policy file",
            "pass a file written by `dogzilla-gait export RUN_DIR --policy FILE.npz`",
        )
    raw = np.asarray(arrays[METADATA_KEY])
    if raw.dtype.kind != "U" or raw.shape != ():
        raise _fail(where, "metadata must be one JSON string")
    try:
        doc = json.loads(str(raw))
    except ValueError as exc:
        raise _fail(where, f"metadata is not valid JSON ({exc})") from None
    meta = check_metadata(doc, where)
    n_obs = len(meta["observation"]["fields"])
    n_act = len(meta["action"]["fields"])
    n_hidden = int(meta["network"]["hidden_layers"])
    expected = {METADATA_KEY, "action_weight", "action_bias", "action_low", "action_high"}
    expected |= {f"hidden_{i}_{part}" for i in range(n_hidden) for part in ("weight", "bias")}
    if meta["normalization"]["enabled"]:
        expected |= {"obs_mean", "obs_var"}
    unknown = sorted(set(arrays) - expected)
    if unknown:
        raise _fail(where, f"unexpected array {unknown[0]!r}")
    hidden = []
    width = n_obs
    for i in range(n_hidden):
        name = f"hidden_{i}_weight"
        if name not in arrays:
            raise _fail(where, f"array {name!r} is missing")
        shape = np.shape(arrays[name])
        out = shape[0] if len(shape) == 2 and shape[0] >= 1 else 0
        if not out:
            raise _fail(where, f"array {name!r} has shape {shape}, expected (units, {width})")
        weight = _array(arrays, name, (out, width), where)
        hidden.append((weight, _array(arrays, f"hidden_{i}_bias", (out,), where)))
        width = out
    mean = var = None
    if meta["normalization"]["enabled"]:
        mean = _array(arrays, "obs_mean", (n_obs,), where)
        var = _array(arrays, "obs_var", (n_obs,), where)
        if (var < 0).any():
            raise _fail(where, "array 'obs_var' holds a negative variance")
    low = _array(arrays, "action_low", (n_act,), where)
    high = _array(arrays, "action_high", (n_act,), where)
    if not (low < high).all():
        raise _fail(where, "action_low must lie below action_high")
    return ActorPolicy(
        hidden=tuple(hidden),
        action_weight=_array(arrays, "action_weight", (n_act, width), where),
        action_bias=_array(arrays, "action_bias", (n_act,), where),
        action_low=low,
        action_high=high,
        obs_mean=mean,
        obs_var=var,
        metadata=meta,
    )


# ---------------------------------------------------------------------- files
def load_policy(path: Union[str, Path]) -> ActorPolicy:
    """Read and validate a policy file (``numpy.load`` with ``allow_pickle=False``).

    Raises:
        ArtifactError: missing, not an npz, pickled content, or not a valid policy.
    """
    p = Path(path)
    try:
        npz = np.load(p, allow_pickle=False)
    except OSError as exc:
        raise ArtifactError(
            f"cannot read policy file {p}: {exc.strerror or exc}",
            "check the path; write one with `dogzilla-gait export RUN_DIR --policy FILE.npz`",
        ) from None
    except (ValueError, EOFError, zipfile.BadZipFile) as exc:  # pickle refused, or damage
        raise ArtifactError(f"{p} is not an .npz of plain arrays ({exc})", _REEXPORT) from None
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise ArtifactError(f"{p} is a single array, not an .npz archive", _REEXPORT)
    try:
        arrays = {name: npz[name] for name in npz.files}
    except (ValueError, EOFError, OSError, zipfile.BadZipFile) as exc:  # object arrays, CRC
        raise ArtifactError(f"{p} holds pickled objects or is damaged ({exc})", _REEXPORT) from None
    finally:
        npz.close()
    if not arrays:
        raise ArtifactError(f"{p} is not a policy file (no arrays)", _REEXPORT)
    return policy_from_arrays(arrays, where=str(p))


def save_policy(path: Union[str, Path], policy: ActorPolicy, overwrite: bool = False) -> Path:
    """Write a policy file atomically (validated first; refuses to replace unless asked).

    Raises:
        ArtifactError: the file exists and ``overwrite`` is False, or the policy is invalid.
    """
    p = Path(path)
    if p.exists() and not overwrite:
        raise ArtifactError(f"{p} exists already", "choose another path or pass --force")
    arrays = policy.to_arrays()
    policy_from_arrays(arrays, where="the policy to write")  # what we write must load
    with atomic_path(p) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **cast(Dict[str, Any], arrays))
    return p


def check_model_hash(policy: ActorPolicy, current: str, allow_mismatch: bool = False) -> None:
    """Refuse a policy trained on another robot model than ``current`` (this install's hash).

    A policy without a hash is let through: it makes no claim to check.

    Raises:
        ArtifactError: the hashes differ and ``allow_mismatch`` is False.
    """
    trained = policy.model_hash
    if trained is None or trained == current or allow_mismatch:
        return
    raise ArtifactError(
        f"the policy was trained on robot model {trained}, this install has {current}",
        "retrain and re-export on this model, or install the version it was trained with",
    )
