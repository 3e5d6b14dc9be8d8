"""A virtual DOGZILLA S1 that speaks the wire protocol on a pseudo-terminal (PC side).

- :mod:`.virtual_robot`: :class:`~.virtual_robot.VirtualDogzilla`, the robot's memory
  table and command semantics, pure (frames in, reply frames out), with a pluggable body
  (:class:`~.virtual_robot.BodyBackend`): :class:`~.virtual_robot.KinematicBody` by
  default; ``--sim`` plugs in :class:`dogzilla_gait.envs.emulated_body.SimBody` (handed in
  by the command line, never imported here);
- :mod:`.pty_emulator`: :class:`~.pty_emulator.PtyEmulator`, a pty transport on a thread
  with fault injection and a timestamped record of every frame received.

``dogzilla-gait emulate`` is :mod:`dogzilla_gait.commands.emulate` (it builds the body and
hands it in).

Every read the driver and DOGZILLALib make is answered: status, battery, firmware, motor
angles, IMU roll/pitch/yaw (and the 24-byte raw IMU of library 3.1.9, as zeros). It speaks
through :mod:`dogzilla_gait.deploy.wire`; nothing under ``deploy`` imports it.
"""

from __future__ import annotations
