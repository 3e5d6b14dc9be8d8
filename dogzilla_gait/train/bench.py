"""``bench optimizers``: PPO, CMA-ES, random search and the thesis gait, one budget.

Every method may consume the same number of simulated seconds in its own training or
search envs (settling after resets included); evaluation does not count against it.
Every result is then scored by the same yardstick,
:func:`~dogzilla_gait.envs.evaluate.evaluate_params`, on the same held-out seeds and
target speeds. PPO is scored twice: the policy choosing parameters every cycle, and its
steady-state gait file (what deploy replays). PPO is trained without periodic
evaluation here, so no method selects anything on the held-out episodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait import tables
from dogzilla_gait.atomic import write_json_atomic
from dogzilla_gait.envs import metrics
from dogzilla_gait.envs.evaluate import evaluate_gait_file, evaluate_params
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.gait_file import load_gait_file
from dogzilla_gait.tables import Column

SPEEDS_MPS = (0.05, 0.10, 0.15, 0.20)
HELD_OUT_SEED = 200_000  # apart from training seeds (0..) and the configs' eval seeds
CYCLES = 10
METHODS = ("baseline", "ppo", "cmaes", "random")
# PPO stops on the budget; this only has to be out of reach.
UNREACHABLE_TIMESTEPS = 10**9


@dataclass(frozen=True)
class OptimizerBenchRequest:
    """What ``bench optimizers`` is asked to do; :func:`check_request` refuses bad values.

    Attributes:
        budget_sim_s: simulated seconds each method may consume (``--budget``).
        episodes: held-out episodes per speed.
        json_path: where to write the document too (``--json``; never overwritten).
        out: folder for the methods' runs (None: ``runs/bench-<time>``).
        ppo_config: the PPO config the ``ppo`` method starts from.
        search_config: the search config the ``cmaes`` and ``random`` methods start from.
        baseline: the baseline gait file.
        methods: the comma-separated methods to run, as given (``--methods``).
        randomize: train, search and score every method in randomised worlds.
        seed: the seed of every method.
        progress: show progress bars.
    """

    budget_sim_s: float
    episodes: int
    json_path: Optional[str]
    out: Optional[str]
    ppo_config: str
    search_config: str
    baseline: str
    methods: str
    randomize: bool
    seed: int
    progress: bool


def _config_path(path: str, what: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise ConfigError(
            f"{what} {p} does not exist", "run from the repository root or pass the config path"
        )
    return p


def row(
    method: str, results: Sequence[Dict[str, Any]], wall_s: float, sim_s: float
) -> Dict[str, Any]:
    """One table row from the evaluator's metrics at each speed."""
    margins = [r[metrics.MARGIN_MEAN] for r in results if r[metrics.MARGIN_MEAN] is not None]
    minima = [r[metrics.MARGIN_MIN] for r in results if r[metrics.MARGIN_MIN] is not None]
    return {
        "method": method,
        "rms_err_mps": {
            f"{r[metrics.TARGET_SPEED]:.2f}": r[metrics.SPEED_ERROR_RMS] for r in results
        },
        "margin_mean_mm": 1000 * float(np.mean(margins)) if margins else None,
        "margin_min_mm": 1000 * float(np.min(minima)) if minima else None,
        "max_tilt_deg": max(r[metrics.MAX_TILT] for r in results),
        "falls": int(sum(r[metrics.FALLS] for r in results)),
        "wall_s": wall_s,
        "sim_s": sim_s,
        "per_speed": list(results),
    }


def _error_at(speed: float) -> Column:
    key = f"{speed:.2f}"
    return Column(f"err@{key}", lambda r: r["rms_err_mps"][key], "{:.3f}")


def format_table(rows: Sequence[Dict[str, Any]], speeds: Sequence[float]) -> str:
    """The printed table (tracking error per speed, margin, tilt, falls, costs)."""
    columns = [Column("method", "method", left=True)] + [_error_at(v) for v in speeds]
    columns += [
        Column("margin mm", "margin_mean_mm", "{:.1f}"),
        Column("min mm", "margin_min_mm", "{:.1f}"),
        Column("tilt deg", "max_tilt_deg", "{:.1f}"),
        Column("falls", "falls"),
        Column("wall s", "wall_s", "{:.0f}"),
        Column("sim s", "sim_s", "{:.0f}"),
    ]
    return tables.format_table(rows, columns)


def _gait_results(path: Path, episodes: int, randomize: bool) -> List[Dict[str, Any]]:
    report = evaluate_gait_file(
        load_gait_file(path),
        list(SPEEDS_MPS),
        episodes=episodes,
        seed=HELD_OUT_SEED,
        cycles=CYCLES,
        env_kwargs={"randomize": randomize},
    )
    return report.get("per_speed", [report])


