"""Exported policies: the PPO actor as plain arrays, and its forward pass in numpy.

The robot has no torch and never unpickles, so ``dogzilla-gait export RUN_DIR --policy
policy.npz`` writes the actor (hidden layers, action layer, activation) and the
VecNormalize observation statistics as plain numeric arrays in an ``.npz`` that loads with
``numpy.load(..., allow_pickle=False)``; this module reads it and computes what SB3's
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
field (:func:`action_to_values`).
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple, Union, cast

import numpy as np

from dogzilla_gait.atomic import atomic_path
from dogzilla_gait.errors import ArtifactError, SafetyError

SCHEMA_VERSION = 1
KIND = "dogzilla-gait/policy"
ACTS_EVERY: Tuple[str, ...] = ("gait_cycle", "control_tick")
# SB3's activation modules with their default parameters (torch.nn.ELU alpha = 1,
# LeakyReLU negative_slope = 0.01); the exporter refuses any other parameter.
ACTIVATIONS: Tuple[str, ...] = ("tanh", "relu", "elu", "leaky_relu")
LEAKY_RELU_SLOPE = 0.01
METADATA_KEY = "metadata"
_REEXPORT = "re-export it: dogzilla-gait export RUN_DIR --policy FILE.npz"


class NotFiniteError(SafetyError):
    """An observation or action of the policy is NaN or inf: nothing derived from it may be sent."""


def action_to_values(action: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Map actions in [-1, 1] linearly onto [low, high] (clipped into the box first).

    The action convention of DogzillaGait-v1 (and of every exported policy's
    ``"map": "linear"``): -1 is ``low``, +1 is ``high``. Vectorised over leading axes.
    """
    # np.minimum/np.maximum is np.clip without its overhead (a closed loop calls this per tick)
    a = np.minimum(np.maximum(np.asarray(action, dtype=float), -1.0), 1.0)
    return low + (a + 1.0) * 0.5 * (high - low)


def _activation(name: str, x: np.ndarray) -> np.ndarray:
    if name == "tanh":
        return np.tanh(x)
    if name == "relu":
        return np.maximum(x, 0.0)
    if name == "elu":
        return np.where(x > 0.0, x, np.expm1(np.minimum(x, 0.0)))
    return np.where(x >= 0.0, x, LEAKY_RELU_SLOPE * x)


