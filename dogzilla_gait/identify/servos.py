"""Fit servo dynamics to the commands and read-backs of ``calibrate --stand | --floor``.

The pieces: :mod:`~dogzilla_gait.identify.servo_logs` reads the logs into segments,
:mod:`~dogzilla_gait.identify.servo_replay` replays them in MuJoCo for a batch of
parameter sets and scores them where the robot measured (each read's time, rounded to
the read-back's byte), :mod:`~dogzilla_gait.identify.servo_sim` writes the logs a hidden
robot would give.

The cost is the RMS error of the simulated angles, each rounded to its read-back's byte,
over the fitted segments. The parameters live in a box normalised to [0, 1] (gains,
friction, armature and speed limit on a log scale around the nominal servo; delay and
deadband linear), one set shared by every joint or one per joint kind. The search:

1. CMA-ES (the ``cmaes`` package), short runs from the nominal servo and from copies of
   it moved along the armature axis, the best run refined (:func:`_restart_jobs`): the cost
   has more than one valley, and a run ends in the one it starts near
   (:func:`valley_starts`).
2. The same again at 1.6 times the population (:func:`populations`): which valley a run
   ends in depends on its population as well as on its start.
3. The end of every run polished by least squares on the distance outside the byte bins
   (:func:`polish`): the rounded cost is flat in patches, the distance is continuous,
   and its robust loss keeps a few reads the link delayed from pulling the gains. Every
   end gets a short polish as soon as its run ends, the lowest two a full one
   (:func:`_screen_jobs`).
4. The best polished point polished again from hops of 3 ms either way along the delay
   and x1.58 either way along kp (:func:`hops`): the continuous cost has minima further
   apart along those two axes than a local step crosses.

The lowest of the polished points is the fit. All candidates of a generation are rolled
out at once (``mujoco.rollout`` over one model copy each), and the runs that do not
depend on each other (the short runs of both passes, the two refinements, the polishes,
the bootstrap refits) run side by side, one on each CPU (:func:`side_by_side`), so the
work between rollouts does not leave a CPU idle.

kp, kv + damping and friction are searched relative to the armature (:func:`_scaled`):
scaled together they leave a servo's response almost unchanged. Each session is replayed
in one piece (:func:`~dogzilla_gait.identify.servo_replay.join_sessions`), so the fit sees
the weak effects that break that scaling (the links' inertia, the 0.44 N·m torque limit,
gravity) rather than half-byte errors at every segment's start. No prior pulls any
parameter towards the nominal servo; ``damping`` stays nominal, since below the torque
limit the read-backs identify only ``kv + damping`` (:func:`gain_errors`). The cost's
lowest minimum lies in a narrow basin the search does not always find: ``bench servos``
measures how often it does (``docs/results/servo-identification.md``).

Every third segment is held out of the fit: ``rmse_before_rad`` (the nominal servo) and
``rmse_after_rad`` (the fit) are measured on those. The spread of each parameter is the
standard deviation over a bootstrap: fits restarted at the optimum on resampled segments.
"""

from __future__ import annotations

import datetime
import logging
import os
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from dogzilla_gait.errors import ParameterError
from dogzilla_gait.identify.servo_logs import ServoLogs, Window
from dogzilla_gait.identify.servo_replay import Replay, outside_bin_residuals, rmse, window_errors
from dogzilla_gait.policies.calibration_data import (
    DEFAULT_KINEMATICS,
    NOMINAL_SERVO,
    Kinematics,
    ServoParams,
    Servos,
)
from dogzilla_gait.policies.kinematics import JOINT_NAMES

# Fitted parameters and their search box: (low, high, log scale). Gains, friction,
# armature and speed relative to the nominal servo; delay and deadband absolute.
FITTED = ("kp", "kv", "frictionloss", "armature", "delay_s", "deadband_rad", "max_speed_radps")
BOX = {
    "kp": (0.3, 3.0, True),
    "kv": (0.2, 5.0, True),
    "frictionloss": (0.05, 10.0, True),
    "armature": (0.1, 10.0, True),
    "delay_s": (0.0, 0.15, False),
    "deadband_rad": (0.0, 0.05, False),
    "max_speed_radps": (2.0, 40.0, True),
}
RELATIVE = ("kp", "kv", "frictionloss", "armature")  # box relative to the nominal value
KV_FLOOR = 0.05  # kv never below this factor on the nominal (the box's scaled low end)
SHARINGS = ("shared", "per-kind")
HELD_OUT_EVERY = 3  # segments 2, 5, 8, ... are held out of the fit
DEFAULT_GENERATIONS = 50  # per restart
DEFAULT_POPULATION = 10
DEFAULT_RESTARTS = 3
# The restarts run twice: at the population given, then at POPULATION_GROWTH times it
# (the growing population of IPOP-CMA-ES, Auger and Hansen 2005). :func:`_restart_jobs`
# says why.
POPULATION_GROWTH = 1.6
STALL_GENERATIONS = 10  # stop a run whose best improved less than STALL_TOL in this many
STALL_TOL = 0.002
DEFAULT_BOOTSTRAP = 3
DEFAULT_SIGMA = 0.3
POLISH_EVALUATIONS = 40  # least-squares steps after CMA-ES (each a Jacobian's batch)
# Every start is polished for POLISH_SCREEN evaluations, the POLISH_KEEP lowest of them on
# to POLISH_EVALUATIONS (:func:`polish_screened`): two, one for each CPU.
POLISH_SCREEN = 8
POLISH_KEEP = 2
POLISH_STEP = 2e-3  # forward-difference step of that Jacobian, in box units
# The polish's loss: Cauchy, quadratic up to about POLISH_F_SCALE outside the bin and
# flat beyond. A read the link delayed (a descheduled process: 10-45 mrad on a few
# reads of a fast step) then does not pull the gains as it would by its square.
POLISH_LOSS = "cauchy"
POLISH_F_SCALE = 0.002  # rad: a read 0.2 ms off on a joint turning 10 rad/s
# The best polished point is polished again from copies of it moved along the two axes
# the cost's minima lie apart on (:func:`hops`): the delay by DELAY_HOP_S either way and
# kp (relative to the armature: the servo's natural frequency) by the factor KP_HOP
# either way, HOP_ROUNDS times while that lowers its cost (one: a second round lowered
# it by at most 0.001 mrad on the sessions of docs/results/servo-identification.md).
DELAY_HOP_S = 0.003
KP_HOP = 10**0.2  # x1.58: a fifth of the kp axis, which spans a decade
HOP_ROUNDS = 1
# Progress (stage, generation, best cost) goes to this logger; `fit` prints it.
LOG = logging.getLogger(__name__)
# A CMA-ES run reports its best cost every this many generations (and when it ends).
PROGRESS_EVERY = 10


