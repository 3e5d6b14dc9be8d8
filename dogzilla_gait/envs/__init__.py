"""MuJoCo model of the DOGZILLA S1 and the Gymnasium environment.

Only :func:`register_envs` lives here so that importing :mod:`dogzilla_gait` stays cheap;
MuJoCo is imported by the modules that need it.
"""

from __future__ import annotations

ENV_ID = "DogzillaGait-v1"


def register_envs() -> None:
    """Register ``DogzillaGait-v1`` with Gymnasium (idempotent)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="dogzilla_gait.envs.gait_env:DogzillaGaitEnv",
        )
