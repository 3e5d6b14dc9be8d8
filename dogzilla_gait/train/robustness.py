"""``bench robustness``: closed loop against the best fixed gait in held-out disturbed worlds.

Per training seed, at one simulated-time budget each (settling after resets included):

- ``residual``: PPO on ``DogzillaResidual-v0`` (``configs/residual.yaml``: randomised and
  disturbed worlds), acting every control tick on a tuned gait;
- ``cmaes``: the best fixed gait, a CMA-ES search over DogzillaGait-v1's gait parameters
  in the same randomised, disturbed worlds (trials on varying episode seeds);
- ``ppo``: the per-cycle PPO policy on DogzillaGait-v1, trained in those worlds;
- ``tg`` (no training, one row): the residual policy's trajectory generator alone.

Every result is then scored on :data:`~dogzilla_gait.envs.randomization.HELD_OUT_WORLDS`
(``flat`` is reported apart, as flat nominal ground) at each bench speed, one episode of
``--duration`` simulated seconds each. The residual policy, the CMA-ES gait and the TG are
scored in DogzillaResidual-v0 (a fixed gait is its TG with zero residual, pushes on their
ticks); the per-cycle policy can only run in DogzillaGait-v1, which runs the same world
with each push at the start of the cycle it falls in. Per seed, over the episodes of a
group of worlds: falls (episodes ending in a fall, of those run), the mean of the
episodes' rms speed error (m/s, steady cycles) and the mean of their largest tilt (deg);
the table gives each as the mean over seeds with the half-width of its 95 % confidence
interval, Student's t with n - 1 degrees of freedom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait import tables
from dogzilla_gait.envs import metrics
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.tables import Column

METHODS = ("residual", "cmaes", "ppo", "tg")
LABELS = {
    "residual": "residual PPO (per tick)",
    "cmaes": "CMA-ES fixed gait",
    "ppo": "per-cycle PPO",
    "tg": "TG alone (no training)",
}
SPEEDS_MPS = (0.10, 0.20)
DURATION_S = 8.0
GROUPS = ("disturbed", "flat")
STATS = ("falls", "speed_err_mps", "max_tilt_deg")
# --short: a seconds-long run of the whole pipeline (for a test), not a measurement.
SHORT_WORLDS = ("flat", "uphill-pushes", "mixed-4")
FLAT_WORLD = "flat"  # flat nominal ground, reported apart
SHORT_PPO = ["ppo.n_envs=1", "ppo.vec_env=dummy", "ppo.n_steps=64", "ppo.batch_size=32"]
SHORT_PPO += ["ppo.n_epochs=1"]
CI_LEVEL = 0.95


@dataclass(frozen=True)
class RobustnessBenchRequest:
    """What ``bench robustness`` is asked to do; :func:`check_request` refuses bad values.

    Attributes:
        seeds: training seeds per method (at least 3, for a confidence interval).
        budget_sim_s: simulated seconds each method may consume per seed (``--budget``).
        json_path: where to write the document too (``--json``; never overwritten).
        out: folder for the methods' runs (None: ``runs/robustness-<time>``).
        methods: the comma-separated methods to run, as given (``--methods``).
        speeds_mps: the target speeds scored, m/s.
        duration_s: the length of each held-out episode, s.
        residual_config: the residual PPO config (its env is also the TG scored).
        ppo_config: the per-cycle PPO config.
        search_config: the CMA-ES search config.
        short: three worlds and a small PPO batch (a pipeline check, not a measurement).
        progress: show progress bars.
    """

    seeds: int
    budget_sim_s: float
    json_path: Optional[str]
    out: Optional[str]
    methods: str
    speeds_mps: Tuple[float, ...]
    duration_s: float
    residual_config: str
    ppo_config: str
    search_config: str
    short: bool
    progress: bool


@dataclass(frozen=True)
class HeldOut:
    """What every method is scored on: one episode per world and speed.

    Attributes:
        worlds: names of held-out worlds (:func:`world_names`).
        speeds_mps: target speeds, m/s.
        duration_s: the length of each episode, simulated s.
    """

    worlds: Tuple[str, ...]
    speeds_mps: Tuple[float, ...]
    duration_s: float


def mean_ci(values: Sequence[float]) -> Tuple[float, Optional[float]]:
    """Mean of ``values`` and the half-width of its 95 % confidence interval.

    The interval is Student's t: mean ± t(0.975, n-1) · s / √n, s the sample standard
    deviation (ddof 1); None for fewer than two values.
    """
    from scipy import stats

    x = np.asarray(values, dtype=float)
    mean = float(np.mean(x))
    if len(x) < 2:
        return mean, None
    t = float(stats.t.ppf(0.5 + CI_LEVEL / 2.0, len(x) - 1))
    return mean, t * float(np.std(x, ddof=1)) / math.sqrt(len(x))


def seed_stats(episodes: Sequence[Dict[str, Any]]) -> Dict[str, float]:
    """One seed's numbers over its episodes: falls, mean rms speed error, mean max tilt."""
    return {
        "falls": float(sum(e["fell"] for e in episodes)),
        "speed_err_mps": float(np.mean([e["speed_err_mps"] for e in episodes])),
        "max_tilt_deg": float(np.mean([e["max_tilt_deg"] for e in episodes])),
    }


