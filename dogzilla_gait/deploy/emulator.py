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

Every read the driver and DOGZILLALib make is answered: status, battery, firmware, motor
angles, IMU roll/pitch/yaw (and the 24-byte raw IMU of library 3.1.9, as zeros).
"""

from __future__ import annotations

import json
import math
import os
import select
import threading
import time
import tty
from dataclasses import dataclass
from typing import IO, Any, Callable, List, Optional, Protocol, Tuple

import numpy as np

from dogzilla_gait.deploy import protocol as P
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.calibration import Calibration
from dogzilla_gait.policies.kinematics import (
    DEFAULT_GEOMETRY,
    MOTOR_LIMIT_DEG,
    body_to_leg_frame,
    foot_position,
    joint_angles,
    joint_angles_all,
    joint_to_servo,
    leg_frame_to_body,
    servo_to_joint,
)

# Vendor "reset" pose (dogzilla-s1.md), servo degrees, joint order (shoulder, thigh, calf).
STAND_SERVO_DEG = np.array([0.0, 48.0, 14.0])
# Where that pose puts a foot on the assumed robot (leg frame, mm): about 9 mm behind and
# 106 mm below the thigh joint.
STAND_FEET_MM = body_to_leg_frame(foot_position(servo_to_joint(STAND_SERVO_DEG), "FL"), "FL")
DEFAULT_FIRMWARE = b"\x00\x00" + b"EMU-0.1\x00"
IDLE_RESYNC_S = 0.05  # a frame not completed within this is abandoned


class BodyBackend(Protocol):
    """What the emulator needs from a body: commands in, joint angles and attitude out.

    Feet and servo arrays are ``(4, 3)`` in LEGS order (feet in mm, leg frame; servos in
    degrees, joint order shoulder, thigh, calf). ``t_s`` is the emulator's monotonic time.
    """

    def reset(self) -> None:
        """Return to the initial state (the standing pose)."""

    def stand(self, t_s: float) -> None:
        """Go to the standing pose."""

    def command_feet(self, feet_mm: np.ndarray, t_s: float) -> None:
        """Move the feet to these leg-frame positions."""

    def command_motors(self, servo_deg: np.ndarray, t_s: float) -> None:
        """Move the servos to these angles."""

    def motor_angles_deg(self, t_s: float) -> np.ndarray:
        """Current servo angles."""

    def imu_deg(self, t_s: float) -> Tuple[float, float, float]:
        """Current roll, pitch, yaw (deg)."""

    def advance(self, t_s: float) -> None:
        """Let time pass up to ``t_s``, the last command held (called between frames)."""


def stand_servo_deg(calibration: Optional[Calibration] = None) -> np.ndarray:
    """The servo angles (deg, joint order) of the firmware's standing pose.

    The firmware stands its feet where the vendor reset pose puts them on the assumed
    robot (:data:`STAND_FEET_MM`); a robot of another geometry or servo zero reaches that
    foot position with other servo angles, which its firmware IK gives.
    """
    if calibration is None or calibration.kinematics.is_default():
        return STAND_SERVO_DEG.copy()
    g = calibration.geometry
    q = joint_angles(leg_frame_to_body(STAND_FEET_MM, "FL", g), "FL", geometry=g)
    return np.asarray(joint_to_servo(q, calibration))


class KinematicBody:
    """The default body: servos reach their targets at once, the body stays level.

    Foot targets go through the firmware's inverse kinematics: the project's, with this
    body's own calibration (geometry and servo zero; default the assumed ones), which may
    differ from what a client assumes. Results are clipped to MOTOR_LIMIT, as a servo
    cannot go further. No dynamics, no ground (the legs always move freely, as on a stand),
    no falling, yaw does not drift.
    """

    def __init__(self, calibration: Optional[Calibration] = None) -> None:
        self.calibration = calibration
        self._geometry = calibration.geometry if calibration is not None else DEFAULT_GEOMETRY
        self._stand = np.tile(stand_servo_deg(calibration), (P.N_LEGS, 1))
        self._servo = self._stand.copy()

    def reset(self) -> None:
        self._servo = self._stand.copy()

    def stand(self, t_s: float) -> None:
        self.reset()

    def command_feet(self, feet_mm: np.ndarray, t_s: float) -> None:
        feet = leg_frame_to_body(feet_mm, None, self._geometry)
        q, reachable = joint_angles_all(feet, geometry=self._geometry, return_mask=True)
        servo = joint_to_servo(q, self.calibration)
        keep = ~np.asarray(reachable)
        servo[keep] = self._servo[keep]
        self.command_motors(servo, t_s)

    def command_motors(self, servo_deg: np.ndarray, t_s: float) -> None:
        self._servo = np.clip(servo_deg, MOTOR_LIMIT_DEG[:, 0], MOTOR_LIMIT_DEG[:, 1])

    def motor_angles_deg(self, t_s: float) -> np.ndarray:
        return self._servo.copy()

    def imu_deg(self, t_s: float) -> Tuple[float, float, float]:
        return (0.0, 0.0, 0.0)

    def advance(self, t_s: float) -> None:
        pass  # no dynamics: the servos are where they were sent


def make_body(
    name: str = "kinematic",
    calibration: Optional[Calibration] = None,
    lifted: bool = False,
    sim_body: Optional[Callable[..., BodyBackend]] = None,
) -> BodyBackend:
    """The body backend called ``name``: ``"kinematic"`` or ``"sim"``.

    The deploy package knows no simulator (it runs on the robot without MuJoCo): a
    ``"sim"`` body is made by ``sim_body``, a factory handed in from above (the command
    line hands in :class:`dogzilla_gait.envs.emulated_body.SimBody`).

    Args:
        name: ``"kinematic"`` or ``"sim"``.
        calibration: the (hidden) geometry and servo zero of the emulated robot.
        lifted: the robot on a stand: the simulated base is held in the air (the
            kinematic body has no ground anyway).

    Raises:
        ConfigError: unknown name, or ``"sim"`` without a ``sim_body`` factory.
    """
    if name == "kinematic":
        return KinematicBody(calibration)
    if name != "sim":
        raise ConfigError(f"unknown body backend {name!r}", "use 'kinematic' or 'sim'")
    if sim_body is None:
        raise ConfigError(
            "no simulated body was handed to the emulator",
            "run it as `dogzilla-gait emulate --sim`, or without --sim",
        )
    return sim_body(calibration=calibration, lifted=lifted)


@dataclass(frozen=True)
class Received:
    """A frame the emulator received: monotonic time (s), the frame, and whether the
    emulator was silent (not answering) at the time."""

    t: float
    frame: P.Frame
    silent: bool = False


class VirtualDogzilla:
    """The robot's memory table and command semantics (no I/O).

    Args:
        body: the body backend (default :class:`KinematicBody`).
        battery: battery charge, %.
        firmware: the 10 firmware bytes.
        clock: monotonic clock, s.
    """

    def __init__(
        self,
        body: Optional[BodyBackend] = None,
        battery: int = 80,
        firmware: bytes = DEFAULT_FIRMWARE,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.body: BodyBackend = body if body is not None else KinematicBody()
        self.clock = clock
        self.memory = bytearray(256)
        self.firmware = bytes(firmware[: P.FIRMWARE_LEN]).ljust(P.FIRMWARE_LEN, b"\0")
        self.memory[P.BATTERY] = int(battery)
        self.loaded = [True] * P.N_LEGS  # vendor legs 1..4
        self.stand_count = 0
        self.reset()

    @property
    def battery(self) -> int:
        """Battery charge, %."""
        return self.memory[P.BATTERY]

    @battery.setter
    def battery(self, value: int) -> None:
        self.memory[P.BATTERY] = int(value)

    def reset(self) -> None:
        """Power-on state: speeds zero, standing, motors loaded."""
        for address in (P.VX, P.VY, P.VYAW):
            self.memory[address] = P.SPEED_ZERO
        self.memory[P.MARK_TIME] = 0
        self.body.reset()
        self.memory[P.MOTOR_ANGLE : P.MOTOR_ANGLE + P.N_MOTORS] = P.encode_motor_angles(
            self.body.motor_angles_deg(self.clock())
        )

    # --- reads ----------------------------------------------------------------------------
    def read(self, address: int, n: int) -> bytes:
        """The bytes a read of ``n`` from ``address`` returns (padded/truncated to n)."""
        t = self.clock()
        if address == P.FIRMWARE_VERSION:
            data = self.firmware
        elif address in (P.IMU_ROLL, P.IMU_PITCH, P.IMU_YAW):
            data = P.encode_float(self.body.imu_deg(t)[address - P.IMU_ROLL])
        elif address == P.IMU_RAW:
            data = bytes(P.IMU_RAW_LEN)
        elif address == P.MOTOR_ANGLE:
            data = P.encode_motor_angles(self.body.motor_angles_deg(t))
        else:
            data = bytes(self.memory[address : address + n])
        return bytes(data[:n]).ljust(n, b"\0")

    # --- writes ---------------------------------------------------------------------------
    def write(self, address: int, data: bytes) -> None:
        """Apply a write to consecutive registers from ``address``."""
        t = self.clock()
        end = min(address + len(data), len(self.memory))
        self.memory[address:end] = data[: end - address]
        touched = range(address, end)
        if any(P.LEG_POS <= a < P.LEG_POS + P.N_MOTORS for a in touched):
            feet = P.decode_leg_positions(bytes(self.memory[P.LEG_POS : P.LEG_POS + P.N_MOTORS]))
            self.body.command_feet(feet, t)
        if any(P.MOTOR_ANGLE <= a < P.MOTOR_ANGLE + P.N_MOTORS for a in touched):
            angles = P.decode_motor_angles(bytes(self.memory[P.MOTOR_ANGLE : P.MOTOR_ANGLE + 12]))
            self.body.command_motors(angles, t)
        if P.STAND in touched and self.memory[P.STAND] == 1:
            self.stand_count += 1
            self.body.stand(t)
        if P.ACTION in touched and self.memory[P.ACTION] == P.ACTION_RESET:
            self.reset()
        if P.MOTOR_LOAD in touched:
            value = self.memory[P.MOTOR_LOAD]
            if value in (P.UNLOAD_ALL, P.LOAD_ALL):
                self.loaded = [value == P.LOAD_ALL] * P.N_LEGS
            elif 0x11 <= value <= 0x14 or 0x21 <= value <= 0x24:
                self.loaded[(value & 0x0F) - 1] = value >= 0x20

    def handle(self, frame: P.Frame) -> Optional[bytes]:
        """Apply one received frame; return the reply frame (reads) or None."""
        if frame.mode in P.WRITE_MODES and frame.data:
            self.write(frame.address, frame.data)
            return None
        if frame.mode == P.MODE_READ and len(frame.data) == 1 and frame.data[0] > 0:
            return P.encode_reply(frame.address, self.read(frame.address, frame.data[0]))
        return None

    def tick(self) -> None:
        """Let the body's time pass up to now (the emulator calls this between frames)."""
        self.body.advance(self.clock())

    def leg_positions_mm(self) -> np.ndarray:
        """The foot positions last written (mm, leg frame, LEGS order)."""
        return P.decode_leg_positions(bytes(self.memory[P.LEG_POS : P.LEG_POS + P.N_MOTORS]))