def _groups(sharing: str) -> List[Tuple[str, ...]]:
    """Joint kinds that share one parameter set."""
    return [JOINT_NAMES] if sharing == "shared" else [(name,) for name in JOINT_NAMES]


def _nominal_value(key: str) -> float:
    return float(getattr(NOMINAL_SERVO, key))


def _box_ends(key: str) -> Tuple[float, float, bool]:
    """``key``'s axis of the box: low and high value, and whether it is a log scale."""
    lo, hi, log = BOX[key]
    if key in RELATIVE:
        lo, hi = lo * _nominal_value(key), hi * _nominal_value(key)
    return lo, hi, log


def _box_value(key: str, x: float) -> float:
    """The value of unit coordinate ``x`` on ``key``'s axis of the box."""
    lo, hi, log = _box_ends(key)
    return lo * (hi / lo) ** x if log else lo + x * (hi - lo)


def _box_coordinate(key: str, value: float) -> float:
    """The unit coordinate of ``value`` on ``key``'s axis (clipped into the box)."""
    lo, hi, log = _box_ends(key)
    v = float(np.clip(value, lo, hi))
    return float(np.log(v / lo) / np.log(hi / lo) if log else (v - lo) / (hi - lo))


def _unit_step(key: str, move: float) -> float:
    """The unit distance along ``key``'s axis that moves its value by ``move``: a factor
    on a log scale, an amount on a linear one."""
    lo, hi, log = _box_ends(key)
    return float(np.log(move) / np.log(hi / lo) if log else move / (hi - lo))


def _scaled(values: Dict[str, float]) -> Dict[str, float]:
    """Box values to servo parameters: kp, kv + damping and frictionloss times the
    armature's factor on the nominal servo.

    Scaling kp, the total damping, friction and inertia together leaves a servo's
    response almost unchanged (only the links' inertia, gravity and the torque limit
    tell), so the search moves along that valley on one axis (armature) and across it on
    the others, instead of needing all four to move together.
    """
    c = values["armature"] / NOMINAL_SERVO.armature
    d = NOMINAL_SERVO.damping
    out = dict(values)
    out["kp"] = values["kp"] * c
    out["kv"] = max((values["kv"] + d) * c - d, KV_FLOOR * NOMINAL_SERVO.kv)
    out["frictionloss"] = values["frictionloss"] * c
    return out


def to_unit(servos: Servos, sharing: str) -> np.ndarray:
    """A calibration's parameters as a point of the unit box (first kind of each group)."""
    out = []
    d = NOMINAL_SERVO.damping
    for group in _groups(sharing):
        p = getattr(servos, group[0])
        c = p.armature / NOMINAL_SERVO.armature
        box = {key: float(getattr(p, key)) for key in FITTED}
        box.update(kp=p.kp / c, kv=(p.kv + d) / c - d, frictionloss=p.frictionloss / c)
        out.extend(_box_coordinate(key, box[key]) for key in FITTED)
    return np.array(out)


