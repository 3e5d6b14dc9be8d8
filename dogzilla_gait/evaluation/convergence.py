"""Is the simulator's answer converged? Re-evaluate a gait with the numerics changed.

A gait's measured speed is a fact about the robot only if it does not depend on the
solver's numerical choices. The check re-runs the gait at physics timesteps of 1 ms and
0.5 ms, and at the baseline timestep with the contact settings changed (impratio / 10 and
x 10, foot spheres 1 mm smaller and larger), and compares each speed with the baseline's
(the gait as it was evaluated). A change above :data:`TOLERANCE` (5 %), or a MuJoCo
warning in any run, marks the gait as not trustworthy.

The ``dogzilla-gait convergence`` command (:mod:`dogzilla_gait.commands.convergence`) runs
it on every row of a gait file. Heavy imports (MuJoCo) happen inside the functions that run
the simulator.
"""

from __future__ import annotations

from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from dogzilla_gait.envs import realism

TOLERANCE = 0.05
CHECK_TIMESTEPS_S: Tuple[float, ...] = (0.001, 0.0005)
IMPRATIO_FACTORS: Tuple[float, ...] = (0.1, 10.0)
FOOT_RADIUS_DELTA_MM = 1.0


def variants(
    timestep_s: float, impratio: float, foot_radius_mm: float
) -> List[Tuple[str, Dict[str, float]]]:
    """The re-evaluations of the check, as (name, physics settings) from the baseline's.

    Timestep variants keep the baseline's contact settings; contact variants keep the
    baseline's timestep, so each row changes one thing.
    """
    base = {"timestep_s": timestep_s, "impratio": impratio, "foot_radius_mm": foot_radius_mm}
    rows = [(f"timestep {dt * 1000:g} ms", dict(base, timestep_s=dt)) for dt in CHECK_TIMESTEPS_S]
    for factor in IMPRATIO_FACTORS:
        ratio = max(1.0, impratio * factor)  # MuJoCo needs impratio >= 1
        rows.append((f"impratio {ratio:g}", dict(base, impratio=ratio)))
    for sign in (-1.0, 1.0):
        radius = max(0.0, foot_radius_mm + sign * FOOT_RADIUS_DELTA_MM)
        rows.append((f"foot radius {radius:g} mm", dict(base, foot_radius_mm=radius)))
    return rows


def relative_change(speed_mps: float, reference_mps: float) -> float:
    """|speed - reference| / |reference|, the reference floored at 0.01 m/s."""
    return abs(speed_mps - reference_mps) / max(abs(reference_mps), realism.MIN_SPEED_SCALE_MPS)


def judge(
    reference: Mapping[str, Any],
    results: Sequence[Tuple[str, Mapping[str, Any]]],
    tolerance: float = TOLERANCE,
) -> Dict[str, Any]:
    """Compare every variant's speed with the reference's.

    Args:
        reference: evaluator metrics of the baseline run.
        results: ``(name, metrics)`` of every variant.
        tolerance: largest allowed relative speed change.

    Returns:
        ``{"trustworthy", "tolerance", "reference_speed_mps", "variants": [{"name",
        "speed_mps", "change", "ok", "why"}]}``.
    """
    ref_speed = float(reference[realism.SPEED_KEY])
    rows = []
    for name, metrics in results:
        speed = float(metrics[realism.SPEED_KEY])
        change = relative_change(speed, ref_speed)
        why = ""
        if realism.untrusted(metrics.get(realism.REASONS_KEY) or ()):
            why = "MuJoCo warning"
        elif change > tolerance:
            why = f"speed changed {change * 100:.1f} % (> {tolerance * 100:g} %)"
        rows.append({"name": name, "speed_mps": speed, "change": change, "ok": not why, "why": why})
    base_ok = not realism.untrusted(reference.get(realism.REASONS_KEY) or ())
    return {
        "trustworthy": base_ok and all(r["ok"] for r in rows),
        "tolerance": tolerance,
        "reference_speed_mps": ref_speed,
        "reference_ok": base_ok,
        "variants": rows,
    }


def check_convergence(
    params: Any,
    target_speed_mps: float,
    env_kwargs: Optional[Dict[str, Any]] = None,
    episodes: int = 1,
    seed: int = 0,
    cycles: int = 8,
    tolerance: float = TOLERANCE,
) -> Dict[str, Any]:
    """Evaluate ``params`` as configured by ``env_kwargs``, then with every variant.

    Returns:
        :func:`judge`'s result plus ``"baseline"`` (the physics settings evaluated).
    """
    from dogzilla_gait.envs import physics
    from dogzilla_gait.envs.evaluate import evaluate_params
    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv

    kwargs = dict(env_kwargs or {})
    kwargs.setdefault("max_cycles", cycles)

    def run(overrides: Dict[str, Any]) -> Dict[str, Any]:
        env = DogzillaGaitEnv(**dict(kwargs, **overrides))
        try:
            metrics = evaluate_params(
                env, params, target_speed_mps, episodes=episodes, seed=seed, cycles=cycles
            )
            metrics["physics"] = {
                "timestep_s": float(env.model.opt.timestep),
                "impratio": float(env.model.opt.impratio),
                "foot_radius_mm": physics.foot_radius_mm(env.model),
            }
        finally:
            env.close()
        return metrics

    reference = run({})
    base = reference["physics"]
    results = [
        (name, run(physics.PhysicsSettings(**settings).as_env_kwargs()))
        for name, settings in variants(**base)
    ]
    verdict = judge(reference, results, tolerance)
    verdict["baseline"] = base
    verdict["target_speed_mps"] = float(target_speed_mps)
    return verdict


def report_lines(verdict: Mapping[str, Any]) -> List[str]:
    """Human-readable lines of one verdict."""
    base = verdict["baseline"]
    head = (
        f"{verdict['target_speed_mps']:.3f} m/s: baseline {verdict['reference_speed_mps']:.4f}"
        f" m/s at {base['timestep_s'] * 1000:g} ms, impratio {base['impratio']:g}, "
        f"foot radius {base['foot_radius_mm']:g} mm"
        + ("" if verdict["reference_ok"] else " (MuJoCo warning)")
    )
    lines = [head]
    for r in verdict["variants"]:
        status = "ok" if r["ok"] else f"FAIL: {r['why']}"
        lines.append(
            f"  {r['name']:<20} {r['speed_mps']:.4f} m/s  {r['change'] * 100:5.1f} %  {status}"
        )
    limit = f"{verdict['tolerance'] * 100:g} %"
    if verdict["trustworthy"]:
        lines.append(f"  -> trustworthy (speed within {limit} in every run)")
    else:
        lines.append(
            f"  -> NOT trustworthy (a run changed the speed by more than {limit} or warned)"
        )
    return lines
