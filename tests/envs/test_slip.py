"""Foot slip at the contact point against worlds whose sliding is known by construction.

A sphere that rolls without sliding slides 0 m while its centre travels far; a sphere that
cannot rotate, dragged over the floor, slides exactly as far as it moves. Velocities and
contacts come from MuJoCo itself (``mj_objectVelocity``, ``data.contact``), not from the
env's sensors; a last test checks the env's sensors against the same MuJoCo call.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dogzilla_gait.envs import constants
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.envs.sim import contact_slip_m

RADIUS_M = 0.006  # the S1's foot sphere
WORLD = """
<mujoco>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="100"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="foot" pos="0 0 {z}">
      {joints}
      <geom name="sphere" type="sphere" size="{r}" mass="0.05" friction="1 0 0"/>
      <site name="centre"/>
    </body>
  </worldbody>
  {actuators}
</mujoco>
"""


def _world(joints: str, actuators: str = "", z: float = RADIUS_M) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(
        WORLD.format(r=RADIUS_M, z=z, joints=joints, actuators=actuators)
    )


def _run(model, data, seconds):
    """Step; per step the site's world-frame velocities and whether the sphere touches."""
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "centre")
    sphere = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "sphere")
    lin, ang, loaded, height, centre = [], [], [], [], [data.site_xpos[site].copy()]
    vel = np.zeros(6)
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)  # derived quantities of the new state
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)
        ang.append(vel[:3].copy())  # (rotation, translation), world-aligned
        lin.append(vel[3:].copy())
        touching = [c for c in data.contact[: data.ncon] if sphere in (c.geom1, c.geom2)]
        loaded.append(bool(touching))
        centre.append(data.site_xpos[site].copy())
        height.append(data.site_xpos[site][2])  # the floor is z = 0
    arrays = (np.array(v)[:, None] for v in (lin, ang, loaded, height))
    return (*arrays, centre)


def test_a_rolling_foot_does_not_slide():
    model = _world("<freejoint/>")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    _run(model, data, 0.2)  # settle into the floor
    speed = 0.2
    data.qvel[:] = [speed, 0, 0, 0, speed / RADIUS_M, 0]  # v = ω r: rolling along +x
    lin, ang, loaded, height, centre = _run(model, data, 0.5)
    travelled = float(np.linalg.norm(centre[-1][:2] - centre[0][:2]))
    assert loaded.all() and travelled == pytest.approx(speed * 0.5, rel=0.05)
    assert height.max() < RADIUS_M - 1e-4  # the soft contact sinks it in: rolling radius < r
    dt = model.opt.timestep
    slip = float(contact_slip_m(lin, ang, RADIUS_M, loaded, dt, centre_height_m=height)[0])
    assert slip < 1e-3 * travelled  # the centre path (the old measure) would be `travelled`


def test_a_dragged_foot_slides_its_displacement():
    # One x slide, centre held 0.3 mm low so the sphere always presses on the floor: it
    # cannot roll, and a stiff velocity servo drags it.
    joints = '<joint name="x" type="slide" axis="1 0 0"/>'
    actuator = '<actuator><velocity joint="x" kv="2000"/></actuator>'
    model = _world(joints, actuator, z=RADIUS_M - 3e-4)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    _run(model, data, 0.2)
    data.ctrl[0] = 0.1
    _run(model, data, 0.2)  # up to speed
    start_x = float(data.qpos[0])
    lin, ang, loaded, height, _ = _run(model, data, 0.5)
    displacement = float(data.qpos[0]) - start_x
    assert loaded.all() and displacement == pytest.approx(0.1 * 0.5, rel=0.05)
    dt = model.opt.timestep
    slip = float(contact_slip_m(lin, ang, RADIUS_M, loaded, dt, centre_height_m=height)[0])
    assert slip == pytest.approx(displacement, rel=1e-6)


def test_an_unloaded_foot_does_not_count_and_radius_is_per_foot():
    lin = np.zeros((3, 2, 3))
    ang = np.zeros((3, 2, 3))
    ang[:, :, 1] = 10.0  # spinning about y: the bottom point moves at -ω r along x
    loaded = np.array([[True, False], [True, True], [False, True]])
    got = contact_slip_m(lin, ang, np.array([0.01, 0.02]), loaded, 0.5)
    np.testing.assert_allclose(got, [2 * 0.5 * 10 * 0.01, 2 * 0.5 * 10 * 0.02])
    # on a wall (normal +x) the same spin slides along z at the same speed
    wall = contact_slip_m(lin, ang, 0.01, loaded, 0.5, normal=(1.0, 0.0, 0.0))
    np.testing.assert_allclose(wall, [0.1, 0.1])


def test_env_foot_velocity_sensors_match_mujoco():
    env = DogzillaGaitEnv(max_cycles=2)
    env.reset(seed=0)
    env.step(np.array([0.5, 0.5, 0.0, 0.0], dtype=np.float32))
    mujoco.mj_forward(env.model, env.data)
    s = env.sim.unpack(env.data.sensordata[None])
    vel = np.zeros(6)
    assert np.abs(s["feet_linvel"]).max() > 1e-3  # the feet are moving
    for k, name in enumerate(constants.FOOT_SITES):
        site = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, name)
        mujoco.mj_objectVelocity(env.model, env.data, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)
        np.testing.assert_allclose(s["feet_linvel"][0, k], vel[3:], atol=1e-9)
        np.testing.assert_allclose(s["feet_angvel"][0, k], vel[:3], atol=1e-9)
    geoms = [
        mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in constants.FOOT_GEOMS
    ]
    np.testing.assert_allclose(env.sim.foot_radius_m, RADIUS_M)
    assert len(geoms) == len(env.sim.foot_radius_m)
    env.close()
