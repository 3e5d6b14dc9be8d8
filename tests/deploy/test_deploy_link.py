"""The serial link against the emulator over a real pty (and loop://, spy://)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dogzilla_gait.deploy.wire import bytemaps, protocol, registers
from dogzilla_gait.deploy.wire.link import SerialLink
from dogzilla_gait.emulator.virtual_robot import VirtualDogzilla
from dogzilla_gait.errors import LinkError

# one byte step of each servo, deg (shoulder, thigh, calf): 62/255, 159/255, 130/255
SERVO_STEP = np.array([62, 159, 130]) / 255


@pytest.mark.realtime
def test_commands_are_paced_one_millisecond_apart(emulator):
    link = SerialLink(emulator.path)
    for _ in range(20):
        link.write(registers.STAND, b"\x01")
    times = [s.t for s in link.sent]
    link.close()
    # the vendor's 1 ms after every command; a lower bound: load only lengthens the gaps
    assert np.min(np.diff(times)) >= 0.001 - 1e-6


def test_reads_survive_five_percent_corrupted_bytes(make_emulator, capsys):
    emu = make_emulator(corrupt=0.05, seed=7)
    link = SerialLink(emu.path)
    t0 = time.monotonic()
    batteries = [link.read(registers.BATTERY, 1)[0] for _ in range(200)]
    angles = [bytemaps.decode_motor_angles(link.read(registers.MOTOR_ANGLE, 12)) for _ in range(50)]
    elapsed = time.monotonic() - t0
    stats = link.stats
    link.close()
    assert batteries == [80] * 200
    for a in angles:
        assert np.all(np.abs(a - [0.0, 48.0, 14.0]) <= SERVO_STEP / 2 + 1e-9)
    assert emu.fault_counts[1] > 0 and stats.retries > 0 and stats.reads_failed == 0
    with capsys.disabled():
        print(
            f"\n[5% corrupted reply bytes] 250 reads: {stats.retries} retries, "
            f"{stats.retries / 250:.2f} per read, {elapsed:.2f} s"
        )


def test_loop_and_spy_urls(emulator, tmp_path):
    link = SerialLink("loop://", timeout_s=0.02, retries=0)
    link.write(
        registers.STAND, b"\x01"
    )  # loop:// echoes the frame back; a read never gets a 0x12 reply
    with pytest.raises(LinkError, match="loop://"):
        link.read(registers.BATTERY, 1)
    link.close()
    log = tmp_path / "spy.txt"
    link = SerialLink(f"spy://{emulator.path}?file={log}")
    assert link.read(registers.BATTERY, 1)[0] == 80
    link.close()
    assert log.read_text().strip()


class LongReplies(VirtualDogzilla):
    """Answers a 12-byte read with 15 bytes, as one project saw a real S1 do."""

    def handle(self, frame):
        if frame.mode == protocol.MODE_READ and frame.address == registers.MOTOR_ANGLE:
            return protocol.encode_reply(frame.address, bytes([0x80] * 12) + b"\x01\x02\x03")
        return super().handle(frame)


def test_replies_are_parsed_by_their_length_not_by_the_count_asked(make_emulator):
    emu = make_emulator(LongReplies())
    link = SerialLink(emu.path)
    assert link.read(registers.MOTOR_ANGLE, 12) == bytes([0x80] * 12) + b"\x01\x02\x03"
    angles = bytemaps.decode_motor_angles(link.read(registers.MOTOR_ANGLE, 12))
    assert link.stats.retries == 0
    link.close()
    # byte 0x80 = 128: centre of its bin, (128.5) / 255 * span + lo
    expected = [(128.5 / 255 * 62) - 31, (128.5 / 255 * 159) - 66, (128.5 / 255 * 130) - 73]
    np.testing.assert_allclose(angles, np.tile(expected, (4, 1)))
