"""The pure limit checks and frame builders: vendor byte examples, messages from the limits."""

from __future__ import annotations

import numpy as np
import pytest

from dogzilla_gait.deploy.wire import frames
from dogzilla_gait.errors import SafetyError


def test_limit_messages_are_the_vendor_limits_in_words():
    # vendor LEG_LIMIT [35, 18, [75, 115]] mm and MOTOR_LIMIT (DOGZILLALib 2.0.7)
    assert frames.leg_limit_text() == "x ±35, y ±18, z 75-115 mm"
    assert frames.motor_limit_text() == (
        "shoulder in [-31, 31], thigh in [-66, 93], calf in [-73, 57] deg"
    )


def test_limit_messages_follow_the_constants(monkeypatch):
    narrower = np.array([[-20.0, 20.0], [-10.0, 10.0], [80.0, 110.0]])
    monkeypatch.setattr(frames, "LEG_LIMIT_MM", narrower)
    with pytest.raises(SafetyError) as info:
        frames.check_leg_positions(np.tile([0.0, 0.0, 79.0], (4, 1)))
    assert "not in [80, 110]" in info.value.cause
    assert info.value.fix == "keep feet within x ±20, y ±10, z 80-110 mm (leg frame)"


def test_stop_and_stand_frames_are_the_vendor_bytes():
    # DOGZILLALib stop(): write 0x30 = 128 -> 55 00 09 01 30 80 CHK 00 AA,
    # CHK = 255 - (9 + 1 + 0x30 + 0x80) % 256 = 0x45
    assert frames.stop_frames()[0].hex(" ") == "55 00 09 01 30 80 45 00 aa"
    assert frames.stand_frames()[0].hex(" ") == "55 00 09 01 5d 01 97 00 aa"


def test_single_motor_angle_out_of_limit_is_refused():
    with pytest.raises(SafetyError, match=r"motor 11 \(calf\) angle 60.0 deg not in \[-73, 57\]"):
        frames.check_motor_angle(11, 60.0)
    # calf 0 deg: int(255 / 130 * 73) = 143
    assert frames.check_motor_angle(11, 0.0) == 143
