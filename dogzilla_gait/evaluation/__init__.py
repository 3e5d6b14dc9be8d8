"""Evaluating a gait or a trained policy, and presenting the result.

Above :mod:`dogzilla_gait.train` and :mod:`dogzilla_gait.envs`: it scores a gait file or a
run's policy with the env's evaluator (:mod:`dogzilla_gait.envs.evaluate`), traces the
episodes, renders video and plots, writes the report, and exports a run's gait file. The
``evaluate`` and ``export`` commands (:mod:`dogzilla_gait.commands`) call it.
"""
