"""Robot calibration fitting: measured robot data in, a calibration the other layers are handed.

A sibling of :mod:`dogzilla_gait.train` (both stand on :mod:`dogzilla_gait.envs`, neither
imports the other); :mod:`dogzilla_gait.evaluation` and the command line sit above it.
"""
