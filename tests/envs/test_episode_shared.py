"""What episodes drawn from one nominal model share (ids, the mj_setConst scratch, the rough
floor's fade) changes no number: the shared path against the one that makes everything anew.

Models are compared as MuJoCo's own binary (``mj_saveModel``): every field, the derived
constants ``mj_setConst`` writes included.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from dogzilla_gait.envs import model as model_lib
from dogzilla_gait.envs import randomization as rz
from dogzilla_gait.envs.sim import Simulation

RANGES = rz.DisturbanceRanges(rough_bump_mm=(5.0, 15.0), rough_probability=0.5)


def _rough_nominal() -> mujoco.MjModel:
    def extend(spec: mujoco.MjSpec) -> None:
        rz.add_payload_body(spec)
        model_lib.add_rough_floor(spec)

    model = Simulation(extend_spec=extend).model
    n = model_lib.ROUGH_FLOOR_SAMPLES
    model_lib.set_floor_heights(model, np.zeros((n, n)))
    return model


def _binary(model: mujoco.MjModel) -> np.ndarray:
    buffer = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buffer)
    return buffer


def test_episodes_drawn_with_the_shared_scratch_are_the_fresh_ones():
    nominal = _rough_nominal()
    shared = rz.NominalShared(nominal)
    options = rz.SimOptions(randomize=True)
    rng_fresh, rng_shared = np.random.default_rng(5), np.random.default_rng(5)
    floors = set()
    for _ in range(6):  # several worlds through one scratch, rough and flat floors
        fresh = rz.episode_model(nominal, rng_fresh, RANGES, True, options, 0.02, 3.0, 0.04)
        kept = rz.episode_model(nominal, rng_shared, RANGES, True, options, 0.02, 3.0, 0.04, shared)
        assert kept[1] == fresh[1]
        np.testing.assert_array_equal(_binary(kept[0]), _binary(fresh[0]))
        floors.add(bool(fresh[1].rough_bump_mm))
    assert floors == {True, False}
    np.testing.assert_array_equal(_binary(nominal), _binary(_rough_nominal()))  # untouched


def test_the_shared_ids_are_the_models_own():
    nominal = _rough_nominal()
    shared = rz.NominalShared(nominal)
    episode = copy.deepcopy(nominal)
    assert shared.world_ids.payload_body == rz.WorldIds.lookup(episode).payload_body
    assert shared.world_ids.rough_floor == model_lib.rough_floor_id(episode) >= 0
    payload = mujoco.mj_name2id(episode, mujoco.mjtObj.mjOBJ_BODY, rz.PAYLOAD_BODY)
    assert shared.world_ids.payload_body == payload


def test_the_floor_fade_is_flat_at_the_start_and_one_beyond_the_ramp():
    n = model_lib.ROUGH_FLOOR_SAMPLES
    half = model_lib.rough_floor_half_size_m()
    heights = model_lib.rough_floor_heights(0.01, 11)
    axis = np.linspace(-half, half, n)
    r = np.hypot(axis[None, :], axis[:, None])
    assert np.all(heights[r <= model_lib.ROUGH_FLOOR_FLAT_RADIUS_M] == 0.0)
    outer = r >= model_lib.ROUGH_FLOOR_FLAT_RADIUS_M + model_lib.ROUGH_FLOOR_RAMP_M
    # beyond the ramp the field is only squashed and scaled: nowhere zero, both signs
    assert np.all(heights[outer] != 0.0)
    assert heights[outer].min() < 0.0 < heights[outer].max()
    assert np.isclose(heights.max() - heights.min(), 0.01, rtol=1e-12)
    np.testing.assert_array_equal(model_lib.rough_floor_heights(0.01, 11), heights)
