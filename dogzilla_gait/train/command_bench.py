"""``bench commands``: one command policy against a grid of searches at one simulated budget.

For each training seed, two learners get ``--budget`` simulated seconds each, in the same
distribution of worlds (the policy config's randomisation and disturbances, rough floors
among them): a steering table, a CMA-ES study per grid node (``configs/steer.yaml``, its
trials spread over the nodes and each trial in a new world), and a PPO command policy
(``configs/commands.yaml``). Both are then scored by one evaluator
(:mod:`~dogzilla_gait.train.command_eval`) on the same held-out commands in the same
held-out worlds (flat, randomized, disturbed, rough). Numbers per world and method are
means over the seeds with Student-t 95 % intervals; ``ratio`` is the policy's mean
tracking error over the table's.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Sequence, Tuple

from dogzilla_gait.errors import ConfigError
from dogzilla_gait.tables import Column, format_table

if TYPE_CHECKING:  # the evaluator needs the simulator: imported where it runs
    from dogzilla_gait.train.command_eval import HeldOut

METHODS: Tuple[str, ...] = ("grid", "policy")
WORLDS: Tuple[str, ...] = ("flat", "randomized", "disturbed", "rough")
# Simulated seconds per learner and seed: the shipped grid's whole search (40 searched
# nodes x 201 trials x 3.3 s) and about 20 min of PPO on two cores.
FULL_BUDGET_S = 27000.0
# --short: seconds of the whole pipeline on a small grid (a check, not a measurement).
SHORT_GRID = [
    "steer.grid.vx_mps=[0.0, 0.2]",
    "steer.grid.vy_mps=[0.0]",
    "steer.grid.wz_radps=[-0.75, 0.0, 0.75]",
    "steer.cycles=3",
]
SHORT_PPO = ["ppo.n_envs=1", "ppo.vec_env=dummy", "ppo.n_steps=64", "ppo.batch_size=32"]
SHORT_PPO += ["ppo.n_epochs=1"]
SHORT_SIZES: Dict[str, Any] = {"budget_sim_s": 60.0, "seeds": 1, "commands": 3, "half_cycles": 6}
# PPO stops on the budget, long before this many steps.
UNREACHABLE_TIMESTEPS = 10**9


@dataclass(frozen=True)
class CommandBenchRequest:
    """What ``bench commands`` was asked.

    Attributes:
        budget_sim_s: simulated seconds each learner may consume per seed.
        seeds: training seeds.
        commands: held-out commands, each one episode per world.
        worlds: world kinds scored.
        half_cycles: length of a held-out episode, half cycles (0.15 s each).
        grid_config: the steering search config (``steer:`` section).
        policy_config: the command policy's train config.
        out: directory for the runs (None: runs/commands-bench-<time>).
        json_path: write the document here too.
        short: a small grid and PPO batch, few commands (a pipeline check).
        progress: print progress.
    """

    budget_sim_s: float = FULL_BUDGET_S
    seeds: int = 3
    commands: int = 50
    worlds: Tuple[str, ...] = WORLDS
    half_cycles: int = 20
    grid_config: str = "configs/steer.yaml"
    policy_config: str = "configs/commands.yaml"
    out: Optional[str] = None
    json_path: Optional[str] = None
    short: bool = False
    progress: bool = True


def load_inputs(request: CommandBenchRequest) -> Tuple[Dict[int, Any], Dict[int, Any]]:
    """The grid's and the policy's configs per seed, checked before any folder exists."""
    from dogzilla_gait.envs.worlds import world_kind
    from dogzilla_gait.train import config as train_config
    from dogzilla_gait.train.bench import refuse_existing_json
    from dogzilla_gait.train.steer_search import load_steer_config

    r = request
    if not (r.budget_sim_s > 0 and r.seeds >= 1 and r.commands >= 1 and r.half_cycles >= 4):
        raise ConfigError(
            "--budget, --seeds, --commands must be positive and --half-cycles at least 4",
            "e.g. --budget 27000 --seeds 3 --commands 50 --half-cycles 20",
        )
    for name in r.worlds:
        world_kind(name)
    refuse_existing_json(r.json_path)
    grids, policies = {}, {}
    for seed in range(r.seeds):
        policy = train_config.load(
            train_config.TrainConfig,
            r.policy_config,
            [f"seed={seed}", f"ppo.n_timesteps={UNREACHABLE_TIMESTEPS}"]
            + (SHORT_PPO if r.short else []),
        )
        if policy.env_id != "DogzillaCommand-v0":
            raise ConfigError(
                f"{r.policy_config} trains {policy.env_id}, not the command env",
                "pass a config with env.id: DogzillaCommand-v0, e.g. configs/commands.yaml",
            )
        grid = load_steer_config(r.grid_config, SHORT_GRID if r.short else [])
        grids[seed] = same_worlds(grid, policy, seed)
        policies[seed] = policy
    return grids, policies


def same_worlds(grid: Any, policy: Any, seed: int) -> Any:
    """The grid's config searching in the policy's worlds, a new world every trial."""
    e = policy.env
    env = dataclasses.replace(
        grid.env,
        randomize=e.randomize,
        randomize_options=e.randomize_options,
        disturbances=e.disturbances,
    )
    steer = dataclasses.replace(
        grid.steer, vary_episode_seed=True, episode_seed=1000 * seed, workers=2
    )
    return dataclasses.replace(grid, seed=seed, env=env, steer=steer)


def grid_trials(grid: Any, budget_sim_s: float) -> Tuple[int, float]:
    """Trials per searched node that spend ``budget_sim_s``, and one trial's simulated s
    (settling plus its cycles; the best row's second scoring counts as a trial)."""
    s = grid.steer
    trial_s = grid.env.settle_s + s.cycles * grid.env.period_s
    searched = len({s.grid.canonical(node) for node in s.grid.nodes()})
    return max(2, int(budget_sim_s // (searched * trial_s)) - 1), trial_s


def train_grid(grid: Any, budget_sim_s: float, run_dir: Path, command: str) -> Dict[str, Any]:
    """Search the table to the budget; its path, trials, wall and simulated seconds (every
    trial of a searched node that has a row counts whole, refused ones too: an upper
    bound)."""
    from dogzilla_gait.policies.command_table import load_steering
    from dogzilla_gait.train.steer_search import run_steer_search

    n_trials, trial_s = grid_trials(grid, budget_sim_s)
    grid = dataclasses.replace(grid, steer=dataclasses.replace(grid.steer, n_trials=n_trials))
    t0 = time.perf_counter()
    result = run_steer_search(grid, run_dir, command, progress=False)
    table = load_steering(result.table_path)
    searched = sum(
        1 for row in table.rows.values() if row.reachable and not row.metrics["mirrored"]
    )
    return {
        "table": table,
        "wall_s": time.perf_counter() - t0,
        "sim_s": searched * (n_trials + 1) * trial_s,
        "n_trials": n_trials,
    }


def train_policy(
    policy: Any, budget_sim_s: float, run_dir: Path, command: str, stop: Any
) -> Dict[str, Any]:
    """Train PPO to the budget and export its numpy actor; its wall and simulated seconds."""
    from dogzilla_gait.train.bench import ppo_to_budget
    from dogzilla_gait.train.policy import load_run
    from dogzilla_gait.train.policy_export import actor_from_run

    wall, sim_s = ppo_to_budget(policy, run_dir, command, stop, budget_sim_s, progress=False)
    return {
        "actor": actor_from_run(load_run(run_dir, which="last")),
        "wall_s": wall,
        "sim_s": sim_s,
    }


# --------------------------------------------------------------------------------- run
def run(request: CommandBenchRequest, command: str) -> int:
    """Train both learners per seed to the budget, score them on one held-out set, print."""
    from dogzilla_gait.train import artifacts
    from dogzilla_gait.train.bench import finish
    from dogzilla_gait.train.stop import StopFlag, stop_on_sigint

    r = request
    grids, policies = load_inputs(r)  # every config read before the output folder exists
    held_out = held_out_set(r, grids[0], policies[0])
    default = artifacts.default_run_dir("commands-bench")
    out = artifacts.new_run_dir(Path(r.out) if r.out else default)
    record = artifacts.run_record(command, 0, budget_sim_s=r.budget_sim_s, seeds=r.seeds)
    artifacts.write_run_json(out, record)
    print(
        f"bench commands: {r.seeds} seeds x {r.budget_sim_s:.0f} simulated s per learner, "
        f"{len(held_out.commands)} held-out commands x {len(held_out.worlds)} worlds; "
        f"runs in {out}",
        flush=True,
    )
    stop = StopFlag()
    scored: Dict[str, Dict[int, Dict[str, Any]]] = {m: {} for m in METHODS}
    costs: Dict[str, Dict[int, Dict[str, float]]] = {m: {} for m in METHODS}
    with stop_on_sigint(stop, "stopping the current learner"):
        for seed in range(r.seeds):
            _bench_seed(seed, grids[seed], policies[seed], out, command, stop, r, held_out,
                        scored, costs)  # fmt: skip
            if stop.requested:
                break
    rows = summary_rows(scored)
    table = format_rows(rows)
    print()
    print(
        f"held-out: {len(held_out.commands)} commands x {held_out.half_cycles} half cycles "
        f"per world; mean ± 95 % CI over seeds (t, n-1)"
    )
    print(table)
    doc = {
        "kind": "dogzilla-gait/bench-commands",
        "command": command,
        "budget_sim_s": r.budget_sim_s,
        "seeds": r.seeds,
        "short": r.short,
        "commands": [list(c) for c in held_out.commands],
        "worlds": list(held_out.worlds),
        "half_cycles": held_out.half_cycles,
        "machine": record["machine"],
        "git": record["git"],
        "rows": rows,
        "ratios": ratios(rows),
        "costs": {m: {str(s): c for s, c in by.items()} for m, by in costs.items()},
        "episodes": {m: {str(s): e for s, e in by.items()} for m, by in scored.items()},
        "table": table,
        "interrupted": stop.requested,
    }
    return finish(doc, out, r.json_path, stop.requested)


def held_out_set(request: CommandBenchRequest, grid: Any, policy: Any) -> HeldOut:
    """The held-out commands (inside both the grid's and the policy's box) and worlds."""
    from dogzilla_gait.train import command_eval

    axes = grid.steer.grid.axes
    e = policy.env
    boxes = (e.command_vx_range_mps, e.command_vy_range_mps, e.command_wz_range_radps)
    box = [(max(a[0], b[0]), min(a[-1], b[1])) for a, b in zip(axes, boxes)]
    commands = command_eval.held_out_commands(box, request.commands)
    return command_eval.HeldOut(commands, tuple(request.worlds), request.half_cycles)


def _bench_seed(
    seed: int,
    grid: Any,
    policy: Any,
    out: Path,
    command: str,
    stop: Any,
    r: CommandBenchRequest,
    held_out: HeldOut,
    scored: Dict[str, Dict[int, Dict[str, Any]]],
    costs: Dict[str, Dict[int, Dict[str, float]]],
) -> None:
    """One seed: search the grid, train the policy, score both."""
    from dogzilla_gait.train import command_eval

    searched = train_grid(grid, r.budget_sim_s, out / f"grid-{seed}", command)
    costs["grid"][seed] = {k: float(searched[k]) for k in ("wall_s", "sim_s", "n_trials")}
    _report(r, f"seed {seed}: grid searched", costs["grid"][seed])
    scored["grid"][seed] = command_eval.score_controller(
        command_eval.TableController(searched["table"]), held_out
    )
    if stop.requested:
        return
    trained = train_policy(policy, r.budget_sim_s, out / f"policy-{seed}", command, stop)
    costs["policy"][seed] = {k: float(trained[k]) for k in ("wall_s", "sim_s")}
    _report(r, f"seed {seed}: policy trained", costs["policy"][seed])
    scored["policy"][seed] = command_eval.score_controller(
        command_eval.PolicyController(trained["actor"]), held_out
    )


def _report(r: CommandBenchRequest, what: str, cost: Dict[str, float]) -> None:
    if r.progress:
        print(f"{what}: {cost['sim_s']:.0f} simulated s in {cost['wall_s']:.0f} s", flush=True)


# ----------------------------------------------------------------------------- summary
SUMMARY_METRICS: Tuple[str, ...] = (
    "tracking",
    "vx_error_mps",
    "vy_error_mps",
    "wz_error_radps",
    "falls",
    "refused",
    "tilt_max_deg",
    "heading_drift_deg",
)


def summary_rows(scored: Dict[str, Dict[int, Dict[str, Any]]]) -> List[Dict[str, Any]]:
    """One row per world and method: every metric's mean over seeds and its 95 % CI."""
    from dogzilla_gait.train.command_eval import world_means
    from dogzilla_gait.train.robustness import mean_ci

    rows = []
    names = [w for by_seed in scored.values() for s in by_seed.values() for w in s]
    for world in dict.fromkeys(names):
        for method in METHODS:
            per_seed = [
                world_means(by_world[world])
                for by_world in scored[method].values()
                if world in by_world
            ]
            if not per_seed:
                continue
            row: Dict[str, Any] = {"world": world, "method": method, "seeds": len(per_seed)}
            for m in SUMMARY_METRICS:
                mean, ci = mean_ci([s[m] for s in per_seed])
                row[m], row[f"{m}_ci"] = mean, ci
            rows.append(row)
    return rows


def ratios(rows: Sequence[Dict[str, Any]]) -> Dict[str, Optional[float]]:
    """Per world, the policy's mean tracking error over the grid's (None: one is missing)."""
    by = {(row["world"], row["method"]): row for row in rows}
    out: Dict[str, Optional[float]] = {}
    for world in dict.fromkeys(row["world"] for row in rows):
        grid, policy = by.get((world, "grid")), by.get((world, "policy"))
        ok = grid is not None and policy is not None and grid["tracking"] > 0
        out[world] = policy["tracking"] / grid["tracking"] if ok else None  # type: ignore[index]
    return out


def _with_ci(key: str, fmt: str):
    def cell(row: Dict[str, Any]) -> str:
        ci = row.get(f"{key}_ci")
        text = fmt.format(row[key])
        return text if ci is None or not math.isfinite(ci) else f"{text} ± {fmt.format(ci)}"

    return cell


def format_rows(rows: Sequence[Dict[str, Any]]) -> str:
    """The bench's text table."""
    columns = [
        Column("world", "world", left=True),
        Column("method", "method", left=True),
        Column("tracking", _with_ci("tracking", "{:.3f}")),
        Column("vx err m/s", _with_ci("vx_error_mps", "{:.3f}")),
        Column("vy err m/s", _with_ci("vy_error_mps", "{:.3f}")),
        Column("wz err rad/s", _with_ci("wz_error_radps", "{:.2f}")),
        Column("falls", _with_ci("falls", "{:.1f}")),
        Column("refused", _with_ci("refused", "{:.1f}")),
        Column("tilt deg", _with_ci("tilt_max_deg", "{:.1f}")),
        Column("drift deg", _with_ci("heading_drift_deg", "{:.1f}")),
    ]
    return format_table(rows, columns)
