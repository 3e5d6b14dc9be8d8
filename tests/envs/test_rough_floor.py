"""Rough floors (a height field redrawn every episode) and the world kinds benchmarks use.

Floor heights are measured by MuJoCo's own ray cast (``mj_ray`` straight down onto the
floor geom's group), not read back from the code that generated them.
"""

from __future__ import annotations

import typing

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from dogzilla_gait.config import coerce
from dogzilla_gait.envs import STEER_ENV_ID, constants, worlds
from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.envs.randomization import DisturbanceRanges, draw_world, ranges_from
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv
from dogzilla_gait.envs.steer_env import DogzillaSteerEnv
from dogzilla_gait.errors import ConfigError

BUMP_RANGE_MM = (5.0, 15.0)
ROUGH_ONLY = DisturbanceRanges.none().replace(rough_bump_mm=BUMP_RANGE_MM)
FLOOR_GROUP = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # the scene's floor: group 0
RAY_TOP_M = 0.2


def _floor_heights_m(model: mujoco.MjModel, xy: np.ndarray) -> np.ndarray:
    """Floor height under each (x, y), m, by a ray cast down from 0.2 m (floor group only)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.zeros(1, dtype=np.int32)
    down = np.array([0.0, 0.0, -1.0])
    out = np.empty(len(xy))
    for i, (x, y) in enumerate(xy):
        dist = mujoco.mj_ray(
            model, data, np.array([x, y, RAY_TOP_M]), down, FLOOR_GROUP, 1, -1, geom
        )
        assert dist >= 0.0, f"no floor under ({x:.3f}, {y:.3f})"
        out[i] = RAY_TOP_M - dist
    return out


def _grid(step_m: float, half_m: float) -> np.ndarray:
    axis = np.arange(-half_m, half_m + 1e-9, step_m)
    return np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)


@pytest.fixture(scope="module")
def rough_env():
    env = DogzillaGaitEnv(disturbances=ROUGH_ONLY, max_cycles=2)
    yield env
    env.close()


def test_without_rough_floors_the_model_is_todays_and_with_them_only_the_floor_changes():
    flat = DogzillaGaitEnv(disturbances=DisturbanceRanges())  # the defaults: no rough floor
    flat.reset(seed=3)
    rough = DogzillaGaitEnv(disturbances=ROUGH_ONLY)
    rough.reset(seed=3)
    floor = constants.lookup_ids(flat.model).floor_geom
    assert flat.model.nhfield == 0 and flat.nominal_model.nhfield == 0
    assert flat.model.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE
    assert rough.model.nhfield == 1
    assert rough.model.geom_type[floor] == mujoco.mjtGeom.mjGEOM_HFIELD
    for name in ("nq", "nv", "nu", "nbody", "ngeom", "nsensordata"):
        assert getattr(rough.model, name) == getattr(flat.model, name), name
    assert "rough_bump_mm" not in flat.world.to_dict()
    assert rough.nominal_model.nhfield == 0  # the env's own nominal model stays the plane


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ray_cast_floor_spans_the_drawn_bump_height(rough_env, seed):
    rough_env.reset(seed=seed)
    drawn_mm = rough_env.world.rough_bump_mm
    assert BUMP_RANGE_MM[0] <= drawn_mm <= BUMP_RANGE_MM[1]
    half = model_lib.rough_floor_half_size_m()
    # next to every height sample of the field: 10-20 um off it, as a ray cast exactly on
    # a vertex or an edge can slip between the field's triangles
    samples = _grid(model_lib.ROUGH_FLOOR_CELL_M, half) + np.array([2e-5, 1e-5])
    heights = _floor_heights_m(rough_env.model, np.minimum(samples, half - 1e-6))
    peak_to_valley_mm = 1000.0 * (heights.max() - heights.min())
    assert BUMP_RANGE_MM[0] - 0.02 <= peak_to_valley_mm <= BUMP_RANGE_MM[1]
    assert peak_to_valley_mm == pytest.approx(drawn_mm, abs=0.02)
    # bumps, not one spike: a fifth of the floor lies in the top or bottom quarter
    span = heights.max() - heights.min()
    extreme = (heights > heights.max() - span / 4) | (heights < heights.min() + span / 4)
    assert np.mean(extreme) > 0.2
    # the start is flat: the floor under the home stance's feet is at z = 0
    feet = rough_env.data.geom_xpos[constants.lookup_ids(rough_env.model).foot_geoms, :2]
    np.testing.assert_allclose(_floor_heights_m(rough_env.model, feet), 0.0, atol=1e-6)


def test_the_floor_repeats_for_a_seed_and_differs_between_seeds(rough_env):
    xy = _grid(0.1, 2.0)
    rough_env.reset(seed=11)
    first = _floor_heights_m(rough_env.model, xy)
    rough_env.reset(seed=12)
    other = _floor_heights_m(rough_env.model, xy)
    rough_env.reset(seed=11)
    again = _floor_heights_m(rough_env.model, xy)
    np.testing.assert_array_equal(first, again)
    assert np.max(np.abs(first - other)) > 1e-3


def test_the_robot_stands_at_reset_and_walks_onto_the_bumps():
    env = gym.make(STEER_ENV_ID, disturbances=ROUGH_ONLY, command=(0.12, 0.0, 0.0), max_cycles=12)
    u = env.unwrapped
    flat = DogzillaSteerEnv(command=(0.12, 0.0, 0.0))
    flat.reset(seed=4)
    u.reset(seed=4)
    ids = constants.lookup_ids(u.model)
    # settled as on the plane (the field's contacts sink the feet a little differently)
    assert u.data.qpos[2] == pytest.approx(flat.data.qpos[2], abs=5e-4)
    touching = {
        g for c in u.data.contact[: u.data.ncon] for g in c.geom if ids.floor_geom in c.geom
    }
    assert set(ids.foot_geoms) <= touching
    contact_z = []
    for _ in range(12):
        _, _, terminated, _, info = u.step_row({"period_s": 0.4, "beta": 0.6})
        assert not terminated, info.get("termination_reason")
        assert model_lib.check_simulation(u.data) is None
        contact_z += [c.pos[2] for c in u.data.contact[: u.data.ncon] if ids.floor_geom in c.geom]
    flat_end = model_lib.ROUGH_FLOOR_FLAT_RADIUS_M + model_lib.ROUGH_FLOOR_RAMP_M
    assert u.data.qpos[0] > flat_end  # past the flat start and its ramp
    assert np.ptp(contact_z) > 1e-3  # the feet stood at different heights
    env.close()


def test_the_residual_env_stands_in_a_rough_world():
    env = DogzillaResidualEnv(max_duration_s=1.0, disturb=True, disturbances=ROUGH_ONLY)
    _, info = env.reset(seed=2)
    assert env.model.nhfield == 1 and info["world"]["rough_bump_mm"] >= BUMP_RANGE_MM[0]
    k = env.action_space.shape[0]
    for _ in range(20):
        _, _, terminated, _, info = env.step(np.zeros(k))
        assert not terminated, info.get("termination_reason")


def test_rough_floor_settings_come_from_configs_and_are_checked():
    where = "configs/x.yaml"
    hint = typing.get_type_hints(DogzillaGaitEnv.__init__)["disturbances"]
    ranges = coerce({"rough_bump_mm": [5, 15], "rough_probability": 0.5}, hint, "env", where)
    assert ranges.rough_bump_mm == BUMP_RANGE_MM and ranges.rough_probability == 0.5
    assert ranges_from({"rough_bump_mm": [5, 15]}).rough_floor
    assert not DisturbanceRanges().rough_floor
    for bad in ({"rough_bump_mm": [5, 40]}, {"rough_bump_mm": [-1, 5]}, {"rough_probability": 2}):
        with pytest.raises(ConfigError):
            ranges_from(bad)
    half = ranges_from({"rough_bump_mm": [5, 15], "rough_probability": 0.5})
    bumps = [draw_world(half, np.random.default_rng(s), 0.02, 1.0).rough_bump_mm for s in range(40)]
    assert 5 < sum(b == 0.0 for b in bumps) < 35  # some floors flat, the others rough
    assert all(b == 0.0 or 5.0 <= b <= 15.0 for b in bumps)


def test_world_kinds_give_env_keywords_and_disjoint_held_out_seeds():
    names = [k.name for k in worlds.WORLD_KINDS]
    assert names == ["flat", "randomized", "disturbed", "rough"]
    flat, randomized, disturbed, rough = (worlds.world_kind(n).env_kwargs() for n in names)
    assert flat == {"randomize": False, "randomize_options": None, "disturbances": None}
    assert randomized["randomize"] and randomized["disturbances"] is None
    assert disturbed["disturbances"] == DisturbanceRanges() and not disturbed["randomize"]
    r = rough["disturbances"]
    assert r.rough_bump_mm == BUMP_RANGE_MM and r.push_impulse_ns[1] > 0.0
    assert r.slope_pitch_deg == (0.0, 0.0) and r.payload_kg == (0.0, 0.0)
    seeds = [set(worlds.held_out_seeds(n, 50)) for n in names]
    assert sum(len(s) for s in seeds) == len(set().union(*seeds)) == 200
    assert min(min(s) for s in seeds) >= worlds.TRAINING_SEED_LIMIT
    assert worlds.held_out_seeds("rough", 3) == worlds.held_out_seeds("rough", 3)
    assert worlds.check_training_seed(0) == 0
    with pytest.raises(ConfigError):
        worlds.check_training_seed(worlds.held_out_seeds("flat", 1)[0])
    with pytest.raises(ConfigError):
        worlds.world_kind("moon")


def test_the_rough_kind_makes_a_pushed_rough_world_through_gym_make():
    env = gym.make(STEER_ENV_ID, **worlds.world_kind("rough").env_kwargs())
    _, info = env.reset(seed=worlds.held_out_seeds("rough", 1)[0])
    u = env.unwrapped
    assert u.model.nhfield == 1 and BUMP_RANGE_MM[0] <= u.world.rough_bump_mm <= BUMP_RANGE_MM[1]
    assert u.world.pushes and u.world.slope_pitch_deg == 0.0
    env.close()
