"""Sub-commands of the simulation part: ``evaluate`` and ``bench env``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Dict, List

from dogzilla_gait.errors import ArtifactError, ConfigError


def configure_evaluate(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait evaluate``."""
    parser.add_argument(
        "run_dir", nargs="?", help="a training run directory (evaluates its policy)"
    )
    parser.add_argument(
        "--gait", help="a gait file (JSON) to evaluate, e.g. configs/gaits/thesis.json"
    )
    parser.add_argument("--episodes", type=int, default=1, help="episodes per target speed")
    parser.add_argument("--seed", type=int, default=0, help="first episode seed")
    parser.add_argument(
        "--target-speed",
        type=float,
        action="append",
        help="target speed (m/s); repeat for several (default: the gait's, else 0.10)",
    )
    parser.add_argument("--cycles", type=int, default=10, help="gait cycles per episode")
    parser.add_argument("--json", help="write the metrics to this JSON file")
    parser.add_argument("--force", action="store_true", help="overwrite an existing --json file")


def _format_table(results: List[Dict[str, Any]]) -> str:
    cols = [
        ("target m/s", "target_speed_mps", "{:.3f}"),
        ("speed m/s", "mean_speed_mps", "{:.3f}"),
        ("kinem. m/s", "kinematic_speed_mps", "{:.3f}"),
        ("rms err m/s", "speed_error_rms_mps", "{:.3f}"),
        ("margin mm", "stability_margin_mean_m", "{:.1f}"),
        ("min mm", "stability_margin_min_m", "{:.1f}"),
        ("tilt deg", "max_tilt_deg", "{:.1f}"),
        ("slip mm", "foot_slip_mm", "{:.1f}"),
        ("CoT", "cost_of_transport", "{:.2f}"),
        ("falls", "falls", "{}"),
    ]
    lines = ["  ".join(f"{name:>11}" for name, _, _ in cols)]
    for r in results:
        cells = []
        for _, key, fmt in cols:
            value = r.get(key)
            if value is None:
                cells.append(f"{'-':>11}")
                continue
            if key.endswith("_m") and "margin" in key:
                value = value * 1000.0
            cells.append(f"{fmt.format(value):>11}")
        lines.append("  ".join(cells))
    return "\n".join(lines)


def run_evaluate(args: argparse.Namespace) -> int:
    """Evaluate a gait file (or a run's policy) and print/write the metrics."""
    from dogzilla_gait.policies.gait_file import load_gait_file, model_hash, write_json_atomic

    if args.run_dir and not args.gait:
        run = Path(args.run_dir)
        candidate = run / "best_gait.json"
        try:
            from dogzilla_gait.train import policy_eval  # noqa: F401  (issue 7)
        except ImportError:
            if not candidate.exists():
                raise ArtifactError(
                    f"{run} has no best_gait.json", "pass a run directory made by `train`"
                ) from None
            args.gait = str(candidate)
        else:
            return int(policy_eval.run_evaluate_run(args))
    if not args.gait:
        raise ConfigError("nothing to evaluate", "pass --gait FILE.json or a run directory")
    if args.episodes < 1 or args.cycles < 1:
        raise ConfigError("--episodes and --cycles must be at least 1", "use e.g. --episodes 3")
    if args.json and Path(args.json).exists() and not args.force:
        raise ArtifactError(f"{args.json} exists already", "choose another path or pass --force")
    gait = load_gait_file(args.gait)
    speeds = args.target_speed or (gait.speeds or [0.10])
    current = model_hash()
    if gait.model_hash and gait.model_hash != current:
        print(
            f"warning: {args.gait} was tuned on model {gait.model_hash}, this is {current}",
            file=sys.stderr,
        )
    from dogzilla_gait.envs.evaluate import evaluate_gait_file

    report = evaluate_gait_file(
        gait, speeds, episodes=args.episodes, seed=args.seed, cycles=args.cycles
    )
    report["gait_file"] = str(args.gait)
    rows = report.get("per_speed", [report])
    print(f"gait {args.gait}: {args.episodes} episode(s) x {args.cycles} cycles per speed")
    print(_format_table(rows))
    for row in rows:
        for flag in row["flags"]:
            print(f"flag at {row['target_speed_mps']:.3f} m/s: {flag}")
    if args.json:
        write_json_atomic(args.json, report, overwrite=args.force)
        print(f"wrote {args.json}")
    return 0


def configure_bench_env(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dogzilla-gait bench env``."""
    parser.add_argument("--cycles", type=int, default=20, help="env cycles to time")
    parser.add_argument("--repeats", type=int, default=3, help="alternating timing rounds")
    parser.add_argument("--json", help="write raw_steps_per_s, env_steps_per_s, ratio here")


def run_bench_env(args: argparse.Namespace) -> int:
    """Raw ``mj_step`` throughput against the env's physics steps per second, one process.

    Both sides do the same physics: the env walks ``--cycles`` cycles from ``home``, and
    the raw loop replays exactly the joint targets the env sent, from the same state, with
    nothing but ``data.ctrl[:] = row; mj_step`` per step. Rounds alternate so machine
    noise hits both alike; the medians are compared.
    """
    import mujoco
    import numpy as np

    from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
    from dogzilla_gait.policies.gait_file import write_json_atomic

    env = DogzillaGaitEnv(max_cycles=10**9)
    model = env.model
    data = mujoco.MjData(model)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    raw_rates, env_rates = [], []
    steps = 0
    for _ in range(max(1, args.repeats)):
        env.reset(seed=0)
        start_state = env.sim.get_state(model, env.data)
        start_ctrl = env.data.ctrl.copy()
        sent = []
        steps = 0
        start = time.perf_counter()
        for _ in range(args.cycles):
            env.step(action)
            steps += len(env.last_rollout["ctrl"])
            sent.append(env.last_rollout["ctrl"])
        env_rates.append(steps / (time.perf_counter() - start))
        ctrl = np.concatenate(sent)
        env.sim.set_state(model, data, start_state, start_ctrl)
        start = time.perf_counter()
        for row in ctrl:
            data.ctrl[:] = row
            mujoco.mj_step(model, data)
        raw_rates.append(len(ctrl) / (time.perf_counter() - start))
    raw = float(np.median(raw_rates))
    env_rate = float(np.median(env_rates))
    result = {
        "raw_steps_per_s": raw,
        "env_steps_per_s": env_rate,
        "ratio": env_rate / raw,
        "physics_steps": steps,
        "cycles": args.cycles,
        "repeats": args.repeats,
    }
    print(f"raw mj_step loop  {raw:12.0f} steps/s")
    print(f"env step()        {env_rate:12.0f} physics steps/s")
    print(f"ratio env/raw     {result['ratio']:12.3f}   (same model, state and targets)")
    if args.json:
        write_json_atomic(args.json, result, overwrite=True)
    env.close()
    return 0