def run(request: OptimizerBenchRequest, command: str) -> int:
    """Run the benchmark; print the table; write --json."""
    from dogzilla_gait.train.artifacts import (
        default_run_dir,
        new_run_dir,
        run_record,
        write_run_json,
    )
    from dogzilla_gait.train.stop import StopFlag, stop_on_sigint

    r = request
    methods = check_request(r)
    # Every input is read before the output folder is made: a typo fails with no folder.
    ppo_cfg, search_cfgs = load_inputs(r, methods)
    out = new_run_dir(Path(r.out) if r.out else default_run_dir("bench"))
    record = run_record(
        command, r.seed, budget_sim_s=r.budget_sim_s, methods=methods, randomize=r.randomize
    )
    write_run_json(out, record)
    rows: List[Dict[str, Any]] = []
    stop = StopFlag()
    print(
        f"bench optimizers: budget {r.budget_sim_s:.0f} simulated s per method; runs in {out}",
        flush=True,
    )
    with stop_on_sigint(stop, "stopping the current method"):
        if "baseline" in methods:
            results = _gait_results(Path(r.baseline), r.episodes, r.randomize)
            rows.append(row("thesis gait", results, 0.0, 0.0))
            print(format_table(rows[-1:], SPEEDS_MPS), flush=True)
        if ppo_cfg is not None and not stop.requested:
            rows += bench_ppo(r, ppo_cfg, out / "ppo", command, stop)
            print(format_table(rows[-2:], SPEEDS_MPS), flush=True)
        for sampler, label in (("cmaes", "CMA-ES"), ("random", "random search")):
            if sampler not in search_cfgs or stop.requested:
                continue
            found = bench_search(r, search_cfgs[sampler], out / sampler, command, stop, label)
            if found is None:
                break
            rows.append(found)
            print(format_table(rows[-1:], SPEEDS_MPS), flush=True)
    print()
    print(
        f"held-out: seeds {HELD_OUT_SEED}.., {r.episodes} episode(s) x {CYCLES} cycles "
        f"per speed{', randomised worlds' if r.randomize else ''}; budget "
        f"{r.budget_sim_s:.0f} simulated s; rms tracking error in m/s"
    )
    print(format_table(rows, SPEEDS_MPS))
    doc = {
        "kind": "dogzilla-gait/bench-optimizers",
        "command": command,
        "budget_sim_s": r.budget_sim_s,
        "speeds_mps": list(SPEEDS_MPS),
        "held_out_seed": HELD_OUT_SEED,
        "episodes": r.episodes,
        "cycles": CYCLES,
        "randomize": r.randomize,
        "machine": record["machine"],
        "git": record["git"],
        "rows": rows,
        "table": format_table(rows, SPEEDS_MPS),
        "interrupted": stop.requested,
    }
    return finish(doc, out, r.json_path, stop.requested)


def finish(doc: Dict[str, Any], out: Path, json_path: Optional[str], interrupted: bool) -> int:
    """Write a bench's document into its folder (and to --json); its exit code (130 if
    interrupted)."""
    write_json_atomic(out / "bench.json", doc, overwrite=True)
    if json_path:
        write_json_atomic(json_path, doc)
        print(f"wrote {json_path}")
    return 130 if interrupted else 0


def check_request(request: OptimizerBenchRequest) -> List[str]:
    """The methods to run; refuses unknown ones, a non-positive budget, an existing --json."""
    methods = methods_arg(request.methods, METHODS)
    if request.budget_sim_s <= 0 or request.episodes < 1:
        raise ConfigError(
            "--budget and --episodes must be positive", "e.g. --budget 6000 --episodes 2"
        )
    refuse_existing_json(request.json_path)
    return methods


def methods_arg(text: str, allowed: Sequence[str]) -> List[str]:
    """``--methods a,b``: the names in order; refuses an unknown one or none."""
    methods = [m.strip() for m in text.split(",") if m.strip()]
    unknown = [m for m in methods if m not in allowed]
    if unknown or not methods:
        raise ConfigError(
            f"--methods {text!r}: unknown {unknown}", f"choose among {', '.join(allowed)}"
        )
    return methods


def refuse_existing_json(path: Optional[str]) -> None:
    """A bench never overwrites its --json file."""
    if path and Path(path).exists():
        raise ConfigError(f"{path} exists already", "choose another --json path")