def from_unit(u: np.ndarray, sharing: str) -> Servos:
    """The servo section of a point of the unit box (damping nominal)."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    kinds: Dict[str, ServoParams] = {}
    for g, group in enumerate(_groups(sharing)):
        box = {key: _box_value(key, float(u[g * len(FITTED) + i])) for i, key in enumerate(FITTED)}
        for name in group:
            kinds[name] = ServoParams(damping=NOMINAL_SERVO.damping, **_scaled(box))
    return Servos(**kinds)


def _cma(
    replay: Replay,
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    mean: np.ndarray,
    sigma: float,
    generations: int,
    population: int,
    seed: int,
    stage: str = "CMA-ES",
) -> Tuple[np.ndarray, float, int]:
    """CMA-ES in the unit box; returns the best point, its cost and the evaluations.

    Stops early when the best cost has not improved by STALL_TOL in STALL_GENERATIONS.
    Logs its best cost under ``stage`` every PROGRESS_EVERY generations.
    """
    from cmaes import CMA

    bounds = np.tile([0.0, 1.0], (len(mean), 1))
    optimizer = CMA(
        mean=np.clip(mean, 0.01, 0.99),
        sigma=sigma,
        bounds=bounds,
        seed=seed,
        population_size=population,
    )
    best, best_cost, evaluations = mean.copy(), np.inf, 0
    history: List[float] = []
    for generation in range(1, generations + 1):
        points = [optimizer.ask() for _ in range(optimizer.population_size)]
        candidates = [from_unit(x, sharing) for x in points]
        errors = window_errors(replay, candidates, windows)
        costs = rmse(errors, weights)
        evaluations += len(points)
        optimizer.tell([(x, float(c)) for x, c in zip(points, costs)])
        i = int(np.argmin(costs))
        if costs[i] < best_cost:
            best, best_cost = points[i].copy(), float(costs[i])
        history.append(best_cost)
        stalled = (
            len(history) > STALL_GENERATIONS
            and history[-1] > (1 - STALL_TOL) * history[-1 - STALL_GENERATIONS]
        )
        done = optimizer.should_stop() or stalled or generation == generations
        if done or generation % PROGRESS_EVERY == 0:
            LOG.info("%s: generation %d, best RMSE %.2f mrad", stage, generation, 1e3 * best_cost)
        if done:
            break
    return best, best_cost, evaluations


def populations(population: int) -> Tuple[int, int]:
    """The two passes' CMA-ES populations: ``population`` and POPULATION_GROWTH times it."""
    return population, int(round(population * POPULATION_GROWTH))


