"""The PPO actor's forward pass in numpy: what SB3's ``predict`` computes, without torch.

:class:`ActorPolicy` holds the exported arrays (hidden layers, action layer, observation
statistics) and maps an observation to an action; its file, schema and checks are
:mod:`~dogzilla_gait.policies.actor`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from dogzilla_gait.errors import ArtifactError, SafetyError

SCHEMA_VERSION = 1
KIND = "dogzilla-gait/policy"
ACTS_EVERY: Tuple[str, ...] = ("gait_cycle", "control_tick", "half_cycle")
# SB3's activation modules with their default parameters (torch.nn.ELU alpha = 1,
# LeakyReLU negative_slope = 0.01); the exporter refuses any other parameter.
ACTIVATIONS: Tuple[str, ...] = ("tanh", "relu", "elu", "leaky_relu")
LEAKY_RELU_SLOPE = 0.01
METADATA_KEY = "metadata"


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


def activate(name: str, x: np.ndarray) -> np.ndarray:
    """One of ACTIVATIONS applied elementwise, as its torch module computes it."""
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
            h = activate(activation, h @ w_t + b)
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
