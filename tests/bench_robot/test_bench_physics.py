"""The bench robot's physics against its own equations, measured in MuJoCo's motion.

Each test puts the robot on a stand with gravity off and one servo doing something
simple, then reads the motion MuJoCo produced: the numbers it is compared with are the
spec's (backlash gap, Coulomb and Stribeck friction, stall torque and no-load speed)
through the equations of docs/bench-robot.md, not the bench robot's own functions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from dogzilla_gait.bench_robot import servo  # noqa: E402
from dogzilla_gait.bench_robot.body import BenchBody  # noqa: E402
from dogzilla_gait.bench_robot.firmware import firmware_ik  # noqa: E402
from dogzilla_gait.bench_robot.spec import spec_from_mapping  # noqa: E402
from dogzilla_gait.policies.kinematics import DEFAULT_GEOMETRY, foot_positions, servo_to_joint  # noqa: E402

STEP_S = 0.001  # the bench robot's physics step


def on_a_stand(**fields) -> BenchBody:
    """A lifted bench robot of the default spec with ``fields`` changed, gravity off; every
    call steps all the time it is asked for (no real-time caps: these are not wire runs)."""
    body = BenchBody(
        spec_from_mapping(fields), lifted=True, max_catchup_s=10.0, max_step_wall_s=10.0
    )
    body.model.opt.gravity[:] = 0.0
    return body


def fl_shoulder_output(body: BenchBody) -> int:
    return body.model.body("FL_shoulder_output").id


def test_backlash_is_a_dead_zone_the_motor_crosses_on_reversal():
    gap = 0.02
    body = on_a_stand(backlash_rad=gap, deadband_rad=0.001, pwm_deadband=0.0, command_delay_s=0.0)
    link = fl_shoulder_output(body)
    motor_q, motor_v = body._motor_q[0], body._motor_v[0]
    gap_q, gap_v = body._gap_q[0], body._gap_v[0]
    stance = body._stance_deg.copy()
    rows = []
    t = 0.0

    def ramp(angle_of, duration_s):
        nonlocal t
        for k in range(int(round(duration_s / STEP_S))):
            # A bench rig's viscous load on the output (ground-relative), so that the output
            # stays where the motor left it; the FL shoulder turns about -x.
            speed = body.data.qvel[motor_v] + body.data.qvel[gap_v]
            body.data.xfrc_applied[link, 3:6] = [0.02 * speed, 0.0, 0.0]
            command = stance.copy()
            command[0, 0] = angle_of(k * STEP_S)
            t += STEP_S
            body.command_motors(command, t)
            rows.append((body.data.qpos[motor_q], body.data.qpos[motor_q] + body.data.qpos[gap_q]))

    ramp(lambda s: 0.0, 0.3)
    ramp(lambda s: 6.0 * s / 0.5, 0.5)  # shoulder servo 0 -> 6 deg, then back
    ramp(lambda s: 6.0 - 6.0 * s / 0.5, 0.5)
    motor, output = np.array(rows).T
    turn = int(np.argmax(motor))  # where the motor reverses
    moved = 0.001  # the output has started to move back once it is 1 mrad below
    start = turn + int(np.argmax(output[turn:] < output[turn] - moved))
    # Until then the motor has crossed the whole gap (plus the 1 mrad), the output stayed.
    assert motor[turn] - motor[start] == pytest.approx(gap + moved, abs=0.002)
    # While the motor turns back 90 % of the gap, the output wanders by a tenth of that.
    held = slice(turn, turn + int(np.argmax(motor[turn:] < motor[turn] - 0.9 * gap)))
    assert np.ptp(output[held]) < 0.1 * gap


def frictional_rig(**extra) -> BenchBody:
    """A stand whose servos only brake (no position loop): the FL shoulder pushed by hand."""
    return on_a_stand(
        coulomb_nm=0.02,
        stribeck_nm=0.02,
        stribeck_speed_radps=0.2,
        viscous_nms=0.01,
        kp_nm_per_rad=1e-6,
        kd_nms_per_rad=0.0,
        deadband_rad=0.2,
        pwm_deadband=0.5,
        sag_ohm=0.0,
        **extra,
    )


def push(body: BenchBody, torque_nm: float, duration_s: float, t_s: float) -> tuple:
    """Push the FL shoulder's output with ``torque_nm`` (its positive sense) each step;
    return the motor speeds (rad/s) and the end time."""
    link = fl_shoulder_output(body)
    speeds = []
    for _ in range(int(round(duration_s / STEP_S))):
        body.data.xfrc_applied[link, 3:6] = [-torque_nm, 0.0, 0.0]
        t_s += STEP_S
        body.advance(t_s)
        speeds.append(body.data.qvel[body._motor_v[0]])
    return np.array(speeds), t_s


def test_stribeck_breakaway_at_rest_exceeds_the_sliding_friction_at_speed():
    coulomb, stribeck = 0.02, 0.02
    body = frictional_rig()
    body.stand(0.0)
    body.advance(0.3)
    t = 0.3
    # Breakaway: a torque rising at 0.04 N·m/s; the shoulder stays put until it passes
    # Coulomb + Stribeck, then runs away (the friction falls as it speeds up).
    torques = np.arange(1, 1501) * 0.04 * STEP_S
    speeds = []
    for torque in torques:
        step_speeds, t = push(body, float(torque), STEP_S, t)
        speeds.append(step_speeds[0])
    still = np.abs(np.array(speeds)) < 0.05
    broke = int(np.flatnonzero(still)[-1]) + 1  # moving from here on
    assert torques[broke] == pytest.approx(coulomb + stribeck, abs=0.003)
    # Sliding: a steady 0.15 N·m from the far end; at the steady speed w the push balances
    # friction + viscous + the motor's braking back-EMF: 0.15 = F + (0.01 + 0.44/10.5) w.
    body = frictional_rig()
    body.stand(0.0)
    body.advance(0.3)
    body.data.qpos[body._motor_q[0]] = -0.45
    speeds, _ = push(body, 0.15, 0.25, 0.3)
    steady = float(np.mean(speeds[100:200]))
    sliding = 0.15 - (0.01 + 0.44 / 10.5) * steady
    assert sliding == pytest.approx(coulomb, abs=0.001)
    assert torques[broke] - sliding == pytest.approx(stribeck, abs=0.003)


@pytest.mark.parametrize("supply_v", [7.4, 6.66])
def test_full_duty_runs_at_the_speed_of_the_torque_speed_line(supply_v):
    # No load but friction: at full duty the calf settles where
    # stall (1 - w/w0) V/Vnom = coulomb + viscous w, i.e.
    # w = (stall V/Vnom - coulomb) / (stall V/Vnom / w0 + viscous).
    body = on_a_stand(sag_ohm=0.0, supply_v=supply_v, stribeck_nm=0.0, command_delay_s=0.0)
    stall = 0.44 * supply_v / 7.4
    expected = (stall - 0.0172) / (stall / 10.5 + 0.01)
    body.stand(0.0)
    body.advance(0.3)
    command = body._stance_deg.copy()
    command[0, 2] = 50.0  # the FL calf servo from its stance (11.5 deg) to 50 deg
    body.command_motors(command, 0.3)
    speeds = []
    for k in range(1, 300):
        body.advance(0.3 + k * STEP_S)
        speeds.append(abs(body.data.qvel[body._motor_v[2]]))
    assert max(speeds) == pytest.approx(expected, rel=0.01)


def test_torque_speed_line_and_supply_sag_by_hand():
    # stall 0.44 N·m, no-load 10.5 rad/s, at half the no-load speed, supply 6.66 of 7.4 V:
    # 0.44 * (1 - 0.5) * 0.9 = 0.198 N·m.
    torque = servo.motor_torque(
        np.array([1.0]), np.array([5.25]), 0.9, np.array([0.44]), np.array([10.5])
    )
    assert torque[0] == pytest.approx(0.198)
    # Reversing at full duty is held to the supply's stall torque (0.396 N·m here).
    torque = servo.motor_torque(
        np.array([-1.0]), np.array([5.25]), 0.9, np.array([0.44]), np.array([10.5])
    )
    assert torque[0] == pytest.approx(-0.396)
    # 12 servos at 0.22 N·m, 1.5 A at stall 0.44: 9 A through 0.2 ohm drops 1.8 V.
    volts, amps = servo.supply_voltage(
        7.4, 0.2, np.full(12, 0.22), np.full(12, 0.44), np.full(12, 1.5)
    )
    assert (volts, amps) == (pytest.approx(5.6), pytest.approx(9.0))


def test_friction_budget_by_hand():
    budget = servo.friction_budget(np.array([0.0, 0.2, 2.0]), 0.02, 0.01, 0.2)
    np.testing.assert_allclose(budget, [0.03, 0.02 + 0.01 / math.e, 0.02 + 0.01 * math.exp(-100)])


def test_the_feet_land_where_the_firmware_ik_aims_in_the_hidden_geometry():
    hidden = dict(body_length_m=0.154, body_width_m=0.043, l1_m=0.033, l2_m=0.058, l3_m=0.078)
    body = on_a_stand(deadband_rad=0.0005, backlash_rad=0.001, pwm_deadband=0.0, **hidden)
    feet_mm = np.array(
        [[20.0, 5.0, 100.0], [-15.0, -8.0, 110.0], [0.0, 10.0, 90.0], [25.0, 0.0, 105.0]]
    )
    body.stand(0.0)
    body.command_feet(feet_mm, 0.1)
    body.advance(1.5)
    # MuJoCo's foot sites, in each leg's vendor frame of the hidden geometry, by hand:
    # origin at (±L/2, ±(W/2 + l1), 0) from the base, z down, mm.
    base = body.base_position_m()
    sides, ends = np.array([1, -1, 1, -1]), np.array([1, 1, -1, -1])
    origin = np.stack([ends * 0.154 / 2, sides * (0.043 / 2 + 0.033), np.zeros(4)], axis=1)
    landed = (body.foot_positions_m() - base - origin) * 1000.0
    landed[:, 2] *= -1
    np.testing.assert_allclose(landed, feet_mm, atol=1.0)
    # The project's nominal geometry puts the same joint angles' feet elsewhere.
    q, _ = firmware_ik(feet_mm, **hidden)
    nominal = foot_positions(q, DEFAULT_GEOMETRY)
    assert np.abs(nominal - (origin + landed * [1, 1, -1] / 1000.0)).max() > 0.002


def test_servos_read_their_commands_while_their_zero_offsets_put_them_elsewhere():
    body = on_a_stand(zero_offset_deg=[2.0, -1.5, 3.0] * 4, deadband_rad=0.0005, backlash_rad=0.001)
    body.stand(0.0)
    body.advance(1.0)
    stance = body._stance_deg
    np.testing.assert_allclose(body.motor_angles_deg(1.0), stance, atol=0.15)
    # servo angle = joint-to-servo(true) + offset: the truth is the command less the offset.
    truth = servo_to_joint(stance - np.array([2.0, -1.5, 3.0]))
    np.testing.assert_allclose(body.output_angles_rad(), truth, atol=0.003)


def test_a_read_samples_the_angles_up_to_2_ms_before_it_was_asked():
    body = on_a_stand(sag_ohm=0.0, stribeck_nm=0.0, command_delay_s=0.0, zero_offset_deg=0.0)
    body.stand(0.0)
    body.advance(0.3)
    command = body._stance_deg.copy()
    command[0, 2] = 50.0
    body.command_motors(command, 0.3)
    body.advance(0.36)  # at full speed (about 9 rad/s) from here to 0.38 s
    lags = []
    for k in range(1, 20):
        t = 0.36 + k * STEP_S
        read = servo_to_joint(body.motor_angles_deg(t))[0, 2]
        now, speed = body.output_angles_rad()[0, 2], body.data.qvel[body._motor_v[2]]
        lags.append((now - read) / speed)  # > 0: the sample is older than the request
    lags = np.array(lags)
    assert lags.min() > -1e-4 and lags.max() < 0.0021
    assert lags.max() - lags.min() > 0.001  # random over the 2 ms, not a fixed delay