# Which bytes the faults hit: those the emulator sends, those it receives, or both.
FAULT_DIRECTIONS = ("replies", "requests", "both")


@dataclass
class Faults:
    """Fault injection of a :class:`PtyEmulator`.

    Attributes:
        drop: fraction of bytes dropped.
        corrupt: fraction of bytes replaced by a random different byte.
        apply_to: ``"replies"`` (bytes the emulator sends), ``"requests"`` (bytes it
            receives) or ``"both"``.
        seed: seed of the fault generator (the same seed, the same faults).
        delay_s: extra delay before every reply.
        silent_after_s: stop answering (and stop applying writes) this long after start.
        silent_file: stop answering while this file exists.
        close_after_s: close the pty this long after start (the port disappears).
    """

    drop: float = 0.0
    corrupt: float = 0.0
    apply_to: str = "replies"
    seed: int = 0
    delay_s: float = 0.0
    silent_after_s: Optional[float] = None
    silent_file: Optional[str] = None
    close_after_s: Optional[float] = None

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"fault {name} = {value} is not a fraction", "use 0-1")
        if self.apply_to not in FAULT_DIRECTIONS:
            raise ConfigError(f"fault apply_to = {self.apply_to!r}", "/".join(FAULT_DIRECTIONS))
        for name in ("delay_s", "silent_after_s", "close_after_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                flag = "--" + name[: -len("_s")].replace("_", "-")
                raise ConfigError(f"{flag} {value} is not a time", f"give {flag} seconds >= 0")


class _FaultInjector:
    def __init__(self, faults: Faults) -> None:
        self.faults = faults
        self.rng = np.random.default_rng(faults.seed)
        self.dropped = 0
        self.corrupted = 0

    def apply(self, data: bytes) -> bytes:
        f = self.faults
        if not data or (f.drop <= 0 and f.corrupt <= 0):
            return data
        u = self.rng.random((len(data), 2))
        out = bytearray()
        for i, byte in enumerate(data):
            if u[i, 0] < f.drop:
                self.dropped += 1
                continue
            if u[i, 1] < f.corrupt:
                self.corrupted += 1
                byte = (byte + int(self.rng.integers(1, 256))) % 256
            out.append(byte)
        return bytes(out)


class PtyEmulator:
    """A :class:`VirtualDogzilla` served on a pseudo-terminal by a background thread.

    Args:
        robot: the virtual robot (a fresh one by default).
        faults: fault injection (none by default).
        record_to: a text stream that receives one JSON line per received frame.

    Use ``with PtyEmulator() as emu:`` and open ``emu.path`` with the driver.
    """

    def __init__(
        self,
        robot: Optional[VirtualDogzilla] = None,
        faults: Optional[Faults] = None,
        record_to: Optional[IO[str]] = None,
    ) -> None:
        self.robot = robot if robot is not None else VirtualDogzilla()
        self.faults = faults if faults is not None else Faults()
        self._inject = _FaultInjector(self.faults)
        self._record_to = record_to
        self._parser = P.FrameParser()
        self._lock = threading.Lock()
        self._received: List[Received] = []
        self._outbox: List[Tuple[float, bytes]] = []
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._master = -1
        self._slave = -1
        self.path = ""
        self.silent = False  # set True to stop answering (tests, SIGUSR1)
        self.closed = False
        self.replies = 0
        self.overruns = 0
        self.t_start = 0.0
        self.silent_since: Optional[float] = None
        self.closed_at: Optional[float] = None

    # --- life cycle ---------------------------------------------------------------------
    def start(self) -> str:
        """Open the pty and start serving; returns the device path to open."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing, 8-bit clean
        tty.setraw(self._master)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.t_start = time.monotonic()
        self._thread = threading.Thread(target=self._serve, name="dogzilla-emulator", daemon=True)
        self._thread.start()
        return self.path

    def stop(self) -> None:
        """Stop serving and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_fds()

    def close_port(self) -> None:
        """Make the port disappear now (the driver's next read or write fails)."""
        with self._lock:
            self._close_fds()

    def _close_fds(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        if self._master >= 0 and self.closed_at is None:
            self.closed_at = time.monotonic()
        self._master = self._slave = -1
        self.closed = True

    def __enter__(self) -> PtyEmulator:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # --- what happened --------------------------------------------------------------------
    @property
    def received(self) -> List[Received]:
        """Every frame received so far (a copy), oldest first."""
        with self._lock:
            return list(self._received)

    def writes(self, address: Optional[int] = None) -> List[Received]:
        """Received write frames, optionally only those starting at ``address``."""
        return [
            r
            for r in self.received
            if r.frame.mode in P.WRITE_MODES and (address is None or r.frame.address == address)
        ]

    @property
    def parser_stats(self) -> P.ParserStats:
        """What the emulator's parser accepted and dropped."""
        return self._parser.stats

    @property
    def fault_counts(self) -> Tuple[int, int]:
        """(bytes dropped, bytes corrupted) by fault injection."""
        return self._inject.dropped, self._inject.corrupted

    def is_silent(self, now: Optional[float] = None) -> bool:
        """Whether the emulator is not answering at ``now``."""
        now = time.monotonic() if now is None else now
        f = self.faults
        silent = self.silent
        if f.silent_after_s is not None and now - self.t_start >= f.silent_after_s:
            silent = True
        if f.silent_file is not None and os.path.exists(f.silent_file):
            silent = True
        if silent and self.silent_since is None:
            self.silent_since = now
        return silent

    # --- the serving thread ---------------------------------------------------------------
    def _serve(self) -> None:
        last_rx = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            f = self.faults
            if f.close_after_s is not None and now - self.t_start >= f.close_after_s:
                self.close_port()
            master = self._master
            if master < 0:
                return
            due = [t for t, _ in self._outbox]
            timeout = max(0.0, min(due) - now) if due else 0.02
            try:
                readable, _, _ = select.select([master], [], [], timeout)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            if readable:
                try:
                    data = os.read(master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError:
                    return
                if data:
                    last_rx = now
                    self._on_bytes(data, now)
            elif self._parser.pending and now - last_rx > IDLE_RESYNC_S:
                for frame in self._parser.resync():
                    self._on_frame(frame, now)
            self._flush_outbox(time.monotonic())
            self.robot.tick()  # a simulated body keeps pace with the clock while idle

    def _on_bytes(self, data: bytes, now: float) -> None:
        if self.faults.apply_to in ("requests", "both"):
            data = self._inject.apply(data)
        for frame in self._parser.feed(data):
            self._on_frame(frame, now)

    def _on_frame(self, frame: P.Frame, now: float) -> None:
        silent = self.is_silent(now)
        entry = Received(now, frame, silent)
        with self._lock:
            self._received.append(entry)
        if self._record_to is not None:
            self._record_to.write(
                json.dumps(
                    {
                        "t": now,
                        "mode": frame.mode,
                        "address": frame.address,
                        "data": frame.data.hex(),
                        "silent": silent,
                    }
                )
                + "\n"
            )
            self._record_to.flush()
        if silent:
            return  # a silent robot neither answers nor acts
        reply = self.robot.handle(frame)
        if reply is not None:
            if self.faults.apply_to in ("replies", "both"):
                reply = self._inject.apply(reply)
            self._outbox.append((now + self.faults.delay_s, reply))

    def _flush_outbox(self, now: float) -> None:
        if not self._outbox:
            return
        ready = [item for item in self._outbox if item[0] <= now]
        self._outbox = [item for item in self._outbox if item[0] > now]
        for _, data in ready:
            try:
                os.write(self._master, data)
                self.replies += 1
            except BlockingIOError:
                self.overruns += 1  # nobody reads the port: the bytes are lost, as on a UART
            except OSError:
                return
