"""Disturbed worlds: each disturbance does what it says, measured by MuJoCo's own numbers."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from dogzilla_gait.envs import constants, randomization
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv
from dogzilla_gait.errors import ConfigError

NONE = randomization.DisturbanceRanges.none()


def _env_in(ranges, **kwargs):
    e = DogzillaResidualEnv(disturb=True, disturbances=ranges, **kwargs)
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("pitch, roll", [(6.0, 0.0), (-6.0, 0.0), (0.0, 6.0), (4.0, -5.0)])
def test_slope_tilts_gravity_by_the_gradient_angles(pitch, roll):
    e = _env_in(NONE.replace(slope_pitch_deg=(pitch, pitch), slope_roll_deg=(roll, roll)))
    g = e.model.opt.gravity
    assert np.linalg.norm(g) == pytest.approx(9.81)
    # The angle of gravity in the x-z and y-z planes is the floor's gradient angle.
    assert math.degrees(math.atan2(-g[0], -g[2])) == pytest.approx(pitch)
    assert math.degrees(math.atan2(-g[1], -g[2])) == pytest.approx(roll)


def test_standing_on_a_slope_the_imu_reads_the_accelerometers_pitch():
    """The observed attitude is against gravity, as MuJoCo's accelerometer measures it."""
    e = _env_in(NONE.replace(slope_pitch_deg=(6.0, 6.0)))
    acc = e._ids.sensor(e.data, "imu_acc")  # specific force at rest: 'up' in the IMU frame
    pitch_acc = math.degrees(math.atan2(-acc[0], math.hypot(acc[1], acc[2])))
    roll_acc = math.degrees(math.atan2(acc[1], acc[2]))
    reading = e._reading()
    assert reading[1] == pytest.approx(pitch_acc, abs=0.2)
    assert reading[0] == pytest.approx(roll_acc, abs=0.2)
    assert abs(reading[1]) == pytest.approx(6.0, abs=1.5)  # the body lies along the floor


