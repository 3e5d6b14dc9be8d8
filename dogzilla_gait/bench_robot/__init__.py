"""A bench robot for the emulator, built from physics the fitter does not share.

``dogzilla-gait emulate --pty --sim --robot SPEC.json`` (or ``--robot random:SEED``)
makes the emulator's body a robot whose servos, gearboxes, firmware IK, masses and
contacts are its own (:mod:`~dogzilla_gait.bench_robot.spec` the numbers and their
sources, :mod:`~dogzilla_gait.bench_robot.servo` the servo physics,
:mod:`~dogzilla_gait.bench_robot.firmware` the IK, :mod:`~dogzilla_gait.bench_robot.model`
the MuJoCo model, :mod:`~dogzilla_gait.bench_robot.body` the emulator's body). The fitter,
the trainer, the envs and the evaluation may not import it (an import-linter contract),
so a calibration found on it is found, not assumed. See docs/bench-robot.md.
"""
