"""Steering search: one CMA-ES study per grid command, filling a steering table (schema v2).

``dogzilla-gait search --config configs/steer.yaml --out DIR`` lands here when the config
has a ``steer:`` section. Every node of a (vx, vy, wz) grid gets a row of
:data:`~dogzilla_gait.policies.command_table.ROW_FIELDS`, searched with Optuna's
CmaEsSampler on :class:`~dogzilla_gait.envs.steer_env.DogzillaSteerEnv` (a trial is one
row held for a few cycles; its value the env's mean reward, thesis eqs. 32-34 with the
tracking error of all three axes). The left/right mirror (vy, wz) -> (-vy, -wz) halves the
work: only one node of each pair is searched and the other gets its row mirrored (the
stroke centre's y negated, gains identical). Nodes go to a process pool in waves from the
middle of the grid outwards, each warm-started (CMA-ES mean, and the first trial) at the
best row of a solved neighbour. A node no row can walk inside the limits (every period
and duty factor of the box puts a stroke outside LEG_LIMIT or turns a joint faster than
the servos follow) is written unreachable, with the reason.

Writes ``DIR/steer_table.json`` (:func:`~dogzilla_gait.policies.command_table.save_command_table`),
``DIR/steer_summary.json`` (per node: value, tracking errors, heading drift, path error,
realism gates), ``config.yaml`` and ``run.json``.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Literal, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.config import load_config, schema_fields, to_plain
from dogzilla_gait.envs.steer_cycle import (
    COMMAND_LIMITS,
    COMMAND_NAMES,
    ROW_RANGES,
    check_command_box,
    row_box,
    row_excess,
    row_gait,
    row_strokes,
)
from dogzilla_gait.envs.steer_env import DogzillaSteerEnv
from dogzilla_gait.errors import ConfigError
from dogzilla_gait.policies.command_table import ROW_FIELDS, CommandTable, TableRow
from dogzilla_gait.policies.steer import Twist

TABLE_FILE = "steer_table.json"
SUMMARY_FILE = "steer_summary.json"
Node = Tuple[int, int, int]  # indices into the grid's vx, vy and wz axes

# The env section: exactly DogzillaSteerEnv's keyword arguments (written down once).
SteerEnvConfig = dataclasses.make_dataclass(
    "SteerEnvConfig",
    [(k, h, field(default=d)) for k, (h, d) in schema_fields(DogzillaSteerEnv.__init__).items()],
    frozen=True,
)
SteerEnvConfig.__module__ = __name__
SteerEnvConfig.__doc__ = "The keyword arguments of DogzillaSteerEnv (units: its docstring)."


@dataclass(frozen=True)
class SteerGrid:
    """The commands of the table: ascending values of vx (m/s), vy (m/s), wz (rad/s).

    vy and wz must be symmetric about 0 (the mirror maps each node onto another node).
    """

    vx_mps: Tuple[float, ...] = (-0.15, 0.0, 0.1, 0.2, 0.3)
    vy_mps: Tuple[float, ...] = (-0.1, 0.0, 0.1)
    wz_radps: Tuple[float, ...] = (-1.5, -0.75, 0.0, 0.75, 1.5)

    def __post_init__(self) -> None:
        for name, values, (lo, hi) in zip(COMMAND_NAMES, self.axes, COMMAND_LIMITS):
            if not values or any(b <= a for a, b in zip(values, values[1:])):
                raise ValueError(f"grid.{name} {list(values)} must be a non-empty ascending list")
            if not (lo <= values[0] and values[-1] <= hi):
                raise ValueError(f"grid.{name} {list(values)} must lie inside [{lo:g}, {hi:g}]")
        for name, values in (("vy_mps", self.vy_mps), ("wz_radps", self.wz_radps)):
            if not np.allclose(values, [-v for v in reversed(values)], atol=1e-12):
                raise ValueError(f"grid.{name} {list(values)} must be symmetric about 0")

    @property
    def axes(self) -> Tuple[Tuple[float, ...], Tuple[float, ...], Tuple[float, ...]]:
        """The vx, vy and wz values, in that order."""
        return (self.vx_mps, self.vy_mps, self.wz_radps)

    def command(self, node: Node) -> Twist:
        """The command at grid indices ``node``."""
        return Twist(*(float(axis[i]) for axis, i in zip(self.axes, node)))

    def mirror(self, node: Node) -> Node:
        """The node of the mirrored command (vx, -vy, -wz)."""
        return (node[0], len(self.vy_mps) - 1 - node[1], len(self.wz_radps) - 1 - node[2])

    def canonical(self, node: Node) -> Node:
        """The searched one of a node and its mirror (vy > 0, or vy = 0 and wz >= 0)."""
        return max(node, self.mirror(node), key=lambda n: (n[1], n[2]))

    def nodes(self) -> List[Node]:
        """Every node, in index order."""
        shape = [len(a) for a in self.axes]
        return [
            (i, j, k) for i in range(shape[0]) for j in range(shape[1]) for k in range(shape[2])
        ]


@dataclass(frozen=True)
class SteerSettings:
    """How each node is searched.

    Attributes:
        grid: the commands (see :class:`SteerGrid`).
        n_trials: trials per searched node (CMA-ES, Optuna's CmaEsSampler).
        sigma0: CMA-ES initial step in the normalised [-1, 1] box.
        cycles: cycles of a trial; ``warmup_cycles`` of them are not scored.
        warmup_cycles: first cycles of a trial left out of the value.
        episode_seed: seed of every trial's episode, or of the first one's.
        vary_episode_seed: score trial k on seed episode_seed + k, so a search in
            randomised or disturbed worlds tunes no row to one world (the best row is
            scored again on episode_seed).
        workers: processes searching nodes at once (a wave at a time).
        realism: ``reject`` scores a row failing the turning realism gate like a fall;
            ``off`` leaves the value alone (``env.realism_weight`` grades it instead).
        feasibility_steps: periods and duty factors tried (each) to decide reachability.
    """

    grid: SteerGrid = SteerGrid()
    n_trials: int = 48
    sigma0: float = 0.3
    cycles: int = 4
    warmup_cycles: int = 1
    episode_seed: int = 0
    vary_episode_seed: bool = False
    workers: int = 2
    realism: Literal["off", "reject"] = "off"
    feasibility_steps: int = 9

    def __post_init__(self) -> None:
        if self.n_trials < 1 or self.workers < 1 or self.feasibility_steps < 2:
            raise ValueError("n_trials and workers must be >= 1, feasibility_steps >= 2")
        if not 0 <= self.warmup_cycles < self.cycles:
            raise ValueError("warmup_cycles must be in [0, cycles)")
        if not self.sigma0 > 0:
            raise ValueError("sigma0 must be positive")


@dataclass(frozen=True)
class SteerSearchConfig:
    """Everything the steering search reads; ``seed`` seeds the samplers (node n: seed + n)."""

    seed: int = 0
    env: SteerEnvConfig = SteerEnvConfig()  # type: ignore[valid-type]
    steer: SteerSettings = SteerSettings()

    def env_kwargs(self) -> Dict[str, Any]:
        """The env's keyword arguments (a fresh dict)."""
        return dataclasses.asdict(self.env)


def check_config(config: SteerSearchConfig, where: str) -> None:
    """The grid inside the env's command box, which lies inside the limits.

    Raises:
        ConfigError: names the axis.
    """
    env = config.env
    box = check_command_box(
        (env.command_vx_range_mps, env.command_vy_range_mps, env.command_wz_range_radps), where
    )
    for name, axis, (lo, hi) in zip(COMMAND_NAMES, config.steer.grid.axes, box):
        if axis[0] < lo - 1e-9 or axis[-1] > hi + 1e-9:
            raise ConfigError(
                f"{where}: steer.grid.{name} [{axis[0]:g} .. {axis[-1]:g}] leaves the env's "
                f"command box [{lo:g}, {hi:g}]",
                f"widen env.command_{name.split('_')[0]}_range or narrow the grid",
            )


def load_steer_config(path: Optional[str], overrides: Sequence[str] = ()) -> SteerSearchConfig:
    """A steering search config (YAML plus ``--set`` overrides), checked."""
    return load_config(SteerSearchConfig, path, overrides, check=check_config)


def is_steer_config(path: str) -> bool:
    """True when the YAML at ``path`` has a ``steer:`` section (the search dispatches on it)."""
    from dogzilla_gait.config import load_yaml

    return "steer" in load_yaml(path)


# ---------------------------------------------------------------------------------------
# One node (runs in a worker process)
# ---------------------------------------------------------------------------------------
_ENV: Dict[str, DogzillaSteerEnv] = {}  # this process's env, built once per config


def _worker_env(kwargs: Dict[str, Any]) -> DogzillaSteerEnv:
    key = repr(sorted(kwargs.items()))
    if key not in _ENV:
        _ENV.clear()
        _ENV[key] = DogzillaSteerEnv(**{**kwargs, "command": None})
    return _ENV[key]


def score_row(
    env: DogzillaSteerEnv,
    row: Dict[str, float],
    command: Twist,
    settings: SteerSettings,
    infos: Optional[List[Dict[str, Any]]] = None,
    trial: int = 0,
) -> float:
    """Mean reward of the scored cycles of one row held on ``command`` in trial ``trial``'s
    world (``settings.vary_episode_seed``); a fall charges W for every scored cycle it cuts off
    (falling never pays), a row that fails the realism gate (``realism: reject``) scores
    as a fall in its first scored cycle."""
    seed = settings.episode_seed + (trial if settings.vary_episode_seed else 0)
    env.reset(seed=seed, options={"command": command.as_array().tolist()})
    scored = settings.cycles - settings.warmup_cycles
    total, measured = 0.0, []
    for cycle in range(settings.cycles):
        _, reward, terminated, _, info = env.step_row(row)
        if cycle >= settings.warmup_cycles:
            total += float(reward) - info.get("reward_termination", 0.0)
            measured.append(info)
        if terminated:
            total -= env.worst_cycle_cost * (
                settings.cycles - 1 - max(cycle, settings.warmup_cycles - 1)
            )
            total -= env.fall_penalty if cycle < settings.warmup_cycles else 0.0
            break
    if infos is not None:
        infos.extend(measured)
    failed = any(i.get("realism_violations") for i in measured)
    if settings.realism == "reject" and failed:
        return min(total / scored, -env.worst_cycle_cost - env.fall_penalty)
    return total / scored


def reachability(
    env: DogzillaSteerEnv, command: Twist, steps: int
) -> Tuple[str, Optional[Dict[str, float]]]:
    """Why no row walks ``command`` inside the limits ("" when one does), and the first
    row found that does (None when none does; a search can start there).

    Tries every period and duty factor of the box (``steps`` each, gains 1, the lowest
    step height the search may choose, the env's other row fields): a row is possible
    when its strokes stay inside LEG_LIMIT and its joints inside the servo speed
    (:func:`~dogzilla_gait.envs.steer_cycle.row_strokes`).
    """
    t_lo, t_hi = (float(end[0]) for end in row_box(("period_s",), env.control_period_s))
    b_lo, b_hi = ROW_RANGES["beta"]
    zm = env.base_row["zm_mm"]
    if "zm_mm" in env.action_fields:  # a lower step asks less speed of the servos
        zm = min(zm, ROW_RANGES["zm_mm"][0])
    row = {**env.base_row, "zm_mm": zm, "gain_vx": 1.0, "gain_vy": 1.0, "gain_wz": 1.0}
    reasons = {}
    for period in np.linspace(t_lo, t_hi, steps):
        for beta in np.linspace(b_lo, b_hi, steps):
            values = {**row, "period_s": float(period), "beta": float(beta)}
            reason = refusal(env, values, command)
            if not reason:
                return "", values
            reasons[(float(period), float(beta))] = reason
    short, long_ = reasons[(t_lo, b_lo)], reasons[(t_hi, b_lo)]
    detail = short if short == long_ else f"at T {t_lo:g} s: {short}; at T {t_hi:g} s: {long_}"
    why = f"no period in [{t_lo:g}, {t_hi:g}] s and beta in [{b_lo:g}, {b_hi:g}]: {detail}"
    return why, None


def search_node(job: Dict[str, Any]) -> Dict[str, Any]:
    """Search one node (a worker's job): reachability, then CMA-ES from the warm start."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    settings: SteerSettings = job["settings"]
    env = _worker_env(job["env_kwargs"])
    command = Twist(*job["command"])
    t0 = time.perf_counter()
    reason, feasible = reachability(env, command, settings.feasibility_steps)
    if feasible is None:
        return {"node": job["node"], "reason": reason, "wall_s": time.perf_counter() - t0}
    # a neighbour's row this command cannot use: start where the limits hold instead
    warm = job["warm_row"] if not refusal(env, job["warm_row"], command) else feasible
    x0 = env.row_to_action(warm)
    names = [f"a{i}" for i in range(len(env.action_fields))]
    with warnings.catch_warnings():  # x0 and sigma0: deprecated in Optuna 4.9, still there
        warnings.simplefilter("ignore", FutureWarning)
        sampler = optuna.samplers.CmaEsSampler(
            x0=dict(zip(names, x0.astype(float).tolist())),
            sigma0=settings.sigma0,
            seed=job["seed"],
            warn_independent_sampling=False,
        )
    study = optuna.create_study(direction="maximize", sampler=sampler)
    for start in (x0, env.row_to_action(feasible)):
        study.enqueue_trial(dict(zip(names, start.astype(float).tolist())))

    def objective(trial: Any) -> float:
        row = env.action_to_row(np.array([trial.suggest_float(n, -1.0, 1.0) for n in names]))
        refused = refusal(env, row, command)
        trial.set_user_attr("refused", refused)
        if refused:  # deploy would not send it: below any row that runs, unsimulated,
            # and the lower the farther past the limits (a slope back inside for CMA-ES)
            return -env.worst_cycle_cost - env.fall_penalty - 1.0 - excess(env, row, command)
        return score_row(env, row, command, settings, trial=trial.number)

    study.optimize(objective, n_trials=settings.n_trials)
    runs = [t for t in study.trials if t.value is not None and not t.user_attrs["refused"]]
    if not runs:
        why = study.trials[0].user_attrs["refused"]
        reason = f"none of {len(study.trials)} trials found a row inside the limits ({why})"
        return {"node": job["node"], "reason": reason, "wall_s": time.perf_counter() - t0}
    top = max(runs, key=lambda t: t.value)
    best = env.action_to_row(np.array([top.params[n] for n in names]))
    infos: List[Dict[str, Any]] = []
    value = score_row(env, best, command, settings, infos)
    return {
        "node": job["node"],
        "row": best,
        "value": value,
        "metrics": node_metrics(infos),
        "wall_s": time.perf_counter() - t0,
    }


def excess(env: DogzillaSteerEnv, row: Dict[str, float], command: Twist) -> float:
    """How far past deploy's limits ``row`` is for ``command`` or its mirror image
    (:func:`~dogzilla_gait.envs.steer_cycle.row_excess`, the larger), 0 when it is sent."""
    return max(
        row_excess(row_gait(values, *env.categorical), twist, values, env.control_period_s)
        for values, twist in ((row, command), (mirror_row(row), command.mirrored()))
    )


def refusal(env: DogzillaSteerEnv, row: Dict[str, float], command: Twist) -> str:
    """Why deploy would refuse ``row`` for ``command``, or its mirror image for the
    mirrored command (the table holds both), "" when it would send them."""
    for values, twist in ((row, command), (mirror_row(row), command.mirrored())):
        strokes, reason = row_strokes(
            row_gait(values, *env.categorical), twist, values, env.control_period_s
        )
        if strokes is None:
            return reason
    return ""


def node_metrics(infos: List[Dict[str, Any]]) -> Dict[str, Any]:
    """The best row's tracking over its scored cycles: rms errors, the last cycle's
    heading drift and path error, the realism gates failed."""
    ran = [i for i in infos if "vx_error_mps" in i]
    if not ran:
        return {"cycles": 0}

    def rms(key: str) -> float:
        return float(math.sqrt(np.mean([i[key] ** 2 for i in ran])))

    return {
        "cycles": len(ran),
        "vx_error_rms_mps": rms("vx_error_mps"),
        "vy_error_rms_mps": rms("vy_error_mps"),
        "wz_error_rms_radps": rms("wz_error_radps"),
        "heading_drift_deg": float(ran[-1]["heading_drift_deg"]),
        "path_error_m": float(ran[-1]["path_error_m"]),
        "realism_violations": sorted({g for i in ran for g in i["realism_violations"]}),
        "fell": any(i.get("fell") for i in ran),
    }


# ---------------------------------------------------------------------------------------
# The grid: waves, warm starts, the mirror
# ---------------------------------------------------------------------------------------
def mirror_row(row: Dict[str, float]) -> Dict[str, float]:
    """A row's left/right mirror image: the stroke centre's y negated, the rest (gains
    included) the same (the gait's phases are mirror-symmetric up to half a cycle)."""
    return {**row, "y_centre_mm": 0.0 - row["y_centre_mm"]}


def waves(grid: SteerGrid) -> List[List[Node]]:
    """The searched (canonical) nodes in waves: breadth-first from the node nearest the
    standing command (0, 0, 0), so each node has a neighbour solved in the wave before."""
    nodes = sorted({grid.canonical(n) for n in grid.nodes()})
    start = min(nodes, key=lambda n: sum(abs(grid.axes[a][n[a]]) for a in range(3)))
    depth = {start: 0}
    frontier = [start]
    while frontier:
        nxt = []
        for node in frontier:
            for other in neighbours(grid, node):
                if other not in depth:
                    depth[other] = depth[node] + 1
                    nxt.append(other)
        frontier = nxt
    out: List[List[Node]] = [[] for _ in range(max(depth.values()) + 1)]
    for node in nodes:
        out[depth[node]].append(node)
    return out


def neighbours(grid: SteerGrid, node: Node) -> List[Node]:
    """The canonical forms of a node's grid neighbours (one index apart on one axis)."""
    out = []
    for axis in range(3):
        for step in (-1, 1):
            other = list(node)
            other[axis] += step
            if 0 <= other[axis] < len(grid.axes[axis]):
                out.append(grid.canonical((other[0], other[1], other[2])))
    return out


def warm_row(
    grid: SteerGrid, node: Node, solved: Dict[Node, Dict[str, Any]], base: Dict[str, float]
) -> Dict[str, float]:
    """The best row of the best-scoring solved neighbour (``base`` when there is none)."""
    rows = [solved[n] for n in neighbours(grid, node) if "row" in solved.get(n, {})]
    if not rows:
        return dict(base)
    return dict(max(rows, key=lambda r: r["value"])["row"])


def search_grid(
    config: SteerSearchConfig, progress: bool = True
) -> Tuple[Dict[Node, Dict[str, Any]], float]:
    """Search every canonical node, wave by wave in a process pool; returns the results
    by node and the wall time, s."""
    s = config.steer
    grid = s.grid
    kwargs = config.env_kwargs()
    base = DogzillaSteerEnv(**{**kwargs, "command": None})
    base_row = dict(base.base_row)
    base.close()
    solved: Dict[Node, Dict[str, Any]] = {}
    t0 = time.perf_counter()
    index = {n: i for i, n in enumerate(grid.nodes())}
    with concurrent.futures.ProcessPoolExecutor(max_workers=s.workers) as pool:
        for number, wave in enumerate(waves(grid)):
            jobs = [
                {
                    "node": node,
                    "command": tuple(grid.command(node).as_array().tolist()),
                    "warm_row": warm_row(grid, node, solved, base_row),
                    "settings": s,
                    "env_kwargs": kwargs,
                    "seed": config.seed + index[node],
                }
                for node in wave
            ]
            for result in pool.map(search_node, jobs):
                solved[result["node"]] = result
            if progress:
                print(
                    f"wave {number}: {len(wave)} nodes, {time.perf_counter() - t0:.0f} s",
                    flush=True,
                )
    return solved, time.perf_counter() - t0


def build_table(config: SteerSearchConfig, solved: Dict[Node, Dict[str, Any]]) -> CommandTable:
    """The steering table of the results: every node, a mirrored row for the other half."""
    from dogzilla_gait.policies.gait_file import model_hash

    grid = config.steer.grid
    rows: Dict[Node, TableRow] = {}
    for node in grid.nodes():
        canon = grid.canonical(node)
        result = solved[canon]
        command = grid.command(node)
        if "row" not in result:
            rows[node] = TableRow(command, None, result["reason"])
            continue
        row = result["row"] if canon == node else mirror_row(result["row"])
        gait = (config.env.gait, config.env.shape, config.env.phase_order)
        _, why = row_strokes(row_gait(row, *gait), command, row, config.env.control_period_s)
        if why:  # a model that is not quite symmetric: the mirror is not sent
            rows[node] = TableRow(command, None, f"the mirrored row: {why}")
            continue
        metrics = {**result["metrics"], "value": result["value"], "mirrored": canon != node}
        rows[node] = TableRow(command, tuple(float(row[f]) for f in ROW_FIELDS), "", metrics)
    env = config.env
    return CommandTable(
        axes=grid.axes,
        rows=rows,
        gait=env.gait,
        shape=env.shape,
        phase_order=env.phase_order,
        sample_period_s=env.control_period_s,
        model_hash=model_hash(calibration=env.calibration),
        source="dogzilla-gait search (steering, CMA-ES per node)",
        metadata={"steer": to_plain(config.steer), "searched_fields": list(env.action_fields)},
    )


@dataclass
class SteerResult:
    """What a steering search produced."""

    table_path: Path
    summary_path: Path
    nodes: int
    searched: int
    unreachable: int
    wall_s: float


def run_steer_search(
    config: SteerSearchConfig, out_dir: Path, command_line: str, progress: bool = True
) -> SteerResult:
    """Search the grid into a new ``out_dir``: the table, the summary, config and run record."""
    from dogzilla_gait.atomic import write_json_atomic
    from dogzilla_gait.policies.command_table import save_command_table
    from dogzilla_gait.train.run_dir import RunDir

    run = RunDir.create(out_dir, config, command_line, kind_of_search="steer")
    solved, wall = search_grid(config, progress)
    table = build_table(config, solved)
    table_path = save_command_table(out_dir / TABLE_FILE, table)
    summary = {
        "wall_s": round(wall, 2),
        "workers": config.steer.workers,
        "nodes": [
            {**row.to_dict(), "searched": node == config.steer.grid.canonical(node)}
            for node, row in sorted(table.rows.items())
        ],
    }
    summary_path = write_json_atomic(out_dir / SUMMARY_FILE, summary)
    unreachable = sum(1 for row in table.rows.values() if not row.reachable)
    run.finish("finished", progress={"wall_s": round(wall, 2)})
    return SteerResult(table_path, summary_path, len(table.rows), len(solved), unreachable, wall)
