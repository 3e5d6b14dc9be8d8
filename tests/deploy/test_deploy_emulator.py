"""The emulator as the vendor library sees it, its faults, and the body-backend seam."""

from __future__ import annotations

import os
import time

import pytest
import serial

from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.emulator.pty_emulator import Faults
from dogzilla_gait.emulator.virtual_robot import KinematicBody, VirtualDogzilla, make_body
from dogzilla_gait.errors import ConfigError

HEX = bytes.fromhex


def vendor_exchange(port: serial.Serial, request: bytes, wait_s: float = 0.05) -> bytes:
    """What DOGZILLALib does: flush, write, sleep 50 ms, read what is waiting."""
    port.reset_input_buffer()
    port.write(request)
    time.sleep(wait_s)
    return port.read(port.in_waiting)


@pytest.fixture
def raw(emulator):
    port = serial.Serial(emulator.path, 115200, timeout=0.5)
    yield port
    port.close()


@pytest.mark.realtime
def test_answers_the_vendor_library_byte_for_byte(emulator, raw):
    # motor angles all 0x80, written one byte per frame as DOGZILLALib does (mode 0x01)
    for i in range(12):
        raw.write(protocol.encode_write(0x50 + i, b"\x80"))
        time.sleep(0.002)
    # each reply must be waiting after the vendor's 50 ms; the in-process emulator replies at
    # once, so only its thread's wake-up under load counts against the 50 ms
    reply = vendor_exchange(raw, HEX("55 00 09 02 50 0C 98 00 AA"))
    assert reply == HEX("55 00 14 12 50" + " 80" * 12 + " 89 00 AA")  # the vendor's vector
    # battery: LEN 9, data 80 (0x50), CHK = 255 - (9 + 0x12 + 1 + 80) % 256 = 0x93
    assert vendor_exchange(raw, HEX("55 00 09 02 01 01 F2 00 AA")) == HEX(
        "55 00 09 12 01 50 93 00 AA"
    )
    for address in (registers.IMU_ROLL, registers.IMU_PITCH, registers.IMU_YAW):
        frames = protocol.parse_frames(vendor_exchange(raw, protocol.encode_read(address, 4)))
        assert frames == [protocol.Frame(protocol.MODE_REPLY, address, b"\0\0\0\0")]
    frames = protocol.parse_frames(
        vendor_exchange(raw, protocol.encode_read(registers.FIRMWARE_VERSION, 10))
    )
    assert bytemaps.decode_firmware(frames[0].data) == "EMU-0.1"
    frames = protocol.parse_frames(
        vendor_exchange(raw, protocol.encode_read(registers.IMU_RAW, 24))
    )
    assert len(frames[0].data) == 24


@pytest.mark.realtime
def test_pdf_write_mode_is_accepted_too(emulator, raw):
    raw.write(protocol.encode_write(registers.VX, [200], mode=protocol.MODE_WRITE_PDF))
    time.sleep(0.05)
    # applied within 50 ms, the vendor's wait: only the emulator thread's wake-up counts
    assert emulator.robot.memory[registers.VX] == 200


@pytest.mark.realtime
def test_records_frames_with_timestamps(emulator, raw):
    t0 = time.monotonic()
    raw.write(protocol.encode_write(registers.STAND, [1]))
    time.sleep(0.05)
    raw.write(protocol.encode_write(registers.VX, [128]))
    time.sleep(0.05)
    got = emulator.received
    assert [r.frame.address for r in got] == [registers.STAND, registers.VX]
    assert t0 <= got[0].t < got[1].t
    # the stamps are arrival times, 50 ms apart; the sleep's overshoot and the thread's wake-up
    # under load (14 ms late was seen at load 9: deploy README, "Link loss") get 30 ms
    assert got[1].t - got[0].t == pytest.approx(0.05, abs=0.03)


@pytest.mark.realtime
def test_corruption_is_seeded_and_delay_applies(make_emulator):
    counts = []
    for _ in range(2):
        emu = make_emulator(corrupt=0.2, seed=11)
        port = serial.Serial(emu.path, 115200, timeout=0.2)
        # every reply within the 10 ms wait, or the runs' replies differ: a thread wake-up
        # 10 ms late under load fails it (the tightest window here)
        replies = [
            vendor_exchange(port, protocol.encode_read(registers.BATTERY, 1), 0.01)
            for _ in range(20)
        ]
        port.close()
        counts.append((emu.fault_counts, replies))
    assert counts[0] == counts[1]  # same seed, same faults
    assert counts[0][0][1] > 0
    slow = make_emulator(delay_s=0.08)
    port = serial.Serial(slow.path, 115200, timeout=0.3)
    t0 = time.monotonic()
    port.write(protocol.encode_read(registers.BATTERY, 1))
    reply = port.read(9)
    port.close()
    # the reply waits out the 80 ms delay; a lower bound: load only makes it later
    assert len(reply) == 9 and time.monotonic() - t0 >= 0.075


@pytest.mark.realtime
def test_goes_silent_after_a_time_or_on_a_file(make_emulator, tmp_path):
    # the first exchange (port open, 20 ms wait) within 0.1 s of the start, and every reply
    # within a 20 ms wait: the emulator replies at once, only its thread's wake-up counts
    emu = make_emulator(silent_after_s=0.1)
    port = serial.Serial(emu.path, 115200, timeout=0.05)
    assert vendor_exchange(port, protocol.encode_read(registers.BATTERY, 1), 0.02)
    time.sleep(0.1)
    assert vendor_exchange(port, protocol.encode_read(registers.BATTERY, 1), 0.02) == b""
    port.close()
    flag = tmp_path / "silent"
    emu = make_emulator(silent_file=str(flag))
    port = serial.Serial(emu.path, 115200, timeout=0.05)
    assert vendor_exchange(port, protocol.encode_read(registers.BATTERY, 1), 0.02)
    flag.touch()
    assert vendor_exchange(port, protocol.encode_read(registers.BATTERY, 1), 0.02) == b""
    assert emu.received[-1].silent
    os.unlink(flag)
    assert vendor_exchange(port, protocol.encode_read(registers.BATTERY, 1), 0.02)
    port.close()


@pytest.mark.realtime
def test_close_after_makes_the_port_disappear(make_emulator):
    # the port opens within 50 ms of the start (a few syscalls), and is gone 100 ms later
    emu = make_emulator(close_after_s=0.05)
    port = serial.Serial(emu.path, 115200, timeout=0.05)
    time.sleep(0.15)
    with pytest.raises(serial.SerialException):
        port.write(protocol.encode_read(registers.BATTERY, 1))
        port.read(9)
    port.close()
    assert emu.closed


def test_faults_and_bodies_are_validated():
    with pytest.raises(ConfigError):
        Faults(corrupt=1.5)
    with pytest.raises(ConfigError):
        Faults(apply_to="sideways")
    with pytest.raises(ConfigError, match="unknown body"):
        make_body("hydraulic")
    assert VirtualDogzilla(make_body("kinematic")).battery == 80


def test_sim_backend_is_handed_in_never_imported():
    with pytest.raises(ConfigError, match="no simulated body was handed"):
        make_body("sim")
    body = KinematicBody()
    assert make_body("sim", sim_body=lambda **_: body) is body  # the MuJoCo body: test_deploy_sim
