"""The env's unclipped stability margin against a recomputation from raw MuJoCo state.

One rollout of the thesis gait is replayed state by state: the support polygon is the
SciPy convex hull of the floor contacts of the foot geoms in ``data.contact``, the centre
of mass is ``data.subtree_com`` of the base. Nothing of the env's measurement code is used.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial import ConvexHull, QhullError

from dogzilla_gait.envs import constants
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.policies.gait_file import load_gait_file


def _segment_distance(p, a, b):
    e = b - a
    denom = float(np.dot(e, e))
    s = 0.0 if denom == 0.0 else min(max(float(np.dot(p - a, e)) / denom, 0.0), 1.0)
    return float(np.linalg.norm(p - (a + s * e)))


def _oracle_margin(com, points):
    """Signed distance of ``com`` to the hull of ``points``; -inf without points."""
    if len(points) == 0:
        return -math.inf
    try:
        hull = ConvexHull(points)
    except QhullError:  # one point, or all on a line: minus the distance to it
        order = np.lexsort(points.T[::-1])
        return -_segment_distance(com, points[order[0]], points[order[-1]])
    offsets = hull.equations[:, :2] @ com + hull.equations[:, 2]  # <= 0 inside
    if np.all(offsets <= 0):
        return float(-offsets.max())
    ring = points[hull.vertices]
    return -min(_segment_distance(com, ring[i], ring[i - 1]) for i in range(len(ring)))


def test_unclipped_margin_matches_a_convex_hull_of_the_contacts():
    gait = load_gait_file("configs/gaits/thesis.json")
    # a quick, wide-stepping gait rolls onto two feet: margins far below the -50 mm floor
    params = gait.params.replace(beta=0.6, xs_mm=-30.0, xg_mm=30.0, period_s=0.5)
    env = DogzillaGaitEnv(max_cycles=3, control_period_s=gait.sample_period_s)
    env.reset(seed=0)
    env.step_params(params)
    state0 = env.sim.get_state(env.model, env.data)
    _, _, _, _, info = env.step_params(params)
    states = env.last_rollout["state"]

    feet = {mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in constants.FOOT_GEOMS}
    base = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, constants.ROOT_BODY)
    data = mujoco.MjData(env.model)
    margins = []
    # The sensors of step k are computed from the state before it (state0, states[:-1]).
    for state in np.concatenate([state0[None], states[:-1]]):
        mujoco.mj_setState(env.model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(env.model, data)
        points = {}
        for contact in data.contact[: data.ncon]:
            for geom in (contact.geom1, contact.geom2):
                if geom in feet:  # a sphere on the flat floor: the point is under its centre
                    points[geom] = contact.pos[:2].copy()
        margins.append(_oracle_margin(data.subtree_com[base][:2], np.array(list(points.values()))))
    margins = np.array(margins)
    supported = np.isfinite(margins)
    assert supported.mean() > 0.9
    assert margins[supported].min() < env.margin_floor_m  # the floor would have hidden it
    assert info["margin_min_m"] == pytest.approx(margins[supported].min(), abs=1e-9)
    assert info["margin_mean_m"] == pytest.approx(margins[supported].mean(), abs=1e-9)
    assert info["airborne_fraction"] == pytest.approx(1.0 - supported.mean(), abs=1e-12)
    clipped = np.clip(margins, env.margin_floor_m, env.margin_ceiling_m)
    assert info["margin_mean_clipped_m"] == pytest.approx(clipped.mean(), abs=1e-9)
    assert info["margin_mean_clipped_m"] > info["margin_mean_m"]  # the floor flatters
    env.close()
