"""MuJoCo model of the DOGZILLA S1 and the Gymnasium environment.

Only :func:`register_envs` lives here so that importing :mod:`dogzilla_gait` stays cheap;
MuJoCo is imported by the modules that need it.
"""

from __future__ import annotations

ENV_ID = "DogzillaGait-v1"
RESIDUAL_ENV_ID = "DogzillaResidual-v0"
STEER_ENV_ID = "DogzillaSteer-v0"
COMMAND_ENV_ID = "DogzillaCommand-v0"


def register_envs() -> None:
    """Register ``DogzillaGait-v1``, ``DogzillaResidual-v0``, ``DogzillaSteer-v0`` and
    ``DogzillaCommand-v0`` with Gymnasium (idempotent)."""
    import gymnasium

    entry_points = {
        ENV_ID: "dogzilla_gait.envs.gait_env:DogzillaGaitEnv",
        RESIDUAL_ENV_ID: "dogzilla_gait.envs.residual_env:DogzillaResidualEnv",
        STEER_ENV_ID: "dogzilla_gait.envs.steer_env:DogzillaSteerEnv",
        COMMAND_ENV_ID: "dogzilla_gait.envs.command_env:DogzillaCommandEnv",
    }
    for env_id, entry_point in entry_points.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)