def test_walking_uphill_is_slower_than_on_the_flat():
    def speed(world):
        e = DogzillaResidualEnv(max_duration_s=3.0)
        e.reset(seed=0, options={"world": world})
        out = []
        for _ in range(e.max_ticks):
            *_, info = e.step(np.zeros(13))
            out.append(info["speed_mps"])
        return np.mean(out[len(out) // 2 :])

    # the slope's pull, sin 6 deg = 10 % of the weight, costs speed; how much depends on the
    # gait (8 % for today's fast table's trot, 0.0804 against 0.0875 m/s)
    assert speed("uphill-6deg") < 0.95 * speed("flat")


def test_payload_adds_its_mass_and_moves_the_centre_of_mass():
    m_kg, offset = 0.150, np.array([0.030, -0.010, 0.050])
    ranges = NONE.replace(
        payload_kg=(m_kg, m_kg),
        payload_offset_x_mm=(30.0, 30.0),
        payload_offset_y_mm=(-10.0, -10.0),
        payload_offset_z_mm=(50.0, 50.0),
    )
    plain = DogzillaResidualEnv()
    plain.reset(seed=0)
    loaded = _env_in(ranges)
    mass0 = mujoco.mj_getTotalmass(plain.model)
    assert mujoco.mj_getTotalmass(loaded.model) == pytest.approx(mass0 + m_kg)
    # Same pose: the centre of mass moves by m·(payload position - old COM) / (M + m).
    data0 = mujoco.MjData(plain.model)
    data1 = mujoco.MjData(loaded.model)
    for model, data in ((plain.model, data0), (loaded.model, data1)):
        mujoco.mj_resetDataKeyframe(model, data, 0)
        mujoco.mj_forward(model, data)
    base = plain.sim.base_body_id
    at = data1.xpos[base] + data1.xmat[base].reshape(3, 3) @ offset
    expected = (mass0 * data0.subtree_com[0] + m_kg * at) / (mass0 + m_kg)
    np.testing.assert_allclose(data1.subtree_com[0], expected, atol=1e-9)


def test_floor_friction_rules_the_foot_contacts():
    e = _env_in(NONE.replace(floor_friction=(0.4, 0.4)))
    ids = e.world_ids
    assert np.all(e.model.geom_friction[ids.foot_geoms, 0] > 0.4)  # the feet would win by max
    contacts = [
        e.data.contact[i] for i in range(e.data.ncon) if ids.floor_geom in e.data.contact[i].geom
    ]
    assert contacts
    for c in contacts:
        assert c.friction[0] == pytest.approx(0.4)


def test_battery_sag_shrinks_the_force_limit_and_the_servos_feel_it():
    nominal = DogzillaResidualEnv()
    e = _env_in(NONE.replace(battery_sag=(0.15, 0.15)))
    np.testing.assert_allclose(
        e.model.actuator_forcerange, 0.85 * nominal.nominal_model.actuator_forcerange
    )
    # Commanded far off, every servo pushes at (and not beyond) its reduced limit.
    e.data.ctrl[:] = e.data.qpos[7:] + 1.0
    mujoco.mj_step(e.model, e.data)
    limit = 0.85 * nominal.nominal_model.actuator_forcerange[:, 1]
    np.testing.assert_allclose(np.abs(e.data.actuator_force), limit, rtol=1e-9)


def test_a_push_changes_the_robots_momentum_by_its_impulse():
    e = DogzillaResidualEnv()
    e.reset(seed=0)

    def momentum():
        mujoco.mj_forward(e.model, e.data)
        mujoco.mj_subtreeVel(e.model, e.data)
        return e.data.subtree_linvel[0] * e.model.body_subtreemass[0]

    before = momentum()
    e.apply_push(0.08, -0.05)
    np.testing.assert_allclose(momentum() - before, [0.08, -0.05, 0.0], atol=1e-12)


def test_pushes_fall_on_ticks_at_the_drawn_interval():
    ranges = NONE.replace(push_impulse_ns=(0.1, 0.1), push_interval_s=(0.5, 0.5))
    world = randomization.draw_world(ranges, np.random.default_rng(0), 0.02, 2.2)
    assert [p[0] for p in world.pushes] == [25, 50, 75, 100]
    assert all(math.hypot(p[1], p[2]) == pytest.approx(0.1) for p in world.pushes)


def test_latency_delays_the_commands_by_its_physics_steps():
    e = DogzillaResidualEnv()
    e.reset(seed=0, options={"world": "latency-100ms"})
    home = e.sim.home_ctrl
    applied = []
    for _ in range(8):
        e.step(np.ones(13))
        applied.append(e.last_rollout["ctrl"])
    applied = np.concatenate(applied)
    first_new = int(np.flatnonzero(np.any(np.abs(applied - home) > 1e-12, axis=1))[0])
    assert first_new == round(0.100 / e.dt)  # 100 ms of 2 ms steps


def test_held_out_worlds_are_fixed_by_name_whatever_the_episode_seed():
    names = [w.name for w in randomization.HELD_OUT_WORLDS]
    assert len(set(names)) == len(names) and "flat" in names
    e = DogzillaResidualEnv()
    _, first = e.reset(seed=1, options={"world": "mixed-1"})
    _, again = e.reset(seed=2, options={"world": "mixed-1"})
    _, other = e.reset(seed=1, options={"world": "mixed-2"})
    assert first["world"] == again["world"] and first["world"] != other["world"]
    with pytest.raises(ConfigError):
        e.reset(options={"world": "moon"})


def test_draws_stay_inside_the_ranges():
    ranges = randomization.DisturbanceRanges()
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = randomization.draw_world(ranges, rng, 0.02, 8.0)
        assert -6 <= w.slope_pitch_deg <= 6 and -6 <= w.slope_roll_deg <= 6
        assert 0 <= w.payload_kg <= 0.150 and 0.4 <= w.floor_friction <= 1.2
        assert 0 <= w.battery_sag <= 0.15 and 0.040 <= w.latency_s <= 0.100


@pytest.mark.parametrize(
    "changes",
    [
        {"slope_pitch_deg": (-25.0, 0.0)},
        {"floor_friction": (1.0, 0.5)},
        {"battery_sag": (0.0, 0.6)},
        {"payload_kg": (0.0, "x")},
    ],
)
def test_bad_ranges_are_refused(changes):
    with pytest.raises(ConfigError):
        randomization.DisturbanceRanges().replace(**changes)


# ---- DogzillaGait-v1 in the same disturbed worlds -------------------------------------
def test_the_gait_env_runs_in_the_residual_envs_held_out_world():
    """``disturbances=NAME`` gives DogzillaGait-v1 the world the residual env draws by name:
    the same values, and the same physics MuJoCo is handed (gravity, mass, floor, forces)."""
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

    g = DogzillaGaitEnv(disturbances="uphill-pushes")
    g.reset(seed=5)
    r = DogzillaResidualEnv()
    _, info = r.reset(seed=9, options={"world": "uphill-pushes"})
    mine, theirs = g.world.to_dict(), dict(info["world"])
    pushes = theirs.pop("pushes")  # drawn up to each env's longest episode (v1's is longer)
    assert mine.pop("pushes")[: len(pushes)] == pushes and mine == theirs
    np.testing.assert_allclose(g.model.opt.gravity, r.model.opt.gravity)
    assert mujoco.mj_getTotalmass(g.model) == pytest.approx(mujoco.mj_getTotalmass(r.model))
    np.testing.assert_allclose(g.model.actuator_forcerange, r.model.actuator_forcerange)
    floor_geom = randomization.WorldIds.lookup(g.model).floor_geom
    floor = [c for c in g.data.contact[: g.data.ncon] if floor_geom in c.geom]
    assert floor and all(c.friction[0] == pytest.approx(0.4) for c in floor)


def test_the_gait_env_gives_each_push_at_the_start_of_its_cycle():
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

    ranges = NONE.replace(push_impulse_ns=(0.3, 0.3), push_interval_s=(0.9, 0.9))
    e = DogzillaGaitEnv(disturbances=ranges, period_s=0.6)
    e.reset(seed=0)
    ticks = [p[0] for p in e.world.pushes]
    assert ticks[:3] == [45, 90, 135]  # 0.9 s apart on 20 ms ticks
    base = e.sim.base_body_id
    seen = []
    pushed = []
    original = randomization.apply_push

    def spy(model, data, jx, jy):
        pushed.append((round(data.time - e.settle_s, 6), jx, jy))
        mass = model.body_subtreemass[base]
        v0 = data.qvel[:2].copy()
        original(model, data, jx, jy)
        seen.append(((data.qvel[:2] - v0) * mass).tolist())

    randomization.apply_push = spy
    try:
        for _ in range(4):  # cycles start at 0, 0.6, 1.2, 1.8 s
            e.step_params(e.base_params)
    finally:
        randomization.apply_push = original
    # 0.9 s falls in the cycle from 0.6 s, 1.8 s starts the fourth cycle.
    assert [t for t, *_ in pushed] == pytest.approx([0.6, 1.8])
    for (_, jx, jy), dp in zip(pushed, seen):
        assert math.hypot(jx, jy) == pytest.approx(0.3)
        np.testing.assert_allclose(dp, [jx, jy], atol=1e-12)


def test_the_tuned_gait_falls_in_some_held_out_world():
    """The held-out set is harsh enough to tell a robust walker: the tuned gait alone (zero
    residual) stays up on the flat and falls where pushes come on a loaded uphill."""

    def falls(world):
        e = DogzillaResidualEnv(max_duration_s=8.0)
        e.reset(seed=0, options={"world": world, "target_speed_mps": 0.10})
        for _ in range(e.max_ticks):
            *_, terminated, truncated, _info = e.step(np.zeros(13))
            if terminated or truncated:
                return terminated
        return False

    assert not falls("flat")
    assert falls("uphill-pushes")


def test_randomised_foot_friction_is_the_contacts_friction():
    """DogzillaGait-v1's foot-friction draw (0.6-1.2) reaches MuJoCo's contacts as drawn,
    below the floor's 1.0 too: the feet have the higher priority, so max() does not apply."""
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

    e = DogzillaGaitEnv(randomize=True)
    drawn = []
    for seed in range(4):
        e.reset(seed=seed)
        ids = constants.lookup_ids(e.model)
        friction = e.episode_randomization["foot_friction"]
        feet = list(ids.foot_geoms)
        contacts = [c for c in e.data.contact[: e.data.ncon] if set(c.geom) & set(feet)]
        assert len(contacts) == 4
        for c in contacts:
            leg = feet.index(c.geom[0] if c.geom[0] in feet else c.geom[1])
            assert c.friction[0] == pytest.approx(friction[leg])
        drawn.extend(friction)
    assert min(drawn) < 0.9  # a draw the max() of floor (1.0) and foot would have hidden
