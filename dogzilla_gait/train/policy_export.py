"""The torch side of ``export RUN_DIR --policy policy.npz``: SB3's actor as plain arrays.

A PPO ``MlpPolicy`` with a Box action space computes, in ``predict(obs, deterministic=True)``:
flatten the float32 observation, run the policy branch of the MLP extractor (``Linear`` and
activation, repeated), the action net (``Linear``: the Gaussian's mean), and clip into the
action box (no ``squash_output`` without gSDE). :func:`actor_from_model` copies exactly
those layers, refusing any policy that computes something else (gSDE, squashing, a custom
features extractor, mixed activations), and the run's VecNormalize statistics, into the
:class:`~dogzilla_gait.policies.actor_net.ActorPolicy` that the robot evaluates with numpy.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np

from dogzilla_gait.errors import ArtifactError, ConfigError
from dogzilla_gait.policies.actor import save_policy
from dogzilla_gait.policies.actor_net import KIND, LEAKY_RELU_SLOPE, SCHEMA_VERSION, ActorPolicy
from dogzilla_gait.train.policy import ObsNormalizer, TrainedRun

_UNSUPPORTED = "export supports PPO MlpPolicy runs of this project (no gSDE, no custom layers)"


def _activation_name(module: Any) -> str:
    import torch.nn as nn

    if isinstance(module, nn.Tanh):
        return "tanh"
    if isinstance(module, nn.ReLU):
        return "relu"
    if isinstance(module, nn.ELU) and float(module.alpha) == 1.0:
        return "elu"
    if isinstance(module, nn.LeakyReLU) and float(module.negative_slope) == LEAKY_RELU_SLOPE:
        return "leaky_relu"
    raise ArtifactError(f"the policy has an activation {module!r} numpy does not run", _UNSUPPORTED)


def _linear(module: Any) -> Tuple[np.ndarray, np.ndarray]:
    import torch.nn as nn

    if not isinstance(module, nn.Linear) or module.bias is None:
        raise ArtifactError(
            f"the policy has a layer {module!r} where a Linear belongs", _UNSUPPORTED
        )
    weight = module.weight.detach().cpu().numpy().astype(np.float32, copy=True)
    bias = module.bias.detach().cpu().numpy().astype(np.float32, copy=True)
    return weight, bias


def actor_layers(policy: Any) -> Tuple[List[Tuple[np.ndarray, np.ndarray]], str, Any]:
    """The hidden layers, activation and action net of an SB3 ``ActorCriticPolicy``.

    Returns:
        ``(hidden, activation, action_layer)``: ``hidden`` as ``[(weight, bias), ...]``.

    Raises:
        ArtifactError: the policy computes something the numpy forward pass does not.
    """
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if not isinstance(policy, ActorCriticPolicy):
        raise ArtifactError(f"the policy is a {type(policy).__name__}", _UNSUPPORTED)
    if policy.use_sde or policy.squash_output:
        raise ArtifactError("the policy uses gSDE or squashed output", _UNSUPPORTED)
    if not isinstance(policy.action_space, spaces.Box) or len(policy.action_space.shape) != 1:
        raise ArtifactError(
            f"the action space {policy.action_space} is not a flat Box", _UNSUPPORTED
        )
    obs_space = policy.observation_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise ArtifactError(f"the observation space {obs_space} is not a flat Box", _UNSUPPORTED)
    if not isinstance(policy.pi_features_extractor, FlattenExtractor):
        raise ArtifactError("the policy has a custom features extractor", _UNSUPPORTED)
    modules = list(policy.mlp_extractor.policy_net)
    if len(modules) % 2:
        raise ArtifactError("the policy net is not Linear/activation pairs", _UNSUPPORTED)
    hidden = [_linear(m) for m in modules[0::2]]
    names = {_activation_name(m) for m in modules[1::2]}
    if len(names) > 1:
        raise ArtifactError(f"the policy net mixes activations {sorted(names)}", _UNSUPPORTED)
    activation = names.pop() if names else "tanh"  # no hidden layer: unused
    return hidden, activation, _linear(policy.action_net)


def critic_layers(policy: Any) -> Tuple[List[Tuple[np.ndarray, np.ndarray]], Any]:
    """The value net's hidden layers and its value layer (after :func:`actor_layers` has
    checked the policy); the activation is the actor's (SB3 builds both nets with one).

    Raises:
        ArtifactError: the value net is not Linear/activation pairs.
    """
    modules = list(policy.mlp_extractor.value_net)
    if len(modules) % 2:
        raise ArtifactError("the value net is not Linear/activation pairs", _UNSUPPORTED)
    return [_linear(m) for m in modules[0::2]], _linear(policy.value_net)


def actor_from_model(
    model: Any, normalizer: Optional[ObsNormalizer], metadata: Dict[str, Any]
) -> ActorPolicy:
    """An :class:`ActorPolicy` of an SB3 PPO model and its observation statistics.

    Args:
        model: the PPO model (its ``policy`` is read, not changed).
        normalizer: the run's VecNormalize statistics (None: it did not normalise).
        metadata: the layout part of the schema (env id, model hash, control period,
            ``acts_every``, observation and action fields, optional ``base_params`` and
            ``source``); kind, version, network and normalisation are filled in here.

    Raises:
        ArtifactError: the policy is not one the numpy forward pass computes, or the
            layouts do not fit the network.
    """
    policy = model.policy
    hidden, activation, (weight, bias) = actor_layers(policy)
    box = policy.action_space
    meta: Dict[str, Any] = {"kind": KIND, "schema_version": SCHEMA_VERSION}
    meta.update(metadata)
    meta["network"] = {"hidden_layers": len(hidden), "activation": activation}
    meta["normalization"] = {"enabled": normalizer is not None}
    if normalizer is not None:
        meta["normalization"].update(
            {"epsilon": float(normalizer.epsilon), "clip_obs": float(normalizer.clip_obs)}
        )
    n_obs = int(policy.observation_space.shape[0])
    n_fields = len(meta.get("observation", {}).get("fields", []))
    if n_fields != n_obs:
        raise ArtifactError(
            f"the observation layout lists {n_fields} entries, the policy takes {n_obs}",
            "export from a run of this version of the env",
        )
    return ActorPolicy(
        hidden=tuple(hidden),
        action_weight=weight,
        action_bias=bias,
        action_low=np.asarray(box.low, dtype=np.float32).copy(),
        action_high=np.asarray(box.high, dtype=np.float32).copy(),
        obs_mean=None if normalizer is None else np.array(normalizer.mean, dtype=np.float64),
        obs_var=None if normalizer is None else np.array(normalizer.var, dtype=np.float64),
        metadata=meta,
    )


def run_metadata(run: TrainedRun) -> Dict[str, Any]:
    """The layout metadata of a run's policy, read from the env it was trained in."""
    import stable_baselines3
    import torch

    from dogzilla_gait.policies.gait_file import model_hash

    env = run.make_env()
    try:
        layout = env.policy_layout()  # env id, period, when it acts, obs and action layouts
    finally:
        env.close()
    meta: Dict[str, Any] = dict(layout)
    # The model the policy was trained on (run.json), not the one installed now.
    meta["model_hash"] = run.record.get("model_hash") or model_hash()
    meta["source"] = {
        "run_dir": str(run.run_dir),
        "model": run.which,
        "timesteps": int(getattr(run.model, "num_timesteps", 0)),
        "exported": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
    }
    return meta


