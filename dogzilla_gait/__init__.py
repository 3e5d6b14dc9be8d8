"""dogzilla-gait: reinforcement-learning gait optimiser for the Yahboom DOGZILLA S1.

Layers, top to bottom; each imports only from the layers below it (the import-linter
contracts in ``pyproject.toml``, checked by ``make lint``):

- :mod:`dogzilla_gait.cli`: the command line; declares every command and hands a lower
  layer what it needs from above (the emulator's simulated body).
- :mod:`dogzilla_gait.evaluation`: evaluates and presents a gait or a policy: the
  ``evaluate``, ``export`` and ``analyze`` commands, traces, video, plots, the report.
- :mod:`dogzilla_gait.train` (PPO, direct search, tuning) and
  :mod:`dogzilla_gait.identify` (robot calibration fitting): siblings, neither imports
  the other.
- :mod:`dogzilla_gait.envs`: the MuJoCo model, the Gymnasium env and its rewards, the
  evaluator (a policy is handed to it as a callable), the emulator's simulated body.
- :mod:`dogzilla_gait.policies`: pure numpy (the robot runs it): kinematics, the
  step-function gait, gait theory, gait files.

:mod:`dogzilla_gait.deploy` (wire protocol, serial driver, replay, emulator) runs on the
robot beside the layers and imports only :mod:`dogzilla_gait.policies`. Shared helpers at
the top: :mod:`~dogzilla_gait.errors`, :mod:`~dogzilla_gait.atomic`,
:mod:`~dogzilla_gait.config`, :mod:`~dogzilla_gait.tables`.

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