def short_generations(generations: int) -> int:
    """The generations of each short run of :func:`_restart_jobs`."""
    return max(3, generations // 2)


def search_plan(population: int, restarts: int, generations: int, sharing: str) -> str:
    """The search :func:`fit_servos` runs, in words for the user."""
    sizes = " and ".join(map(str, populations(population)))
    return (
        f"CMA-ES at populations {sizes}: at each, {restarts} runs of up to "
        f"{short_generations(generations)} generations, the best refined for up to "
        f"{generations}; {sharing} parameters"
    )


def valley_starts(start: np.ndarray, restarts: int) -> List[np.ndarray]:
    """``start`` and ``restarts - 1`` copies of it whose armature coordinate is moved a
    quarter of the box at a time, alternately up and down (0.75, 0.25, then the ends).

    In the box's coordinates the armature axis is the valley along which kp, kv +
    damping, friction and inertia slide together (:func:`_scaled`): the cost changes
    little along it, CMA-ES moves along it slowly, and a run ends in the stretch of the
    valley it started in. Starts spread along that axis, the other parameters those of
    ``start``, reach the other stretches; random points of the box would instead put the
    delay and the deadband far from where every run from ``start`` finds them.
    """
    axis = FITTED.index("armature")
    out: List[np.ndarray] = []
    for r in range(restarts):
        mean = np.array(start, dtype=float)
        if r > 0:
            side = 1.0 if r % 2 else -1.0
            mean[axis :: len(FITTED)] += side * 0.25 * ((r + 1) // 2)
        out.append(np.clip(mean, 0.0, 1.0))
    return out


def hops(point: np.ndarray) -> List[np.ndarray]:
    """Copies of ``point`` with the delay moved DELAY_HOP_S down and up, and kp (relative
    to the armature) divided and multiplied by KP_HOP, in every group.

    The polish's cost has minima apart along these two axes, further than a local step
    crosses: a stiffer, quicker servo that starts later reaches a step's end
    at the same time as a softer one that starts sooner (minima a few milliseconds
    apart), and a servo of a higher natural frequency with more friction and a longer
    delay follows the steps and chirps almost as well as the true one.
    """
    out = []
    for key, move in (("delay_s", DELAY_HOP_S), ("kp", KP_HOP)):
        for side in (-1.0, 1.0):
            moved = np.array(point, dtype=float)
            moved[FITTED.index(key) :: len(FITTED)] += side * _unit_step(key, move)
            out.append(np.clip(moved, 0.0, 1.0))
    return out


class _Jobs:
    """Jobs for :func:`side_by_side` and what each waits for, added one at a time."""

    def __init__(self) -> None:
        self.jobs: List[Callable[[Replay, List[Any]], Any]] = []
        self.after: List[Tuple[int, ...]] = []

    def add(self, job: Callable[[Replay, List[Any]], Any], after: Sequence[int] = ()) -> int:
        """Add ``job``, to start once the jobs ``after`` have ended: its index."""
        self.jobs.append(job)
        self.after.append(tuple(after))
        return len(self.jobs) - 1

    def run(self, replays: Sequence[Replay]) -> List[Any]:
        """Every job's result, side by side on ``replays``."""
        return side_by_side(replays, self.jobs, self.after)


# The jobs of :func:`_restart_jobs`: per pass (by population index), its short runs and
# its refined run.
RestartJobs = Tuple[Tuple[int, ...], Dict[int, List[int]], Dict[int, int]]


def _restart_jobs(
    graph: _Jobs,
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    start: np.ndarray,
    generations: int,
    population: int,
    restarts: int,
    seed: int,
) -> RestartJobs:
    """Add to ``graph`` two passes of CMA-ES, at each of :func:`populations`: short runs
    (``generations // 2``) from ``start`` and from ``restarts - 1`` copies of it moved
    along the armature axis (:func:`valley_starts`), then the pass's best run on for
    ``generations`` at a third of the step size. Returns the populations and each pass's
    jobs (:func:`_restart_results` reads their results).

    The cost has a second valley, stiffer, more damped and faster servos: above about
    10 rad/s a large step is held to the same speed by the torque limit and the joint
    damping as by the servo's speed limit, so kv and the speed limit trade against
    friction. Short runs find the valleys; only the best is refined. Which valley a
    run ends in depends on its population as well as on its start, and neither
    population reaches the truth's narrow basin on every log, so both passes run.
    The runs are independent but for each refinement, which waits for its pass's short
    runs; the larger population's pass comes first, so that its longer refinement
    starts while the other pass's short runs go on.
    """
    sizes = populations(population)
    starts = valley_starts(start, restarts)
    order = sorted(range(len(sizes)), key=lambda p: -sizes[p])  # the larger pass first
    short_jobs: Dict[int, List[int]] = {}
    for p in order:
        short_jobs[p] = []
        for r, mean in enumerate(starts):
            stage = f"CMA-ES population {sizes[p]}, run {r + 1}/{restarts}"
            short = (mean, DEFAULT_SIGMA, short_generations(generations), sizes[p], seed + r)
            short_jobs[p].append(graph.add(_cma_job(windows, weights, sharing, short, stage)))
    refine_jobs: Dict[int, int] = {}
    for p in order:
        stage = f"CMA-ES population {sizes[p]}, refining the best run"
        job = _refine_job(windows, weights, sharing, short_jobs[p], generations, sizes[p],
                          seed + restarts, stage)  # fmt: skip
        refine_jobs[p] = graph.add(job, short_jobs[p])
    return sizes, short_jobs, refine_jobs


def _end_jobs(runs: RestartJobs) -> List[int]:
    """The jobs of every run's end: each pass's short runs, then its refined run."""
    sizes, short_jobs, refine_jobs = runs
    return [j for p in range(len(sizes)) for j in short_jobs[p] + [refine_jobs[p]]]


def _restart_results(
    done: List[Any], runs: RestartJobs
) -> Tuple[np.ndarray, float, int, List[np.ndarray]]:
    """From the results of :func:`_restart_jobs`: the best point, its cost, the
    evaluations and every run's end (:func:`_end_jobs`' order)."""
    sizes, short_jobs, refine_jobs = runs
    jobs = _end_jobs(runs)
    best, best_cost, evaluations = done[jobs[0]][0], np.inf, 0
    for p in range(len(sizes)):
        short, last = [done[i] for i in short_jobs[p]], done[refine_jobs[p]]
        pass_best = _best_run(short)
        evaluations += sum(n for _, _, n in short) + last[2]
        for point, cost in ((pass_best[0], pass_best[1]), (last[0], last[1])):
            if cost < best_cost:
                best, best_cost = point, cost
    return best, best_cost, evaluations, [done[j][0] for j in jobs]


def _best_run(runs: Sequence[Tuple[np.ndarray, float, int]]) -> Tuple[np.ndarray, float, int]:
    """The run of lowest cost (the first of equal costs)."""
    return min(runs, key=lambda run: run[1])


def _cma_job(
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    run: Tuple[np.ndarray, float, int, int, int],
    stage: str,
) -> Callable[[Replay, List[Any]], Tuple[np.ndarray, float, int]]:
    """A :func:`side_by_side` job: one CMA-ES run (mean, sigma, generations, population,
    seed)."""
    mean, sigma, gens, size, run_seed = run
    return lambda replay, _: _cma(
        replay, windows, weights, sharing, mean, sigma, gens, size, run_seed, stage
    )


def _refine_job(
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    short: Sequence[int],
    generations: int,
    size: int,
    run_seed: int,
    stage: str,
) -> Callable[[Replay, List[Any]], Tuple[np.ndarray, float, int]]:
    """A :func:`side_by_side` job: CMA-ES from the best of the jobs ``short`` at a third
    of the step size."""

    def run(replay: Replay, done: List[Any]) -> Tuple[np.ndarray, float, int]:
        point = _best_run([done[i] for i in short])[0]
        return _cma(replay, windows, weights, sharing, point, DEFAULT_SIGMA / 3, generations,
                    size, run_seed, stage)  # fmt: skip

    return run


def side_by_side(
    replays: Sequence[Replay],
    jobs: Sequence[Callable[[Replay, List[Any]], Any]],
    after: Optional[Sequence[Tuple[int, ...]]] = None,
) -> List[Any]:
    """Each job's result, in order, the jobs run as many at once as there are ``replays``.

    A job is called with a replay no other job uses meanwhile and the list of results so
    far; it starts once the jobs ``after[i]`` have ended (a free replay takes the first
    job whose wait is over). Rollouts and most of numpy run without Python's lock, so
    searches side by side, each on a replay of one thread, keep every CPU busy through
    the work between rollouts that a single search does on one CPU (its control paths,
    its byte rounding, least squares' single-point scores). A replay does not depend on
    its threads, so the results do not depend on how many run at once.
    """
    waits = [set(a) for a in after] if after is not None else [set() for _ in jobs]
    out: List[Any] = [None] * len(jobs)
    pending = list(range(len(jobs)))
    ended: set = set()
    failed: List[BaseException] = []
    change = threading.Condition()

    def work(replay: Replay) -> None:
        while True:
            with change:
                while not failed and pending:
                    ready = [i for i in pending if waits[i] <= ended]
                    if ready:
                        break
                    change.wait()
                if failed or not pending:
                    return
                i = ready[0]
                pending.remove(i)
            try:
                result = jobs[i](replay, out)
            except BaseException as exc:  # re-raised in the caller's thread below
                with change:
                    failed.append(exc)
                    change.notify_all()
                return
            with change:
                out[i] = result
                ended.add(i)
                change.notify_all()

    workers = [threading.Thread(target=work, args=(r,)) for r in replays[1 : len(jobs)]]
    for worker in workers:
        worker.start()
    try:
        work(replays[0])
    finally:
        for worker in workers:
            worker.join()
    if failed:
        raise failed[0]
    return out


def polish(
    replay: Replay,
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    start: np.ndarray,
    evaluations: int = POLISH_EVALUATIONS,
) -> Tuple[np.ndarray, float, int]:
    """Least squares (SciPy's trust-region reflective, in the unit box) from ``start`` on
    :func:`~dogzilla_gait.identify.servo_replay.outside_bin_residuals`.

    CMA-ES on the rounded cost finds the valley but crawls along it: the rounded angles
    move in byte steps, so the cost is flat in patches, and kp, kv + damping and the
    inertia trade along one direction. The distance outside the byte bins is continuous,
    and a Jacobian by forward differences (one batch of ``dim`` rollouts) follows the
    valley's floor. It has local minima of its own (a quicker speed limit with a longer
    delay, on the steps; a stiffer servo with more friction), so :func:`fit_servos`
    polishes the end of every CMA-ES run and then the best of them from its
    :func:`hops`. The loss is robust (POLISH_LOSS, POLISH_F_SCALE): a few reads the link
    delayed do not pull the gains.
    Returns the point, its cost as an RMS (``sqrt(2 * cost / n)``, rad: the RMS of the
    residuals where they are small against POLISH_F_SCALE) and the rollouts it took.
    """
    from scipy.optimize import least_squares

    dim = len(start)
    if replay.batch < dim + 1:
        raise ValueError(f"a batch of {replay.batch} for a Jacobian of {dim} parameters")
    eye = np.eye(dim)
    rollouts = 0
    last: List[Tuple[np.ndarray, np.ndarray]] = []  # the point least squares last scored

    def residuals(points: Sequence[np.ndarray]) -> np.ndarray:
        nonlocal rollouts
        rollouts += len(points)
        candidates = [from_unit(u, sharing) for u in points]
        return outside_bin_residuals(replay, candidates, windows, weights)

    def scored(u: np.ndarray) -> np.ndarray:
        r = residuals([u])[0]
        last[:] = [(u.copy(), r)]
        return r

    def jacobian(u: np.ndarray) -> np.ndarray:
        # Least squares asks for the Jacobian where it has just scored: that point's
        # residuals are reused (the replay does not depend on the batch), so a batch of
        # dim rollouts (the two cores' even share) instead of dim + 1.
        steps = np.where(u + POLISH_STEP <= 1.0, POLISH_STEP, -POLISH_STEP)
        moved = [u + steps[i] * eye[i] for i in range(dim)]
        if last and np.array_equal(last[0][0], u):
            r0, r = last[0][1], residuals(moved)
        else:
            both = residuals([u] + moved)
            r0, r = both[0], both[1:]
        return ((r - r0) / steps[:, None]).T

    result = least_squares(
        scored,
        np.clip(start, 0.0, 1.0),
        jac=jacobian,
        bounds=(0.0, 1.0),
        method="trf",
        x_scale="jac",
        loss=POLISH_LOSS,
        f_scale=POLISH_F_SCALE,
        max_nfev=evaluations,
    )
    rms = float(np.sqrt(2.0 * result.cost / max(1, result.fun.size)))
    return result.x, rms, rollouts


@dataclass
class ServoFit:
    """The result of :func:`fit_servos`."""

    servos: Servos
    sharing: str
    rmse_before_rad: float
    rmse_after_rad: float
    rmse_train_rad: float
    spread: Dict[str, Dict[str, Optional[float]]]
    held_out: List[int]
    fitted: List[int]
    evaluations: int
    generations: int
    population: int
    seed: int
    restarts: int = DEFAULT_RESTARTS
    extra: Dict[str, Any] = field(default_factory=dict)


def gain_errors(fitted: ServoParams, truth: ServoParams) -> Dict[str, float]:
    """Relative errors of ``kp``, of ``kv + damping`` and of ``kv`` alone against a truth.

    Below the torque limit a position servo's ``kv`` and the joint's ``damping`` act as
    one term, ``-(kv + damping) q̇``: the read-backs identify that sum. The fit holds
    ``damping`` at its nominal value, so ``kv`` alone carries the sum's whole error,
    times ``(kv + damping) / kv``.
    """
    return {
        "kp": fitted.kp / truth.kp - 1.0,
        "kv+damping": (fitted.kv + fitted.damping) / (truth.kv + truth.damping) - 1.0,
        "kv": fitted.kv / truth.kv - 1.0,
    }


def usable_cpus() -> int:
    """The CPUs this process may run on (all of them where the OS does not say)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def split(windows: Sequence[Window]) -> Tuple[List[int], List[int]]:
    """Indices of the fitted and the held-out windows (every HELD_OUT_EVERY-th held out)."""
    held = [i for i in range(len(windows)) if i % HELD_OUT_EVERY == HELD_OUT_EVERY - 1]
    if not held:
        held = [len(windows) - 1]
    return [i for i in range(len(windows)) if i not in held], held


def polish_screened(
    replays: Sequence[Replay],
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    starts: Sequence[np.ndarray],
    stage: str = "polish",
) -> Tuple[List[Tuple[np.ndarray, float, int]], List[int]]:
    """Every start polished for POLISH_SCREEN evaluations, then the POLISH_KEEP lowest
    of those on from where they stopped, to POLISH_EVALUATIONS in all, side by side
    (:func:`_screen_jobs`): (point, cost, rollouts) of every start, and the starts
    polished on."""
    graph = _Jobs()
    fixed = [(lambda _, u=u: u, ()) for u in starts]
    screen = _screen_jobs(graph, windows, weights, sharing, fixed, stage)
    return _screen_results(graph.run(replays), screen)


# The jobs of :func:`_screen_jobs`: the short polishes, then the polishes on.
ScreenJobs = Tuple[List[int], List[int]]


def _screen_jobs(
    graph: _Jobs,
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    starts: Sequence[Tuple[Callable[[List[Any]], np.ndarray], Tuple[int, ...]]],
    stage: str,
) -> ScreenJobs:
    """Add to ``graph`` a short polish (POLISH_SCREEN evaluations) of every start, each
    ``(start from the results so far, the jobs it waits for)``, then POLISH_KEEP
    polishes on from the lowest of them, which wait for them all.

    The ends that come out lowest after a short polish are, at the top of the ranking
    where the fit is chosen, the ones that come out lowest after a full one, and every
    end is polished still (``docs/results/servo-identification.md``, fewer full
    polishes). As jobs of the same graph as the runs they start from, the short
    polishes fill a CPU the last CMA-ES run leaves idle.
    """
    n, keep = len(starts), min(POLISH_KEEP, len(starts))
    short = []
    for k, (start_of, wait) in enumerate(starts):
        stage_k = f"{stage} (short) {k + 1}/{n}"
        job = _polish_job(windows, weights, sharing, start_of, POLISH_SCREEN, stage_k)
        short.append(graph.add(job, wait))
    on = []
    for m in range(keep):

        def lowest(done: List[Any], m: int = m) -> np.ndarray:
            return done[_ranked(done, short)[m]][0]

        rest = POLISH_EVALUATIONS - POLISH_SCREEN
        job = _polish_job(windows, weights, sharing, lowest, rest, f"{stage} (on) {m + 1}/{keep}")
        on.append(graph.add(job, short))
    return short, on


def _ranked(done: List[Any], jobs: Sequence[int]) -> List[int]:
    """``jobs`` by their result's cost, lowest first (the first of equal costs first)."""
    return sorted(jobs, key=lambda i: done[i][1])


def _polish_job(
    windows: Sequence[Window],
    weights: np.ndarray,
    sharing: str,
    start_of: Callable[[List[Any]], np.ndarray],
    evaluations: int,
    stage: str,
) -> Callable[[Replay, List[Any]], Tuple[np.ndarray, float, int]]:
    """A :func:`side_by_side` job: :func:`polish` from ``start_of(results so far)``."""

    def run(replay: Replay, done: List[Any]) -> Tuple[np.ndarray, float, int]:
        result = polish(replay, windows, weights, sharing, start_of(done), evaluations)
        LOG.info("%s: %.2f mrad outside the bins", stage, 1e3 * result[1])
        return result

    return run


def _screen_results(
    done: List[Any], screen: ScreenJobs
) -> Tuple[List[Tuple[np.ndarray, float, int]], List[int]]:
    """:func:`polish_screened`'s results from those of :func:`_screen_jobs`."""
    short, on = screen
    results = [done[i] for i in short]
    kept = []
    for i, j in zip(_ranked(done, short), on):
        k = short.index(i)
        point, cost, n = done[j]
        results[k] = (point, cost, done[i][2] + n)
        kept.append(k)
    return results, kept


def _polished_and_hopped(
    replays: Sequence[Replay],
    windows: Sequence[Window],
    train_weights: np.ndarray,
    sharing: str,
    polished: Sequence[Tuple[np.ndarray, float, int]],
    kept: List[int],
) -> Tuple[np.ndarray, int, Dict[str, Any]]:
    """Hop from the best of the polished ends (:func:`hops`, each hop polished as
    :func:`polish_screened`) while a hop lands lower: the point, the rollouts of the
    polishes and hops, the polish report.

    Every end is polished because the continuous cost has local minima along the valley
    too; the lowest distance outside the bins wins, not the lowest rounded cost, since a
    wrong valley can score below the truth's basin on the rounded cost while lying well
    outside the bins. Minima along the delay and along kp lie further apart than a local
    step crosses, hence the hops.
    """
    evaluations = sum(n for _, _, n in polished)
    best, best_cost, _ = min(polished, key=lambda item: item[1])
    hopped: List[float] = []
    for _ in range(HOP_ROUNDS):
        done, _kept = polish_screened(replays, windows, train_weights, sharing, hops(best), "hop")
        evaluations += sum(n for _, _, n in done)
        point, outside, _ = min(done, key=lambda item: item[1])
        hopped.append(outside)
        if outside >= best_cost:
            break
        best_cost, best = outside, point
    report = {
        "rmse_outside_bins_rad": [float(o) for _, o, _ in polished],
        "polished_on": kept,
        "hops_rad": [float(o) for o in hopped],
    }
    return best, evaluations, report


def fit_servos(
    logs: ServoLogs,
    kinematics: Kinematics = DEFAULT_KINEMATICS,
    sharing: str = "shared",
    generations: int = DEFAULT_GENERATIONS,
    population: int = DEFAULT_POPULATION,
    bootstrap: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
    restarts: int = DEFAULT_RESTARTS,
    threads: Optional[int] = None,
    polish_ends: bool = True,
) -> ServoFit:
    """CMA-ES over the servo parameters; held-out RMSE before and after; bootstrap spread.

    ``threads`` rollouts run in parallel (default: the CPUs this process may use); the
    result does not depend on it. Without ``polish_ends`` the fit is CMA-ES's best point
    (no least-squares polish, no hops): a quick first look, far less exact.

    Raises:
        ParameterError: an unknown sharing, or a budget that is not positive.
    """
    threads = _check_budget(sharing, generations, population, bootstrap, restarts, threads)
    fitted, held = split(logs.windows)
    # Sessions are replayed in one piece up to the last fitted segment (held-out ones on
    # the way are simulated, not scored).
    windows = logs.windows[: max(fitted) + 1]
    train_weights = np.zeros(len(windows))
    train_weights[fitted] = 1.0
    # The search starts at the nominal servo, its deadband just off the box's edge.
    off_edge = ServoParams(deadband_rad=0.0025)
    start = to_unit(Servos(off_edge, off_edge, off_edge), sharing)
    # One replay per thread, for the larger CMA-ES population and the polish's Jacobian
    # batch: independent runs go side by side, one on each (:func:`side_by_side`).
    batch = max(max(populations(population)), len(start) + 1)
    replays = [Replay(logs.mode, kinematics, batch) for _ in range(threads)]
    best, evaluations, polish_report = _search(
        replays,
        windows,
        train_weights,
        sharing,
        start,
        generations,
        population,
        restarts,
        seed,
        polish_ends,
    )
    servos = from_unit(best, sharing)
    before_after = window_errors(replays[0], [Servos(), servos], logs.windows)
    rmse_train = float(rmse(before_after[1:, fitted])[0])
    before_after = before_after[:, held]
    spread, n = _bootstrap_spread(
        replays, windows, fitted, sharing, best, generations, population, seed, bootstrap
    )
    evaluations += n
    rmse_before, rmse_after = rmse(before_after)
    return ServoFit(
        servos,
        sharing,
        float(rmse_before),
        float(rmse_after),
        rmse_train,
        spread,
        [logs.windows[i].segment for i in held],
        [logs.windows[i].segment for i in fitted],
        evaluations,
        generations,
        population,
        seed,
        restarts,
        {"polish": polish_report},
    )


def _check_budget(
    sharing: str,
    generations: int,
    population: int,
    bootstrap: int,
    restarts: int,
    threads: Optional[int],
) -> int:
    """Refuse an unknown sharing or a budget that is not positive; the threads to use."""
    if sharing not in SHARINGS:
        raise ParameterError(f"unknown sharing {sharing!r}", f"use one of {', '.join(SHARINGS)}")
    if threads is None:
        threads = usable_cpus()
    if generations < 1 or population < 4 or bootstrap < 0 or restarts < 1 or threads < 1:
        raise ParameterError(
            f"generations {generations}, population {population}, bootstrap {bootstrap}, "
            f"restarts {restarts}, threads {threads}",
            "give generations >= 1, population >= 4, bootstrap >= 0, restarts >= 1, threads >= 1",
        )
    return threads


def _search(
    replays: Sequence[Replay],
    windows: Sequence[Window],
    train_weights: np.ndarray,
    sharing: str,
    start: np.ndarray,
    generations: int,
    population: int,
    restarts: int,
    seed: int,
    polish_ends: bool,
) -> Tuple[np.ndarray, int, Dict[str, Any]]:
    """CMA-ES restarts (:func:`_restart_jobs`), every run's end polished as soon as the
    run ends (:func:`_screen_jobs`), then the hops: best point, evaluations, the polish
    report."""
    graph = _Jobs()
    runs = _restart_jobs(graph, windows, train_weights, sharing, start, generations,
                         population, restarts, seed)  # fmt: skip
    if polish_ends:
        ends = [(lambda done, j=j: done[j][0], (j,)) for j in _end_jobs(runs)]
        screen = _screen_jobs(graph, windows, train_weights, sharing, ends, "polish")
    done = graph.run(replays)
    cma_best, _, evaluations, _ = _restart_results(done, runs)
    if polish_ends:
        polished, kept = _screen_results(done, screen)
        best, n, polish_report = _polished_and_hopped(
            replays, windows, train_weights, sharing, polished, kept
        )
        evaluations += n
    else:
        best, polish_report = cma_best, {}
    costs = rmse(window_errors(replays[0], [from_unit(u, sharing) for u in (cma_best, best)],
                               windows), train_weights)  # fmt: skip
    evaluations += 2
    polish_report.update(
        rmse_fitted_cma_rad=float(costs[0]), rmse_fitted_polished_rad=float(costs[1])
    )
    return best, evaluations, polish_report


def _bootstrap_spread(
    replays: Sequence[Replay],
    windows: Sequence[Window],
    fitted: List[int],
    sharing: str,
    best: np.ndarray,
    generations: int,
    population: int,
    seed: int,
    bootstrap: int,
) -> Tuple[Dict[str, Dict[str, Optional[float]]], int]:
    """Short CMA-ES refits on resampled fitted windows, side by side
    (:func:`side_by_side`): each parameter's spread, evaluations."""
    rng = np.random.default_rng(seed)
    jobs = []
    for b in range(bootstrap):
        counts = np.zeros(len(windows))
        counts[fitted] = np.bincount(
            rng.integers(0, len(fitted), len(fitted)), minlength=len(fitted)
        )
        jobs.append(
            lambda replay, _, counts=counts, b=b: _cma(
                replay,
                windows,
                counts,
                sharing,
                best,
                DEFAULT_SIGMA / 4,
                max(3, generations // 5),
                population,
                seed + 1 + b,
                f"bootstrap {b + 1}/{bootstrap}",
            )
        )
    refits = side_by_side(replays, jobs)
    evaluations = sum(n for _, _, n in refits)
    draws = [from_unit(point, sharing) for point, _, _ in refits]
    # Sample standard deviation over the refits (none from fewer than two).
    spread: Dict[str, Dict[str, Optional[float]]] = {
        name: {
            key: float(np.std([getattr(getattr(d, name), key) for d in draws], ddof=1))
            if len(draws) >= 2
            else None
            for key in FITTED
        }
        for name in JOINT_NAMES
    }
    return spread, evaluations


def with_report(fit: ServoFit, logs: ServoLogs) -> Servos:
    """The fitted servo section with its provenance and held-out quality."""
    report = {
        "logs": list(logs.sources),
        "firmware": list(logs.firmware),
        "motor_speed": list(logs.motor_speed),
        "mode": logs.mode,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "method": "CMA-ES (cmaes) replaying the logged commands in MuJoCo, then least squares"
        " (scipy) on the distance outside the byte bins, the lowest of the polished points",
        "parameters": fit.sharing,
        "fixed": {"damping": "nominal: a position servo's kv and the joint damping act alike"},
        "rmse_before_rad": fit.rmse_before_rad,
        "rmse_after_rad": fit.rmse_after_rad,
        "rmse_fitted_segments_rad": fit.rmse_train_rad,
        "held_out_segments": fit.held_out,
        "fitted_segments": fit.fitted,
        "spread": fit.spread,
        "evaluations": fit.evaluations,
        "generations": fit.generations,
        "restarts": fit.restarts,
        "polish": fit.extra.get("polish"),
        "population": fit.population,
        "seed": fit.seed,
    }
    s = fit.servos
    return Servos(s.shoulder, s.thigh, s.calf, fit=report)


def fit_table(fit: ServoFit) -> List[str]:
    """Lines for the user: each kind's parameters (± bootstrap spread) and the RMSE."""
    units = {
        "kp": "N·m/rad",
        "kv": "N·m·s/rad",
        "frictionloss": "N·m",
        "armature": "kg·m²",
        "delay_s": "s",
        "deadband_rad": "rad",
        "max_speed_radps": "rad/s",
    }
    lines = ["| parameter | nominal | " + " | ".join(JOINT_NAMES) + " |", "|---|---|---|---|---|"]
    for key in FITTED:
        cells = []
        for n in JOINT_NAMES:
            sd = fit.spread[n][key]
            value = f"{getattr(getattr(fit.servos, n), key):.4g}"
            cells.append(value if sd is None else f"{value} ± {sd:.2g}")
        lines.append(
            f"| {key} ({units[key]}) | {_nominal_value(key):.4g} | " + " | ".join(cells) + " |"
        )
    lines.append(
        f"held-out RMSE: nominal {fit.rmse_before_rad:.4f} rad -> fitted "
        f"{fit.rmse_after_rad:.4f} rad ({fit.rmse_before_rad / max(fit.rmse_after_rad, 1e-12):.1f}x"
        f" lower), {len(fit.held_out)} held-out / {len(fit.fitted)} fitted segments, "
        f"{fit.evaluations} rollouts"
    )
    return lines