def summarize(method: str, per_seed: Dict[int, List[Dict[str, Any]]]) -> List[Dict[str, Any]]:
    """The table rows of one method (one per group of worlds) from its episodes by seed."""
    rows = []
    for group in GROUPS:
        by_seed = {
            seed: seed_stats([e for e in eps if e["group"] == group])
            for seed, eps in per_seed.items()
        }
        row: Dict[str, Any] = {
            "method": LABELS[method],
            "key": method,
            "worlds": group,
            "seeds": len(by_seed),
            "episodes_per_seed": sum(e["group"] == group for e in next(iter(per_seed.values()))),
            "per_seed": {str(s): v for s, v in by_seed.items()},
        }
        for stat in STATS:
            mean, half = mean_ci([v[stat] for v in by_seed.values()])
            row[stat] = mean
            row[f"{stat}_ci95"] = half
        rows.append(row)
    return rows


def _with_ci(stat: str, fmt: str) -> Callable[[Dict[str, Any]], str]:
    def cell(row: Dict[str, Any]) -> str:
        half = row.get(f"{stat}_ci95")
        text = fmt.format(row[stat])
        return text if half is None else f"{text} ± {fmt.format(half)}"

    return cell


COLUMNS = (
    Column("method", "method", left=True),
    Column("worlds", "worlds", left=True),
    Column("falls", _with_ci("falls", "{:.2f}")),
    Column("of", "episodes_per_seed"),
    Column("speed err m/s", _with_ci("speed_err_mps", "{:.3f}")),
    Column("max tilt deg", _with_ci("max_tilt_deg", "{:.1f}")),
    Column("seeds", "seeds"),
    Column("sim s/seed", "sim_s", "{:.0f}"),
    Column("wall s/seed", "wall_s", "{:.0f}"),
)


def format_table(rows: Sequence[Dict[str, Any]]) -> str:
    """The printed table: each statistic as mean ± 95 % CI half-width over seeds."""
    return tables.format_table(rows, COLUMNS)


# ------------------------------------------------------------------------------ scoring
def world_names(short: bool) -> List[str]:
    """The held-out worlds scored (all of them, or --short's three)."""
    from dogzilla_gait.envs.randomization import HELD_OUT_WORLDS

    return list(SHORT_WORLDS) if short else [w.name for w in HELD_OUT_WORLDS]


def _episode(world: str, speed: float, result: Dict[str, Any]) -> Dict[str, Any]:
    return {
        "world": world,
        "group": "flat" if world == FLAT_WORLD else "disturbed",
        "speed_mps": speed,
        "fell": bool(result[metrics.FALLS]),
        "speed_err_mps": float(result[metrics.SPEED_ERROR_RMS]),
        "max_tilt_deg": float(result[metrics.MAX_TILT]),
    }


def score_per_tick(
    act: Callable[[np.ndarray], np.ndarray], env_kwargs: Dict[str, Any], held_out: HeldOut
) -> List[Dict[str, Any]]:
    """``act`` (a residual policy, or zero for a fixed gait) in every held-out world."""
    from dogzilla_gait.envs.randomization import held_out_world
    from dogzilla_gait.envs.residual_env import DogzillaResidualEnv
    from dogzilla_gait.train.residual_eval import evaluate_residual_episodes

    kwargs = dict(env_kwargs, max_duration_s=held_out.duration_s, randomize=False, disturb=False)
    kwargs.pop("target_speed_range_mps", None)
    env = DogzillaResidualEnv(**kwargs)
    out = []
    for world in held_out.worlds:
        for v in held_out.speeds_mps:
            r = evaluate_residual_episodes(
                act, env, v, 1, held_out_world(world).seed, {"world": world}
            )
            out.append(_episode(world, v, r))
    env.close()
    return out


def score_fixed_gait(
    gait_path: Path, env_kwargs: Dict[str, Any], held_out: HeldOut
) -> List[Dict[str, Any]]:
    """A gait file in every held-out world: the TG of DogzillaResidual-v0, zero residual."""
    kwargs = dict(env_kwargs, gait_file=str(gait_path))
    probe_actions = _action_size(kwargs)
    return score_per_tick(lambda obs: np.zeros(probe_actions, dtype=np.float32), kwargs, held_out)


