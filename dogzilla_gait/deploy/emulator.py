"""A virtual DOGZILLA S1 that speaks the wire protocol on a pseudo-terminal.

Three layers:

- :class:`VirtualDogzilla`: the robot's memory table and command semantics, pure (frames in,
  reply frames out), with a pluggable *body* that turns commands into motion;
- a body backend (:class:`BodyBackend`): :class:`KinematicBody` by default (servo angles by
  the project's inverse kinematics, level IMU, no physics); ``--sim`` plugs in
  :class:`dogzilla_gait.envs.emulated_body.SimBody` (handed in, never imported), which
  steps the MuJoCo model with the received targets and reports its joint angles and
  attitude (see :func:`make_body`);
- :class:`PtyEmulator`: a pty transport on a thread, with fault injection (dropped or
  corrupted bytes, reply delay, silence, a vanishing port) and a timestamped record of
  every frame received.

The first two live in :mod:`dogzilla_gait.deploy.virtual_robot`, the pty in
:mod:`dogzilla_gait.deploy.pty_emulator`; this module names them all, so callers import
from one place.

Every read the driver and DOGZILLALib make is answered: status, battery, firmware, motor
angles, IMU roll/pitch/yaw (and the 24-byte raw IMU of library 3.1.9, as zeros).
"""

from __future__ import annotations

from dogzilla_gait.deploy.pty_emulator import FAULT_DIRECTIONS as FAULT_DIRECTIONS
from dogzilla_gait.deploy.pty_emulator import Faults as Faults
from dogzilla_gait.deploy.pty_emulator import PtyEmulator as PtyEmulator
from dogzilla_gait.deploy.virtual_robot import DEFAULT_FIRMWARE as DEFAULT_FIRMWARE
from dogzilla_gait.deploy.virtual_robot import IDLE_RESYNC_S as IDLE_RESYNC_S
from dogzilla_gait.deploy.virtual_robot import STAND_FEET_MM as STAND_FEET_MM
from dogzilla_gait.deploy.virtual_robot import STAND_SERVO_DEG as STAND_SERVO_DEG
from dogzilla_gait.deploy.virtual_robot import BodyBackend as BodyBackend
from dogzilla_gait.deploy.virtual_robot import KinematicBody as KinematicBody
from dogzilla_gait.deploy.virtual_robot import Received as Received
from dogzilla_gait.deploy.virtual_robot import VirtualDogzilla as VirtualDogzilla
from dogzilla_gait.deploy.virtual_robot import make_body as make_body
from dogzilla_gait.deploy.virtual_robot import stand_servo_deg as stand_servo_deg
