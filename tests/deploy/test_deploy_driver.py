"""Driver against the emulator over a real pty (and socket://): typed commands and ways out."""

from __future__ import annotations

import os
import signal
import socket
import threading
import time

import numpy as np
import pytest
from conftest import settle

from dogzilla_gait.deploy.wire import protocol, registers
from dogzilla_gait.deploy.wire.driver import Dogzilla
from dogzilla_gait.emulator.virtual_robot import KinematicBody, VirtualDogzilla
from dogzilla_gait.errors import LinkError, SafetyError

STOP_AND_STAND = [(registers.VX, b"\x80"), (registers.VY, b"\x80"), (registers.MARK_TIME, b"\x00"),
                  (registers.VYAW, b"\x80"), (registers.STAND, b"\x01")]  # fmt: skip
# one byte step of each servo, deg (shoulder, thigh, calf): 62/255, 159/255, 130/255
SERVO_STEP = np.array([62, 159, 130]) / 255


def last_writes(emu, n=5):
    return [(r.frame.address, r.frame.data) for r in emu.writes()[-n:]]


class TiltedBody(KinematicBody):
    """A body whose IMU reads a known attitude (exercises the backend seam)."""

    def imu_deg(self, t_s):
        return (1.5, -2.25, 30.0)


def test_reads_battery_firmware_status_angles_and_imu(make_emulator):
    emu = make_emulator(VirtualDogzilla(TiltedBody(), battery=63))
    with Dogzilla(emu.path) as dog:
        assert dog.read_battery() == 63
        assert dog.read_firmware() == "EMU-0.1"
        assert dog.read_status() == 0
        assert tuple(dog.read_imu()) == (1.5, -2.25, 30.0)  # exact in float32
        # standing: the vendor reset pose, shoulder 0, thigh 48, calf 14 deg
        angles = dog.read_motor_angles()
        assert angles.shape == (4, 3)
        assert np.all(np.abs(angles - [0.0, 48.0, 14.0]) <= SERVO_STEP / 2 + 1e-9)


def test_writes_are_applied(emulator):
    robot = emulator.robot
    with Dogzilla(emulator.path) as dog:
        feet = np.array([[10, 5, 100], [-10, -5, 90], [0, 18, 75], [35, -18, 115]], float)
        dog.write_leg_positions(feet)
        settle(emulator, len(dog.sent))
        # hand-encoded: x 128 + 128 x / 35, y 128 + 128 y / 18, z 255 (z - 75) / 40
        fl = [int(128 + 128 * 10 / 35), int(128 + 128 * 5 / 18), int(255 / 40 * 25)]
        assert list(robot.memory[0x40:0x43]) == fl
        assert list(robot.memory[0x49:0x4C]) == [128, 255, 0]  # RL is vendor leg 4
        assert np.all(np.abs(robot.leg_positions_mm() - feet) <= [35 / 256, 18 / 256, 20 / 255])

        servo = np.array([[10.0, 30.0, 20.0], [-10.0, 60.0, -20.0], [0, 0, 0], [31, 93, 57]])
        dog.write_motor_angles(servo)
        back = dog.read_motor_angles()
        assert np.all(np.abs(back - servo) <= SERVO_STEP / 2 + 1e-9)

        dog.set_body_speed(vx=10.0)
        dog.set_motor_speed(200)
        dog.unload_motors("FR")
        settle(emulator, len(dog.sent))
        assert robot.memory[registers.VX] == 179 and robot.memory[registers.VY] == 128
        assert robot.memory[registers.MOTOR_SPEED] == 200
        assert robot.loaded == [True, False, True, True]  # FR is vendor leg 2
        dog.load_motors()
        dog.stand()
        dog.reset()
        settle(emulator, len(dog.sent))
    assert robot.loaded == [True] * 4
    assert robot.stand_count >= 1
    assert robot.memory[registers.ACTION] == 255 and robot.memory[registers.VX] == 128


@pytest.mark.realtime
def test_per_byte_mode_sends_one_frame_per_byte(emulator):
    with Dogzilla(emulator.path, per_byte=True, handle_signals=False) as dog:
        dog.write_leg_positions(np.tile([0.0, 0.0, 105.0], (4, 1)))
        settle(emulator, len(dog.sent))
        frames = emulator.writes()
        sent_t = [s.t for s in dog.sent]
    assert [(r.frame.address, len(r.frame.data)) for r in frames[:12]] == [
        (0x40 + i, 1) for i in range(12)
    ]
    # at least 1 ms between commands (measured where they leave: the receiving thread may
    # read two frames at once); a lower bound: load only lengthens the gaps
    assert np.min(np.diff(sent_t[:12])) >= 0.001 - 1e-6