def _action_size(env_kwargs: Dict[str, Any]) -> int:
    from dogzilla_gait.envs.residual_env import DogzillaResidualEnv

    env = DogzillaResidualEnv(**dict(env_kwargs, disturb=False, randomize=False))
    size = int(env.action_space.shape[0])
    env.close()
    return size


def score_per_cycle(run_dir: Path, held_out: HeldOut) -> List[Dict[str, Any]]:
    """A per-cycle PPO run (DogzillaGait-v1) choosing its gait every cycle in every world."""
    from dogzilla_gait.envs.evaluate import evaluate_params
    from dogzilla_gait.envs.randomization import held_out_world
    from dogzilla_gait.train.policy import load_run

    trained = load_run(run_dir, which="last")
    out = []
    for world in held_out.worlds:
        env = trained.make_env(target_speed_range_mps=None, randomize=False, disturbances=world)
        cycles = max(2, math.ceil(held_out.duration_s / env.base_params.period_s))
        env.max_cycles = cycles
        chooser = trained.chooser(env)
        for v in held_out.speeds_mps:
            seed = held_out_world(world).seed
            r = evaluate_params(env, env.base_params, v, 1, seed, cycles, chooser=chooser)
            out.append(_episode(world, v, r))
        env.close()
    return out


# ------------------------------------------------------------------------------ training
def load_inputs(request: RobustnessBenchRequest, methods: List[str]) -> Dict[str, Any]:
    """Every config loaded and checked, per method and seed, before any folder exists."""
    from dogzilla_gait.train import config, study_config
    from dogzilla_gait.train.bench import UNREACHABLE_TIMESTEPS

    r = request
    short = SHORT_PPO if r.short else []
    speeds = f"eval.target_speeds_mps=[{', '.join(str(v) for v in r.speeds_mps)}]"
    budget = f"ppo.n_timesteps={UNREACHABLE_TIMESTEPS}"
    disturbed = ["env.randomize=true", "env.disturbances={}"]
    cfgs: Dict[str, Any] = {"residual": {}, "cmaes": {}, "ppo": {}}
    for seed in range(r.seeds):
        if "residual" in methods or "tg" in methods:
            cfgs["residual"][seed] = config.load(
                config.TrainConfig, _path(r.residual_config), [f"seed={seed}", budget] + short
            )
        if "cmaes" in methods:
            cfgs["cmaes"][seed] = config.load(
                study_config.SearchConfig,
                _path(r.search_config),
                [f"seed={seed}", "search.sampler=cmaes", "search.vary_episode_seed=true"]
                + [f"search.episode_seed={1000 * seed}", speeds]
                + disturbed,
            )
        if "ppo" in methods:
            cfgs["ppo"][seed] = config.load(
                config.TrainConfig,
                _path(r.ppo_config),
                [f"seed={seed}", budget] + disturbed + short,
            )
    if cfgs["residual"] and cfgs["residual"][0].env_id != "DogzillaResidual-v0":
        raise ConfigError(
            f"{r.residual_config} trains {cfgs['residual'][0].env_id}, not the residual env",
            "pass a config with env.id: DogzillaResidual-v0, e.g. configs/residual.yaml",
        )
    return cfgs


