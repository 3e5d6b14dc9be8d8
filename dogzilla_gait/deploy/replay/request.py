"""What ``deploy`` is asked: :class:`DeployRequest`, plain values.

The command line builds one at the edge (:func:`dogzilla_gait.deploy.commands.deploy.request_of`);
Python callers build their own and hand it to
:func:`~dogzilla_gait.deploy.commands.deploy.deploy_gait`, no ``argparse`` needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from dogzilla_gait.deploy.replay.plan import DEFAULT_RAMP_S
from dogzilla_gait.deploy.wire import protocol
from dogzilla_gait.deploy.wire.link import DEFAULT_TIMEOUT_S

DEFAULT_MIN_BATTERY = 20  # %; the robot itself lies down below 9 %
DEFAULT_SETTLE_S = 1.0  # wait after the stand command, s


@dataclass(frozen=True)
class DeployRequest:
    """A replay (or, with ``policy``, a closed loop) ``deploy`` is asked for; plain values.

    Attributes:
        gait: the gait file to replay ("" with a command policy, which walks its own).
        port: serial port or pyserial URL (None: only a dry run can go on).
        speed_mps: forward speed (``--vx``, alias ``--speed``), m/s: picks a row of a
            version-1 gait's per-speed table (None: its own parameters), the speed the
            policy observes, or a steering table's vx.
        vy_mps: sideways speed, m/s (> 0 to the left; a steering table only).
        wz_radps: yaw rate, rad/s (> 0 turns left; a steering table only).
        path: a JSON path file of command segments (instead of the commands above).
        heading_hold: correct each cycle's yaw rate from the IMU yaw (steering tables).
        cycles: gait cycles to play (None with ``duration_s`` None: one).
        duration_s: gait time to play, s (instead of ``cycles``).
        period_s: sample period, s (None: the gait file's).
        dry_run: print the frames, do not open the port.
        ramp_s: ramp in and out duration, s.
        settle_s: wait after the stand command, s.
        command: ``feet`` (LEG_POS) or ``motors`` (MOTOR_ANGLE through the IK).
        per_byte: one byte per frame, like the vendor library.
        write_mode: the write frames' MODE byte (:data:`~.protocol.WRITE_MODES`).
        min_battery_pct: refuse below this battery level, %.
        allow_model_mismatch: replay a gait (or policy) tuned on another model (warns).
        link_timeout_s: stop when the robot is silent this long, s (None: the default of
            :func:`~dogzilla_gait.deploy.replay.loop.default_link_timeout`).
        timeout_s: read timeout, s.
        assume_stance: ramp from the default stance instead of the feet read back.
        calibration: this robot's calibration file (None: the assumed geometry).
        log: a new file to record every tick in (``deploy --log``; None: none).
        policy: a policy file: a residual policy closes the loop on the gait, a command
            policy (``DogzillaCommand-v0``) walks the commands (None: replay the gait).
    """

    gait: str
    port: Optional[str] = None
    speed_mps: Optional[float] = None
    vy_mps: Optional[float] = None
    wz_radps: Optional[float] = None
    path: Optional[str] = None
    heading_hold: bool = True
    cycles: Optional[float] = None
    duration_s: Optional[float] = None
    period_s: Optional[float] = None
    dry_run: bool = False
    ramp_s: float = DEFAULT_RAMP_S
    settle_s: float = DEFAULT_SETTLE_S
    command: str = "feet"
    per_byte: bool = False
    write_mode: int = protocol.MODE_WRITE
    min_battery_pct: int = DEFAULT_MIN_BATTERY
    allow_model_mismatch: bool = False
    link_timeout_s: Optional[float] = None
    timeout_s: float = DEFAULT_TIMEOUT_S
    assume_stance: bool = False
    calibration: Optional[str] = None
    log: Optional[str] = None
    policy: Optional[str] = None