def test_out_of_limit_commands_send_nothing(emulator):
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        sent = dog.stats.bytes_sent
        with pytest.raises(SafetyError, match=r"FL z = 116.00 mm"):
            dog.write_leg_positions(np.tile([0.0, 0.0, 116.0], (4, 1)))
        with pytest.raises(SafetyError, match="calf"):
            dog.write_motor(11, 60.0)  # calf limit 57
        with pytest.raises(SafetyError, match="shoulder"):
            dog.write_motor_angles(np.tile([32.0, 0.0, 0.0], (4, 1)))
        with pytest.raises(SafetyError):
            dog.write_leg_positions(np.tile([np.nan, 0.0, 100.0], (4, 1)))
        with pytest.raises(SafetyError):
            dog.set_body_speed(vx=30.0)
        assert dog.stats.bytes_sent == sent == 0
        time.sleep(0.05)
        assert emulator.received == []


def test_exception_inside_the_context_stops_and_stands(emulator):
    with pytest.raises(RuntimeError):
        with Dogzilla(emulator.path) as dog:
            dog.write_leg_positions(np.tile([5.0, 0.0, 100.0], (4, 1)))
            raise RuntimeError("boom")
    settle(emulator, len(dog.sent))
    assert last_writes(emulator) == STOP_AND_STAND
    assert not dog.is_open


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_and_stands(emulator, sig):
    with pytest.raises(KeyboardInterrupt):
        with Dogzilla(emulator.path) as dog:
            dog.write_leg_positions(np.tile([5.0, 0.0, 100.0], (4, 1)))
            os.kill(os.getpid(), sig)
            time.sleep(1.0)  # interrupted by the signal
            pytest.fail("the signal did not interrupt")
    settle(emulator, len(dog.sent))
    assert last_writes(emulator) == STOP_AND_STAND
    assert signal.getsignal(sig) is not dog._on_signal  # handlers restored


def test_a_signal_during_a_write_is_deferred_until_the_frame_is_complete(emulator):
    with Dogzilla(emulator.path, handle_signals=False) as dog:
        dog._in_write = True
        dog._on_signal(signal.SIGINT, None)  # no exception while a frame is on its way
        dog._in_write = False
        with pytest.raises(KeyboardInterrupt):
            dog.stand()  # the frame goes out whole, then the interrupt is raised
    settle(emulator, len(dog.sent))
    assert [r.frame for r in emulator.writes()][0] == protocol.Frame(
        protocol.MODE_WRITE, registers.STAND, b"\x01"
    )
    assert last_writes(emulator) == STOP_AND_STAND


@pytest.mark.realtime
def test_silent_robot_and_missing_port_raise_link_error_naming_the_port(emulator):
    with pytest.raises(LinkError, match="/dev/does-not-exist"):
        Dogzilla("/dev/does-not-exist")
    dog = Dogzilla(emulator.path, timeout_s=0.02, retries=1, handle_signals=False)
    emulator.silent = True
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=emulator.path) as info:
        dog.read_battery()
    assert "no reply within 20 ms" in info.value.cause
    # a silent robot costs the attempts' timeouts, no more: 5x the 40 ms of the 2 attempts
    assert time.monotonic() - t0 < 0.2  # bounded: 2 attempts of 20 ms
    emulator.silent = False
    assert dog.read_battery() == 80  # the in-process emulator replies at once: 2 x 20 ms for it
    emulator.close_port()
    with pytest.raises(LinkError, match="failed") as info:
        dog.read_battery()
    assert emulator.path in info.value.cause
    assert dog.safe_stop()[0] is False  # never raises
    dog.close()


def test_socket_url(tmp_path):
    robot = VirtualDogzilla(battery=42)
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)

    def serve():
        conn, _ = server.accept()
        parser = protocol.FrameParser()
        with conn:
            while True:
                data = conn.recv(256)
                if not data:
                    return
                for frame in parser.feed(data):
                    reply = robot.handle(frame)
                    if reply:
                        conn.sendall(reply)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    port = server.getsockname()[1]
    with Dogzilla(f"socket://127.0.0.1:{port}", handle_signals=False) as dog:
        assert dog.read_battery() == 42
        dog.write_leg_positions(np.tile([0.0, 0.0, 105.0], (4, 1)))
    thread.join(timeout=2)
    server.close()
    assert robot.stand_count == 1  # the exit path's stand arrived