def _path(path: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise ConfigError(
            f"config {p} does not exist", "run from the repository root or pass its path"
        )
    return p


def check_request(request: RobustnessBenchRequest) -> List[str]:
    """The methods to run; refuses unknown ones, too few seeds, a bad budget, an existing --json."""
    from dogzilla_gait.train.bench import methods_arg, refuse_existing_json

    methods = methods_arg(request.methods, METHODS)
    if request.seeds < 3:
        raise ConfigError(
            f"--seeds {request.seeds} gives no confidence interval worth the name",
            "use --seeds 3 or more",
        )
    if not request.budget_sim_s > 0 or not request.duration_s > 0:
        raise ConfigError(
            "--budget and --duration must be positive", "e.g. --budget 1200 --duration 8"
        )
    refuse_existing_json(request.json_path)
    return methods


def run(request: RobustnessBenchRequest, command: str) -> int:
    """Train every method per seed to the budget, score all in the held-out worlds, print."""
    from dogzilla_gait.train import artifacts
    from dogzilla_gait.train.bench import finish
    from dogzilla_gait.train.stop import StopFlag, stop_on_sigint

    r = request
    methods = check_request(r)
    cfgs = load_inputs(r, methods)  # every config read before the output folder exists
    out = artifacts.new_run_dir(Path(r.out) if r.out else artifacts.default_run_dir("robustness"))
    record = artifacts.run_record(
        command, 0, budget_sim_s=r.budget_sim_s, seeds=r.seeds, methods=methods, short=r.short
    )
    artifacts.write_run_json(out, record)
    budget = r.budget_sim_s
    held_out = HeldOut(tuple(world_names(r.short)), r.speeds_mps, r.duration_s)
    episodes: Dict[str, Dict[int, List[Dict[str, Any]]]] = {m: {} for m in methods}
    costs: Dict[str, Dict[int, Tuple[float, float]]] = {m: {} for m in methods}
    stop = StopFlag()
    print(
        f"bench robustness: {r.seeds} seeds x {budget:.0f} simulated s per method; runs in {out}",
        flush=True,
    )
    with stop_on_sigint(stop, "stopping the current method"):
        if "tg" in methods:
            env_kwargs = cfgs["residual"][0].env_kwargs()
            tg = score_fixed_gait(Path(env_kwargs["gait_file"]), env_kwargs, held_out)
            episodes["tg"] = {0: tg}  # deterministic: no training seed
            costs["tg"][0] = (0.0, 0.0)
        for seed in range(r.seeds):
            _bench_seed(seed, methods, cfgs, out, command, stop, r, held_out, episodes, costs)
            print(f"seed {seed} done", flush=True)
    rows = _method_rows(methods, episodes, costs)
    table = format_table(rows)
    print()
    print(
        f"held-out worlds: {', '.join(held_out.worlds)} ('flat' apart); speeds "
        f"{', '.join(f'{v:.2f}' for v in r.speeds_mps)} m/s, one {r.duration_s:g} s episode each; "
        f"mean ± 95 % CI over seeds (t, n-1)"
    )
    print(table)
    doc = {
        "kind": "dogzilla-gait/bench-robustness",
        "command": command,
        "budget_sim_s": budget,
        "seeds": r.seeds,
        "speeds_mps": list(r.speeds_mps),
        "duration_s": r.duration_s,
        "worlds": list(held_out.worlds),
        "machine": record["machine"],
        "git": record["git"],
        "rows": rows,
        "episodes": {m: {str(s): e for s, e in by_seed.items()} for m, by_seed in episodes.items()},
        "table": table,
        "interrupted": stop.requested,
    }
    return finish(doc, out, r.json_path, stop.requested)


def _bench_seed(
    seed: int,
    methods: List[str],
    cfgs: Dict[str, Any],
    out: Path,
    command: str,
    stop: Any,
    request: RobustnessBenchRequest,
    held_out: HeldOut,
    episodes: Dict[str, Dict[int, List[Dict[str, Any]]]],
    costs: Dict[str, Dict[int, Tuple[float, float]]],
) -> None:
    """Train each trained method of one seed to the budget and score it in the held-out worlds."""
    from dogzilla_gait.train.bench import ppo_to_budget, search_to_budget
    from dogzilla_gait.train.policy import load_run

    progress, budget = request.progress, request.budget_sim_s
    if "residual" in methods and not stop.requested:
        cfg = cfgs["residual"][seed]
        run_dir = out / f"residual-{seed}"
        wall, sim_s = ppo_to_budget(cfg, run_dir, command, stop, budget, progress)
        trained = load_run(run_dir, which="last")
        episodes["residual"][seed] = score_per_tick(trained.predict, cfg.env_kwargs(), held_out)
        costs["residual"][seed] = (wall, sim_s)
    if "cmaes" in methods and not stop.requested:
        result, wall = search_to_budget(
            cfgs["cmaes"][seed], out / f"cmaes-{seed}", command, stop, budget, progress
        )
        if result.best:
            tg_kwargs = (cfgs["residual"].get(seed) or _residual_defaults()).env_kwargs()
            episodes["cmaes"][seed] = score_fixed_gait(result.gait_path, tg_kwargs, held_out)
            costs["cmaes"][seed] = (wall, result.sim_s)
    if "ppo" in methods and not stop.requested:
        run_dir = out / f"ppo-{seed}"
        costs["ppo"][seed] = ppo_to_budget(
            cfgs["ppo"][seed], run_dir, command, stop, budget, progress
        )
        episodes["ppo"][seed] = score_per_cycle(run_dir, held_out)


def _method_rows(
    methods: List[str],
    episodes: Dict[str, Dict[int, List[Dict[str, Any]]]],
    costs: Dict[str, Dict[int, Tuple[float, float]]],
) -> List[Dict[str, Any]]:
    """The table's rows: each scored method's summary with its mean wall and simulated time."""
    rows: List[Dict[str, Any]] = []
    for method in methods:
        if not episodes[method]:
            continue
        for row in summarize(method, episodes[method]):
            spent = list(costs[method].values())
            row["wall_s"] = float(np.mean([c[0] for c in spent]))
            row["sim_s"] = float(np.mean([c[1] for c in spent]))
            rows.append(row)
    return rows


def _residual_defaults() -> Any:
    from dogzilla_gait.train import config

    return config.load(config.TrainConfig, None, ["env.id=DogzillaResidual-v0"])