def actor_from_run(run: TrainedRun) -> ActorPolicy:
    """The exported actor of a loaded run (model, statistics and env layout)."""
    return actor_from_model(run.model, run.normalizer, run_metadata(run))


def check_policy_path(path: Union[str, Path], force: bool) -> Path:
    """``--policy PATH`` checked before any work: an .npz, not a directory, not in the way.

    Raises:
        ConfigError: not an .npz name.
        ArtifactError: a directory, or an existing file without ``force``.
    """
    p = Path(path)
    if p.suffix.lower() != ".npz":
        raise ConfigError(f"--policy {p} is not an .npz file", "name it e.g. policy.npz")
    if p.is_dir():
        raise ArtifactError(f"--policy {p} is a directory", "give a file path")
    if p.exists() and not force:
        raise ArtifactError(f"{p} exists already", "choose another path or pass --force")
    return p


def export_policy(run: TrainedRun, path: Union[str, Path], force: bool = False) -> ActorPolicy:
    """Write the run's policy file atomically; print what it holds; return the actor."""
    actor = actor_from_run(run)
    save_policy(path, actor, overwrite=force)
    meta = actor.metadata
    sizes = [w.shape[0] for w, _ in actor.hidden]
    print(
        f"{run.run_dir} ({run.which} model): actor {meta['network']['activation']} {sizes} -> "
        f"{', '.join(actor.action_fields)}; observation {len(actor.obs_fields)} entries, "
        f"normalised: {'yes' if meta['normalization']['enabled'] else 'no'}"
    )
    print(f"model hash {actor.model_hash}, control period {actor.control_period_s} s")
    print(f"wrote {path}")
    return actor
