"""dogzilla-gait: reinforcement-learning gait optimiser for the Yahboom DOGZILLA S1.

Parts (dependency direction ``policies`` <- ``envs`` <- ``train``; ``deploy`` needs only
``policies``):

- :mod:`dogzilla_gait.policies`: pure-numpy kinematics, step-function gait, gait theory.
- :mod:`dogzilla_gait.envs`: the MuJoCo model and the Gymnasium environment.
- :mod:`dogzilla_gait.train`: PPO and direct parameter search.
- :mod:`dogzilla_gait.deploy`: wire protocol, serial driver, emulator, gait replay.

Importing the package registers the Gymnasium environments when gymnasium is installed;
on the robot (no gymnasium) it does nothing more.
"""

from __future__ import annotations

__version__ = "0.1.0"


def _register_envs() -> None:
    from dogzilla_gait.envs import register_envs

    try:
        register_envs()
    except ImportError:  # the robot has no gymnasium: nothing to register
        return


_register_envs()