@dataclass(frozen=True, eq=False)
class ActorPolicy:
    """An exported actor: an MLP from normalised observation to the action mean.

    Attributes:
        hidden: ``((weight, bias), ...)`` of the hidden layers, weight ``(out, in)``.
        action_weight: weight of the action layer, ``(n_act, h_last)``.
        action_bias: its bias, ``(n_act,)``.
        action_low: the action box's lower bound (what predict clips to), ``(n_act,)``.
        action_high: its upper bound, ``(n_act,)``.
        obs_mean: VecNormalize's running mean (None: the run did not normalise).
        obs_var: VecNormalize's running variance (None with ``obs_mean``).
        metadata: the JSON metadata of the schema (kind, version, layouts, hash, ...).
    """

    hidden: Tuple[Tuple[np.ndarray, np.ndarray], ...]
    action_weight: np.ndarray
    action_bias: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    obs_mean: Optional[np.ndarray]
    obs_var: Optional[np.ndarray]
    metadata: Dict[str, Any]
    _cache: Dict[str, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # float64 copies of the float32 weights, transposed once: the forward pass then
        # evaluates the float32 network exactly (up to float64 rounding), per call cheap.
        cache: Dict[str, Any] = {}
        object.__setattr__(self, "_cache", cache)
        cache["layers"] = [
            (np.ascontiguousarray(w.astype(np.float64).T), b.astype(np.float64))
            for w, b in self.hidden
        ]
        cache["out"] = (
            np.ascontiguousarray(self.action_weight.astype(np.float64).T),
            self.action_bias.astype(np.float64),
        )
        cache["low"] = self.action_low.astype(np.float64)
        cache["high"] = self.action_high.astype(np.float64)
        if self.obs_mean is not None and self.obs_var is not None:
            norm = self.metadata["normalization"]
            # The same expression as VecNormalize._normalize_obs, evaluated once.
            cache["mean"] = self.obs_mean.astype(np.float64)
            cache["std"] = np.sqrt(self.obs_var + float(norm["epsilon"]))
            cache["clip"] = float(norm["clip_obs"])

    # ------------------------------------------------------------------ layouts
    @property
    def obs_fields(self) -> List[str]:
        """Names of the observation entries, in order."""
        return [f["name"] for f in self.metadata["observation"]["fields"]]

    @property
    def action_fields(self) -> List[str]:
        """Names of the action components, in order."""
        return [f["name"] for f in self.metadata["action"]["fields"]]

    @property
    def model_hash(self) -> Optional[str]:
        """Hash of the MuJoCo model the policy was trained on (None if unknown)."""
        return self.metadata.get("model_hash")

    @property
    def control_period_s(self) -> float:
        """How often a joint target is sent, s."""
        return float(self.metadata["control_period_s"])

    # ------------------------------------------------------------------ forward pass
    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the network saw it in training: VecNormalize's scaling.

        ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` as float32, the
        dtype SB3 feeds its network. The raw observation is rounded to float32 first, as
        the env rounds what it returns, so a float64 vector built on the robot is scaled
        exactly like the env's.
        """
        x = np.asarray(obs, dtype=np.float32).astype(np.float64)
        if "std" not in self._cache:
            return x.astype(np.float32)
        scaled = (x - self._cache["mean"]) / self._cache["std"]
        clip = self._cache["clip"]
        # np.minimum/np.maximum is np.clip without its Python overhead (27 us on numpy 1.24).
        return np.minimum(np.maximum(scaled, -clip), clip).astype(np.float32)

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        """The Gaussian's mean, before clipping, for raw observations (n_obs,) or (n, n_obs)."""
        x = np.asarray(obs)
        n_obs = len(self.metadata["observation"]["fields"])
        if x.shape[-1:] != (n_obs,) or x.ndim > 2:
            raise ArtifactError(
                f"the policy takes observations of {n_obs} entries "
                f"({', '.join(self.obs_fields)}), got shape {x.shape}",
                "build the observation the policy's metadata lists, or export a policy for it",
            )
        h = self.normalize(x).astype(np.float64)
        activation = self.metadata["network"]["activation"]
        for w_t, b in self._cache["layers"]:
            h = _activation(activation, h @ w_t + b)
        w_t, b = self._cache["out"]
        return h @ w_t + b

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action for raw observations, as SB3's ``predict`` returns it.

        The action mean clipped into the action box (SB3 clips, it does not squash, when
        the policy has no ``squash_output``).

        Raises:
            NotFiniteError: the observation or the action is not finite (NaN or inf);
                the caller must not send anything derived from it.
        """
        x = np.asarray(obs, dtype=np.float64)
        bad_in = ~np.isfinite(x)
        if bad_in.any():
            names = self.obs_fields
            index = int(np.argwhere(bad_in)[0][-1])
            name = names[index] if index < len(names) else str(index)
            raise NotFiniteError(
                f"observation entry {name} is {x[bad_in].flat[0]}",
                "stop and stand; check the sensor reading behind it",
            )
        mean = self.mean_action(x)
        if not np.isfinite(mean).all():
            raise NotFiniteError(
                "the policy's action is not finite (NaN or inf)",
                "stop and stand; re-export the policy from a healthy run",
            )
        return np.minimum(np.maximum(mean, self._cache["low"]), self._cache["high"])

    __call__ = act

    def action_values(self, action: np.ndarray) -> Dict[str, float]:
        """The physical value of each action field (``"map": "linear"``), by name."""
        fields_ = self.metadata["action"]["fields"]
        low = np.array([f["low"] for f in fields_], dtype=float)
        high = np.array([f["high"] for f in fields_], dtype=float)
        values = action_to_values(np.asarray(action).reshape(-1), low, high)
        return {f["name"]: float(v) for f, v in zip(fields_, values)}

    # ------------------------------------------------------------------ arrays
    def to_arrays(self) -> Dict[str, np.ndarray]:
        """The arrays of the file schema, metadata as a JSON string."""
        arrays: Dict[str, np.ndarray] = {METADATA_KEY: np.array(json.dumps(self.metadata))}
        for i, (w, b) in enumerate(self.hidden):
            arrays[f"hidden_{i}_weight"] = w
            arrays[f"hidden_{i}_bias"] = b
        arrays["action_weight"] = self.action_weight
        arrays["action_bias"] = self.action_bias
        arrays["action_low"] = self.action_low
        arrays["action_high"] = self.action_high
        if self.obs_mean is not None and self.obs_var is not None:
            arrays["obs_mean"] = self.obs_mean
            arrays["obs_var"] = self.obs_var
        return arrays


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
