"""The value <-> byte maps and the wire order, against the vendor's numbers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dogzilla_gait.deploy.wire import bytemaps

HEX = bytes.fromhex


def test_standing_pose_reply_decodes_like_the_vendor_library():
    # A real S1 standing (github TheQtCompanyRnD/dogzilla): bytes and read_motor's output
    # [18.25, 40.0, 0.12, 17.24, 40.62, -0.12, 18.76, 46.24, 0.85, 18.76, 46.24, -0.12]
    data = HEX("B3 AA 80 B1 AB 7F B4 B4 83 B4 B4 7F")
    angles = np.round(bytemaps.decode_motor_angles(data, vendor=True), 2)
    # LEGS order FL (vendor 1), FR (2), RL (4), RR (3); joints shoulder, thigh, calf
    expected = [[0.12, 40.0, 18.25], [-0.12, 40.62, 17.24], [-0.12, 46.24, 18.76],
                [0.85, 46.24, 18.76]]  # fmt: skip
    np.testing.assert_allclose(angles, expected, atol=1e-9)


# --- conversions, hand-computed ---------------------------------------------------------------
@pytest.mark.parametrize(
    "scale, value, byte",
    [
        (bytemaps.SymmetricScale(35.0), 0.0, 128),
        (bytemaps.SymmetricScale(35.0), 17.5, 192),
        (bytemaps.SymmetricScale(35.0), -17.5, 64),
        (bytemaps.SymmetricScale(35.0), 10.0, 164),  # int(164.57)
        (bytemaps.SymmetricScale(35.0), 34.99, 255),  # int(255.96): truncation
        (bytemaps.SymmetricScale(35.0), -34.99, 0),
        (bytemaps.SymmetricScale(35.0), 40.0, 255),  # clamped
        (bytemaps.SymmetricScale(35.0), -40.0, 0),
        (bytemaps.RangeScale(75.0, 115.0), 105.0, 191),  # int(191.25)
        (bytemaps.RangeScale(75.0, 115.0), 105.1, 191),  # int(191.89): truncates, never rounds
        (bytemaps.RangeScale(75.0, 115.0), 114.99, 254),
        (bytemaps.RangeScale(75.0, 115.0), 115.0, 255),
        (bytemaps.RangeScale(75.0, 115.0), 70.0, 0),
        (bytemaps.MOTOR_SCALES[2], 0.0, 143),  # calf [-73, 57]: int(143.19)
        (bytemaps.MOTOR_SCALES[1], 0.0, 105),  # thigh [-66, 93]: int(105.85)
        (bytemaps.MOTOR_SCALES[0], 0.0, 127),  # shoulder [-31, 31]: int(127.5)
        (bytemaps.MARK_TIME_SCALE, 10.0, 1),  # vendor mode=1: the minimum byte is 1
        (bytemaps.MARK_TIME_SCALE, 5.0, 1),
        (bytemaps.VX_SCALE, 10.0, 179),  # int(128 + 51.2)
    ],
)
def test_value_to_byte_like_the_vendor(scale, value, byte):
    assert scale.to_byte(value) == byte
    assert int(scale.to_bytes(np.array([value]))[0]) == byte


def test_vendor_ways_back_and_the_project_inverse():
    calf = bytemaps.MOTOR_SCALES[2]
    assert calf.to_value_vendor(143) == pytest.approx(143 / 255 * 130 - 73)  # -0.098
    # the vendor's range inverse loses a byte in floating point (calf byte 2 -> 1)
    assert calf.to_byte(calf.to_value_vendor(2)) == 1
    assert calf.to_byte(calf.to_value(2)) == 2
    x = bytemaps.SymmetricScale(35.0)
    assert x.to_value_vendor(192) == pytest.approx(64 / 255 * 35)  # 8.78: half the scale
    assert x.to_value(192) == pytest.approx(64.5 * 35 / 128)  # 17.64, 0.14 from 17.5


ALL_SCALES = [
    *bytemaps.LEG_SCALES,
    *bytemaps.MOTOR_SCALES,
    bytemaps.VX_SCALE,
    bytemaps.VY_SCALE,
    bytemaps.VYAW_SCALE,
    *bytemaps.TRANSLATION_SCALES,
    *bytemaps.ATTITUDE_SCALES,
    bytemaps.MARK_TIME_SCALE,
    bytemaps.PERIOD_SCALE,
]


@pytest.mark.parametrize("scale", ALL_SCALES, ids=repr)
def test_every_byte_survives_value_and_back(scale):
    for byte in range(scale.min_byte, 256):
        assert scale.to_byte(scale.to_value(byte)) == byte


@pytest.mark.parametrize("scale", ALL_SCALES, ids=repr)
@given(u=st.floats(0.0, 1.0, exclude_max=True))
@settings(max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_value_round_trip_within_half_a_step(scale, u):
    if isinstance(scale, bytemaps.SymmetricScale):
        lo, hi, step = -scale.limit, scale.limit, scale.limit / 128
    else:
        lo, hi, step = scale.lo, scale.hi, (scale.hi - scale.lo) / 255
    value = lo + u * (hi - lo)
    byte = scale.to_byte(value)
    if byte == scale.min_byte == 1:
        return  # the vendor's mode=1 folds the lowest bin into byte 1
    assert abs(scale.to_value(byte) - value) <= step / 2 + 1e-9


def test_imu_float_and_firmware():
    assert bytemaps.encode_float(1.5) == HEX("00 00 C0 3F")  # IEEE 754 0x3FC00000, little-endian
    assert bytemaps.decode_float(HEX("00 00 C0 3F")) == 1.5
    assert bytemaps.decode_firmware(b"\x00\x00EMU-0.1\x00") == "EMU-0.1"


def test_leg_and_motor_wire_order():
    # LEGS order FL, FR, RL, RR -> vendor slots 1 LF, 2 RF, 3 RR, 4 LR
    feet = np.array([[0, 0, 75], [0, 0, 115], [35, 0, 95], [-35, 0, 95]], dtype=float)
    z95 = int(255 / 40 * 20)  # 127
    expected = bytes([128, 128, 0, 128, 128, 255, 0, 128, z95, 255, 128, z95])
    assert bytemaps.encode_leg_positions(feet) == expected
    decoded = bytemaps.decode_leg_positions(expected)
    assert np.all(np.abs(decoded[:, 2] - feet[:, 2]) <= 40 / 255)
    assert [bytemaps.motor_address(m) for m in (11, 12, 13, 21, 33, 43)] == [
        0x50, 0x51, 0x52, 0x53, 0x58, 0x5B]  # fmt: skip
    servo = np.zeros((4, 3))
    servo[0] = [31.0, 93.0, 57.0]  # FL shoulder, thigh, calf at their maxima
    data = bytemaps.encode_motor_angles(servo)
    assert data[0:3] == bytes([255, 255, 255])  # motors 11 (calf), 12, 13 at 0x50..0x52
    assert data[3:6] == bytes([143, 105, 127])  # FR at zero