def _randomized(randomize: bool) -> List[str]:
    # --randomize: every method trains/searches and is scored in randomised worlds.
    return ["env.randomize=true"] if randomize else []


def load_inputs(request: OptimizerBenchRequest, methods: List[str]) -> Tuple[Any, Dict[str, Any]]:
    """The baseline gait checked, the PPO config and one search config per sampler, loaded.

    Raises:
        DogzillaError: a file is missing or invalid (before any output folder exists).
    """
    from dogzilla_gait.train import config, study_config

    r = request
    if "baseline" in methods:
        load_gait_file(r.baseline)
    ppo_cfg = None
    if "ppo" in methods:
        ppo_cfg = config.load(
            config.TrainConfig,
            _config_path(r.ppo_config, "PPO config"),
            [f"seed={r.seed}", f"ppo.n_timesteps={UNREACHABLE_TIMESTEPS}"]
            + _randomized(r.randomize),
        )
    varied = ["search.vary_episode_seed=true"] if r.randomize else []
    search_cfgs = {
        sampler: config.load(
            study_config.SearchConfig,
            _config_path(r.search_config, "search config"),
            [f"search.sampler={sampler}", f"seed={r.seed}"] + _randomized(r.randomize) + varied,
        )
        for sampler in ("cmaes", "random")
        if sampler in methods
    }
    return ppo_cfg, search_cfgs


def bench_ppo(
    request: OptimizerBenchRequest, cfg: Any, run_dir: Path, command: str, stop: Any
) -> List[Dict[str, Any]]:
    """PPO to the budget, scored twice: the policy choosing per cycle, and its gait file."""
    from dogzilla_gait.train.policy import GAIT_FILE, load_run

    r = request
    wall, sim_s = ppo_to_budget(cfg, run_dir, command, stop, r.budget_sim_s, r.progress)
    trained = load_run(run_dir, which="last")
    env = trained.make_env(target_speed_range_mps=None, max_cycles=CYCLES, randomize=r.randomize)
    chooser = trained.chooser(env)
    policy = [
        evaluate_params(
            env,
            env.base_params,
            v,
            episodes=r.episodes,
            seed=HELD_OUT_SEED,
            cycles=CYCLES,
            chooser=chooser,
        )
        for v in SPEEDS_MPS
    ]
    env.close()
    gait = _gait_results(run_dir / GAIT_FILE, r.episodes, r.randomize)
    return [row("PPO policy", policy, wall, sim_s), row("PPO gait file", gait, wall, sim_s)]


def bench_search(
    request: OptimizerBenchRequest, cfg: Any, run_dir: Path, command: str, stop: Any, label: str
) -> Optional[Dict[str, Any]]:
    """A direct search (``cfg``'s sampler) to the budget, its gait file scored (None: none)."""
    r = request
    result, wall = search_to_budget(cfg, run_dir, command, stop, r.budget_sim_s, r.progress)
    if not result.best:
        return None
    results = _gait_results(result.gait_path, r.episodes, r.randomize)
    return row(label, results, wall, result.sim_s)


def ppo_to_budget(
    cfg: Any, run_dir: Path, command: str, stop: Any, budget_sim_s: float, progress: bool
) -> Tuple[float, float]:
    """Train PPO (``cfg``, any env) until it has consumed ``budget_sim_s`` simulated
    seconds, without periodic evaluation; returns (wall s, simulated s)."""
    from dogzilla_gait.train import ppo

    t0 = time.perf_counter()
    rec = ppo.train(
        cfg,
        run_dir,
        command,
        stop=stop,
        budget_sim_s=budget_sim_s,
        progress=progress,
        evaluate_during=False,
    )
    return time.perf_counter() - t0, float(rec["progress"]["sim_s"])


def search_to_budget(
    cfg: Any, run_dir: Path, command: str, stop: Any, budget_sim_s: float, progress: bool
) -> Tuple[Any, float]:
    """Run ``cfg``'s search (its sampler) to ``budget_sim_s`` simulated seconds in
    ``run_dir``; returns (the search result with its gait file, wall s)."""
    from dogzilla_gait.train import search

    sampler = cfg.search.sampler
    url = f"sqlite:///{(run_dir / search.DB_FILE).resolve()}"
    rec = search.start_search_dir(cfg, run_dir, False, command, url, sampler)
    t0 = time.perf_counter()
    result = search.run_search(
        cfg,
        run_dir,
        rec,
        search.open_search(cfg, url, sampler),
        sampler,
        UNREACHABLE_TIMESTEPS,
        stop=stop,
        budget_sim_s=budget_sim_s,
        progress=progress,
    )
    return result, time.perf_counter() - t0
