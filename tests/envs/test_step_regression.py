"""Every reward, info value and observation of fixed-seed episodes, as they were before
the env step was made faster.

This is a regression pin, not an oracle: the numbers in ``data/step_regression.json``
were written by the env's measurement code as it stood before the speed-up (static margin
by per-pattern pair tables, metrics from the full sensor arrays), so a faster path that
changes any reward, metric or observation by more than rounding fails here. What the
numbers ought to be is checked elsewhere, against independent oracles (the convex-hull
margin, the rolling and dragged foot, MuJoCo stepped by hand).

Write the file again only when a change is meant to move the numbers:
``python -m tests.envs.test_step_regression --write``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Callable, Dict, List

import mujoco
import numpy as np
import pytest

from dogzilla_gait.atomic import write_json_atomic
from dogzilla_gait.envs.evaluate import evaluate_params
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.envs.residual_env import DogzillaResidualEnv
from dogzilla_gait.policies.gait import GaitParams
from dogzilla_gait.policies.gait_file import load_gait_file

PINNED = Path(__file__).parent / "data" / "step_regression.json"
TOLERANCE = 1e-12  # relative and absolute: rounding, not a change of behaviour
# The pins hold for one physics engine: another release rounds contacts differently and a
# walking robot amplifies that (4.1.0: 1e-11 after a few cycles). pyproject pins it.
PINNED_MUJOCO = "4.0.1"


def test_the_pins_are_for_this_physics_engine():
    assert mujoco.__version__ == PINNED_MUJOCO, (
        f"the step pins were written with mujoco {PINNED_MUJOCO}, this is "
        f"{mujoco.__version__}: install the project's pinned version (pip install -e "
        f"'.[train,dev]'), or re-measure and write the pins again with this one"
    )


def _plain(value: Any) -> Any:
    """``value`` as JSON data (arrays as lists, numpy scalars as Python numbers)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


def _steps(env: Any, actions: List[Any], use_params: bool = False) -> List[Dict[str, Any]]:
    records = []
    for action in actions:
        if use_params:
            obs, reward, terminated, truncated, info = env.step_params(action)
        else:
            obs, reward, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        if "planned_contacts" in info:  # (n, 4) planned support: steps per foot suffice
            info["planned_contacts"] = np.sum(info["planned_contacts"], axis=0)
        records.append(
            {
                "obs": obs,
                "reward": reward,
                "terminated": terminated,
                "truncated": truncated,
                "info": info,
            }
        )
        if terminated or truncated:
            break
    return records


def _actions(seed: int, n: int, k: int = 4) -> List[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.0, 1.0, size=k) for _ in range(n)]


def _default() -> Any:
    env = DogzillaGaitEnv(max_cycles=8)
    obs, info = env.reset(seed=0)
    zero = np.zeros(4)
    # a held action (the cached targets), then a new one every cycle
    return {"reset": [obs, info], "steps": _steps(env, [zero, zero] + _actions(1, 5))}


def _two_feet() -> Any:
    # the margin oracle's quick, wide-stepping gait: two-foot support, margins far below
    # the floor; and a trot, whose support polygon is never more than a segment
    gait = load_gait_file("configs/gaits/thesis.json")
    wide = gait.params.replace(beta=0.6, xs_mm=-30.0, xg_mm=30.0, period_s=0.5)
    trot = GaitParams(phase_order="trot", beta=0.55, period_s=0.4, xs_mm=-15.0, xg_mm=15.0)
    env = DogzillaGaitEnv(max_cycles=6, control_period_s=gait.sample_period_s)
    env.reset(seed=0)
    return {"steps": _steps(env, [wide, wide, wide, trot, trot, trot], use_params=True)}


def _randomised() -> Any:
    env = DogzillaGaitEnv(max_cycles=4, randomize=True, target_speed_range_mps=(0.05, 0.2))
    obs, info = env.reset(seed=5)
    return {"reset": [obs, info], "steps": _steps(env, _actions(2, 4))}


def _servo_limits() -> Any:
    env = DogzillaGaitEnv(max_cycles=4, latency_s=0.04, servo_speed_limit_radps=6.0)
    env.reset(seed=3)
    return {"steps": _steps(env, _actions(3, 4))}


def _pushed_world() -> Any:
    env = DogzillaGaitEnv(max_cycles=4, disturbances="side-slope-pushes")
    obs, info = env.reset(seed=0)
    return {"reset": [obs, info], "steps": _steps(env, _actions(4, 4))}


def _falls() -> Any:
    env = DogzillaGaitEnv(max_cycles=5)
    env.reset(seed=0)
    env.data.qvel[3] = 40.0  # a hard roll kick topples the robot
    pushed = _steps(env, [np.zeros(4)])
    env.reset(seed=0)
    env.data.qvel[:] = 1e12  # a blow-up
    mujoco.mj_forward(env.model, env.data)
    blown = _steps(env, [np.zeros(4)])
    return {"steps": pushed + blown}


def _evaluated() -> Any:
    gait = load_gait_file("configs/gaits/thesis.json")
    env = DogzillaGaitEnv(max_cycles=3, control_period_s=gait.sample_period_s)
    return evaluate_params(env, gait.params, 0.1, episodes=2, seed=7)


def _residual() -> Any:
    env = DogzillaResidualEnv(max_duration_s=1.5)
    obs, info = env.reset(seed=0)
    k = env.action_space.shape[0]
    return {"reset": [obs, info], "steps": _steps(env, [np.zeros(k)] * 20 + _actions(5, 60, k))}


SCENARIOS: Dict[str, Callable[[], Any]] = {
    "default": _default,
    "two_feet": _two_feet,
    "randomised": _randomised,
    "servo_limits": _servo_limits,
    "pushed_world": _pushed_world,
    "falls": _falls,
    "evaluated": _evaluated,
    "residual": _residual,
}


def _compare(got: Any, pinned: Any, where: str) -> None:
    if isinstance(pinned, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(pinned), where
        for key in pinned:
            _compare(got[key], pinned[key], f"{where}.{key}")
    elif isinstance(pinned, list):
        assert isinstance(got, list) and len(got) == len(pinned), where
        for i, (g, p) in enumerate(zip(got, pinned)):
            _compare(g, p, f"{where}[{i}]")
    elif isinstance(pinned, float) and not isinstance(got, bool):
        assert isinstance(got, (int, float)), where
        if math.isfinite(pinned):
            assert math.isclose(got, pinned, rel_tol=TOLERANCE, abs_tol=TOLERANCE), (
                where,
                got,
                pinned,
            )
        else:
            assert got == pinned or (math.isnan(got) and math.isnan(pinned)), where
    else:
        assert got == pinned and type(got) is type(pinned), (where, got, pinned)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_rewards_info_and_observations_are_as_pinned(name):
    pinned = json.loads(PINNED.read_text())[name]
    got = _plain(SCENARIOS[name]())
    _compare(got, pinned, name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {PINNED}")
    if not parser.parse_args().write:
        parser.error("give --write to overwrite the pinned numbers")
    PINNED.parent.mkdir(exist_ok=True)
    write_json_atomic(PINNED, {name: _plain(make()) for name, make in SCENARIOS.items()}, True)


if __name__ == "__main__":
    main()
