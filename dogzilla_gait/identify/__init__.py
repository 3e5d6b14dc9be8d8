"""Identification of one robot from its own logs (PC side; SciPy allowed).

:mod:`~dogzilla_gait.identify.kinematics` fits leg geometry and servo zero to the pairs
``dogzilla-gait calibrate --kinematics`` logs; the result is the ``kinematics`` section of
a calibration file (:mod:`dogzilla_gait.policies.calibration`). This package sits above
``envs`` and beside ``train`` (it never imports ``train``).
"""
