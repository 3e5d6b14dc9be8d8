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
  step-function gait, gait theory, gait files, calibration, the exported policy.

:mod:`dogzilla_gait.deploy` (its rooms: the wire, the replay, the closed loop, the
calibration sessions) runs on the robot beside the layers and imports only
:mod:`dogzilla_gait.policies`. :mod:`dogzilla_gait.emulator`, a virtual robot on a pty,
stays on the PC and speaks deploy's wire; its simulated body is handed in by the command
line, never imported.
Shared helpers at the top: :mod:`~dogzilla_gait.errors`, :mod:`~dogzilla_gait.atomic`
(writing), :mod:`~dogzilla_gait.reading`, :mod:`~dogzilla_gait.config`,
:mod:`~dogzilla_gait.arguments` (shared command-line flags), :mod:`~dogzilla_gait.tables`.

Where a change goes: a new command in the ``commands`` module of its layer and one row of
``cli.COMMANDS``; a new reward term as a ``_cost_<name>`` method of the env's reward
(``envs/gait_reward.py``); a new wire register in ``deploy/wire/registers.py``.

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
