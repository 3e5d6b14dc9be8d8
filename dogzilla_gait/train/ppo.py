"""PPO training on the CPU (Stable-Baselines3) into a run directory.

One process holds the policy (``torch_threads`` threads, 1 by default, so a run
reproduces); the envs run in ``SubprocVecEnv`` workers or in-process (``DummyVecEnv``),
wrapped by ``VecNormalize``. One callback does the bookkeeping: counting simulated
seconds, periodic evaluation with :func:`~dogzilla_gait.envs.evaluate.evaluate_params` on
fixed held-out seeds and target speeds, best model, checkpoints, the progress bar, and
stopping on a budget or a Ctrl-C (the caller's :class:`StopFlag`).

Run directory (names in :mod:`dogzilla_gait.train.policy`)::

    config.yaml             resolved config (every key, defaults filled in)
    run.json                command line, git revision, seed, versions, progress, status
    model.zip               latest model; vecnormalize.pkl: its observation statistics
    best_model.zip          best held-out evaluation; best_vecnormalize.pkl
    checkpoints/            step_<N>.zip + step_<N>_vecnormalize.pkl
    metrics.csv             one row per evaluation
    learning_curve.png      evaluation reward and tracking error over timesteps
    best_gait.json          the best model's steady-state gait per target speed
    tb/                     TensorBoard logs
"""

from __future__ import annotations

import csv
import io
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

import gymnasium as gym
import numpy as np

from dogzilla_gait.config import to_plain
from dogzilla_gait.envs.evaluate import evaluate_params
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.errors import ArtifactError
from dogzilla_gait.train import policy as P
from dogzilla_gait.train.artifacts import (
    atomic_path,
    read_json,
    write_run_json,
    write_text_atomic,
    write_yaml_atomic,
)
from dogzilla_gait.train.config import TrainConfig, schedule


class StopFlag:
    """Set by a signal handler (or a test); training stops at the next env step."""

    def __init__(self) -> None:
        self.requested = False
        self.reason = ""

    def request(self, reason: str) -> None:
        self.requested = True
        self.reason = reason


class SimClock(gym.Wrapper):
    """Counts the simulated seconds an env consumes (settling and cycles).

    Each step's ``info["sim_s"]`` carries the seconds of that cycle plus those of any
    reset since the previous step, so summing it over steps counts everything.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._pending = 0.0

    def _consumed(self) -> float:
        base = self.env.unwrapped
        rollout = base.last_rollout
        return 0.0 if rollout is None else len(rollout["ctrl"]) * base.dt

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._pending += self._consumed()
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["sim_s"] = self._pending + self._consumed()
        self._pending = 0.0
        return obs, reward, terminated, truncated, info


@dataclass(frozen=True)
class EnvFactory:
    """Builds one training env (picklable, so SubprocVecEnv workers can call it)."""

    env_kwargs: Dict[str, Any]
    ignore_sigint: bool = False

    def __call__(self) -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        if self.ignore_sigint:
            # Ctrl-C reaches the whole process group; the main process alone decides to
            # stop, save and close the workers.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        return Monitor(SimClock(DogzillaGaitEnv(**self.env_kwargs)))


def pin_threads(n: int) -> None:
    """One fixed torch thread count (float reductions, hence results, depend on it)."""
    import torch

    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(n)  # inherited by env workers
    torch.set_num_threads(n)
    try:
        torch.set_num_interop_threads(n)
    except RuntimeError:  # already set in this process (a second run in one interpreter)
        pass


def make_vec_env(config: TrainConfig) -> Any:
    """The training envs: ``n_envs`` of them, vectorised as configured."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    ppo = config.ppo
    kwargs = config.env_kwargs()
    if ppo.vec_env == "subproc":
        fns = [EnvFactory(kwargs, ignore_sigint=True) for _ in range(ppo.n_envs)]
        return SubprocVecEnv(fns, start_method="forkserver")
    return DummyVecEnv([EnvFactory(kwargs) for _ in range(ppo.n_envs)])


def eval_env(config: TrainConfig) -> DogzillaGaitEnv:
    """The held-out evaluation env: the training env at one fixed speed per episode."""
    kwargs = config.env_kwargs()
    kwargs["target_speed_range_mps"] = None
    kwargs["max_cycles"] = config.eval.cycles
    return DogzillaGaitEnv(**kwargs)


def evaluate_policy(
    model: Any, normalizer: Optional[P.ObsNormalizer], env: DogzillaGaitEnv, config: TrainConfig
) -> Dict[str, Any]:
    """Held-out evaluation of the deterministic policy at every eval target speed.

    Returns:
        ``{"score": mean reward per cycle over speeds, "per_speed": [metrics, ...]}``.
    """
    chooser = P.policy_chooser(model, normalizer, env)
    ev = config.eval
    rows = [
        evaluate_params(
            env,
            env.base_params,
            v,
            episodes=ev.episodes,
            seed=ev.seed,
            cycles=ev.cycles,
            chooser=chooser,
        )
        for v in ev.target_speeds_mps
    ]
    score = float(np.mean([r["mean_reward"] for r in rows]))
    return {"score": score, "per_speed": rows}


def metrics_header(speeds: List[float]) -> List[str]:
    """Columns of metrics.csv."""
    cols = ["timesteps", "sim_s", "wall_s", "score", "falls", "margin_mean_mm", "max_tilt_deg"]
    for v in speeds:
        cols += [f"speed_mps@{v:.3f}", f"rms_err_mps@{v:.3f}"]
    return cols


def metrics_row(timesteps: int, sim_s: float, wall_s: float, result: Dict[str, Any]) -> List[Any]:
    """One metrics.csv row (same order as :func:`metrics_header`)."""
    rows = result["per_speed"]
    margins = [
        r["stability_margin_mean_m"] for r in rows if r["stability_margin_mean_m"] is not None
    ]
    out: List[Any] = [
        timesteps,
        round(sim_s, 3),
        round(wall_s, 2),
        f"{result['score']:.6f}",
        sum(r["falls"] for r in rows),
        f"{1000 * np.mean(margins):.3f}" if margins else "",
        f"{max(r['max_tilt_deg'] for r in rows):.3f}",
    ]
    for r in rows:
        out += [f"{r['mean_speed_mps']:.5f}", f"{r['speed_error_rms_mps']:.5f}"]
    return out


def read_metrics(path: Path) -> List[List[str]]:
    """Rows of an existing metrics.csv, without the header (empty if none)."""
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[1:]


def write_metrics(path: Path, header: List[str], rows: List[List[Any]]) -> None:
    """Rewrite metrics.csv atomically."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    write_text_atomic(path, buf.getvalue())


def plot_learning_curve(path: Path, header: List[str], rows: List[List[Any]]) -> None:
    """learning_curve.png: evaluation score and per-speed tracking error over timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return
    data = {
        name: [float(r[i]) if r[i] != "" else math.nan for r in rows]
        for i, name in enumerate(header)
    }
    steps = data["timesteps"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.plot(steps, data["score"], marker="o")
    ax1.set_ylabel("held-out reward / cycle")
    ax1.grid(True, alpha=0.3)
    for name in header:
        if name.startswith("rms_err_mps@"):
            ax2.plot(steps, data[name], marker=".", label=f"V_ref {name.split('@')[1]} m/s")
    ax2.set_ylabel("speed rms error, m/s")
    ax2.set_xlabel("timesteps (gait cycles)")
    ax2.grid(True, alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle("PPO on DogzillaGait-v1: held-out evaluation")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def save_model(model: Any, vecnorm: Any, model_path: Path, stats_path: Path) -> None:
    """The model zip and its VecNormalize statistics, both atomically."""
    with atomic_path(model_path) as tmp:
        model.save(tmp)
    if vecnorm is not None:
        with atomic_path(stats_path) as tmp:
            vecnorm.save(str(tmp))


def _build_callback(trainer: Trainer) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class Bookkeeping(BaseCallback):
        def _on_training_start(self) -> None:
            trainer.on_start()

        def _on_step(self) -> bool:
            return trainer.on_step(self.locals.get("infos", []))

    return Bookkeeping()


class Trainer:
    """One training run (new or resumed) in a run directory."""

    def __init__(
        self,
        config: TrainConfig,
        run_dir: Path,
        record: Dict[str, Any],
        stop: StopFlag,
        budget_sim_s: Optional[float] = None,
        progress: bool = True,
        evaluate_during: bool = True,
    ) -> None:
        self.config = config
        self.run_dir = run_dir
        self.record = record
        self.stop = stop
        self.budget_sim_s = budget_sim_s
        self.show_progress = progress
        self.evaluate_during = evaluate_during
        self.header = metrics_header(list(config.eval.target_speeds_mps))
        self.rows = read_metrics(run_dir / P.METRICS_FILE)
        progress_doc = record.get("progress", {})
        self.sim_s = float(progress_doc.get("sim_s", 0.0))
        self.wall_before = float(progress_doc.get("wall_s", 0.0))
        self.best_score = progress_doc.get("best_score")
        self.last_eval = progress_doc.get("last_eval_timesteps")
        self.t0 = time.perf_counter()
        self.model: Any = None
        self.vecnorm: Any = None
        self.eval_env: Optional[DogzillaGaitEnv] = None
        self.bar: Any = None
        self.last_result: Optional[Dict[str, Any]] = None
        self.budget_spent = False
        freq_eval = config.eval_freq_timesteps if evaluate_during else 0
        self.freq_eval = freq_eval
        self.freq_ckpt = config.checkpoint_freq_timesteps

    # ---------------------------------------------------------------- bookkeeping
    @property
    def wall_s(self) -> float:
        return self.wall_before + time.perf_counter() - self.t0

    def _next_multiple(self, freq: int, steps: int) -> float:
        return math.inf if freq <= 0 else (steps // freq + 1) * freq

    def on_start(self) -> None:
        steps = self.model.num_timesteps
        self.next_eval = self._next_multiple(self.freq_eval, steps)
        self.next_ckpt = self._next_multiple(self.freq_ckpt, steps)
        if self.evaluate_during and self.last_eval is None:
            self.evaluate()  # the untrained policy: the learning curve's first point

    def on_step(self, infos: List[Dict[str, Any]]) -> bool:
        self.sim_s += sum(float(info.get("sim_s", 0.0)) for info in infos)
        steps = self.model.num_timesteps
        if self.bar is not None:
            self.bar.update(steps - self.bar.n)
        if steps >= self.next_eval:
            self.evaluate()
            self.next_eval = self._next_multiple(self.freq_eval, steps)
        if steps >= self.next_ckpt:
            self.checkpoint()
            self.next_ckpt = self._next_multiple(self.freq_ckpt, steps)
        if self.budget_sim_s is not None and self.sim_s >= self.budget_sim_s:
            self.budget_spent = True
        if self.bar is not None:
            self._postfix()
        return not (self.stop.requested or self.budget_spent)

    def _postfix(self) -> None:
        info: Dict[str, Any] = {"sim_s": f"{self.sim_s:.0f}"}
        buf = self.model.ep_info_buffer
        if buf:
            info["ep_rew"] = f"{np.mean([e['r'] for e in buf]):.2f}"
        if self.last_result is not None:
            info["eval"] = f"{self.last_result['score']:.3f}"
            errs = [r["speed_error_rms_mps"] for r in self.last_result["per_speed"]]
            info["rms_err"] = f"{np.mean(errs):.3f}"
        if self.best_score is not None:
            info["best"] = f"{self.best_score:.3f}"
        self.bar.set_postfix(info, refresh=False)

    def normalizer(self) -> Optional[P.ObsNormalizer]:
        return None if self.vecnorm is None else P.ObsNormalizer.from_vecnormalize(self.vecnorm)

    def evaluate(self) -> Dict[str, Any]:
        """Held-out evaluation now; update metrics.csv, TensorBoard, the best model."""
        steps = int(self.model.num_timesteps)
        if self.eval_env is None:
            self.eval_env = eval_env(self.config)
        result = evaluate_policy(self.model, self.normalizer(), self.eval_env, self.config)
        self.last_result = result
        self.last_eval = steps
        self.rows.append(metrics_row(steps, self.sim_s, self.wall_s, result))
        write_metrics(self.run_dir / P.METRICS_FILE, self.header, self.rows)
        logger = self.model.logger
        logger.record("eval/score", result["score"])
        logger.record("eval/sim_s", self.sim_s)
        for r in result["per_speed"]:
            tag = f"{r['target_speed_mps']:.3f}"
            logger.record(f"eval/rms_err_mps_{tag}", r["speed_error_rms_mps"])
            logger.record(f"eval/falls_{tag}", r["falls"])
        logger.dump(steps)
        if self.best_score is None or result["score"] > self.best_score:
            self.best_score = result["score"]
            save_model(
                self.model,
                self.vecnorm,
                self.run_dir / P.BEST_MODEL_FILE,
                self.run_dir / P.BEST_VECNORM_FILE,
            )
            self.record.setdefault("progress", {})["best_timesteps"] = steps
        plot_learning_curve(self.run_dir / P.CURVE_FILE, self.header, self.rows)
        self.write_record("running")
        return result

    def checkpoint(self) -> None:
        """checkpoints/step_<N>.zip and its statistics, plus model.zip: the resumable state."""
        steps = int(self.model.num_timesteps)
        ckpt = self.run_dir / P.CHECKPOINT_DIR
        save_model(
            self.model,
            self.vecnorm,
            ckpt / f"step_{steps}.zip",
            ckpt / f"step_{steps}_vecnormalize.pkl",
        )
        save_model(
            self.model, self.vecnorm, self.run_dir / P.MODEL_FILE, self.run_dir / P.VECNORM_FILE
        )
        self.write_record("running")

    def write_record(self, status: str) -> None:
        progress = self.record.setdefault("progress", {})
        progress.update(
            {
                "timesteps": int(self.model.num_timesteps) if self.model is not None else 0,
                "sim_s": round(self.sim_s, 3),
                "wall_s": round(self.wall_s, 2),
                "best_score": self.best_score,
                "last_eval_timesteps": self.last_eval,
            }
        )
        self.record["status"] = status
        write_run_json(self.run_dir, self.record)

    # ---------------------------------------------------------------- the run
    def build(self, resume: bool) -> None:
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecNormalize

        cfg = self.config
        ppo = cfg.ppo
        pin_threads(cfg.torch_threads)
        venv = make_vec_env(cfg)
        norm = ppo.normalize_config
        try:
            if norm is not None:
                if resume:
                    venv = VecNormalize.load(str(self.run_dir / P.VECNORM_FILE), venv)
                    venv.training = True
                else:
                    venv = VecNormalize(
                        venv,
                        norm_obs=norm.norm_obs,
                        norm_reward=norm.norm_reward,
                        clip_obs=norm.clip_obs,
                        clip_reward=norm.clip_reward,
                        gamma=ppo.gamma,
                    )
                self.vecnorm = venv
            if resume:
                self.model = PPO.load(self.run_dir / P.MODEL_FILE, env=venv, device="cpu")
                self.model.set_random_seed(cfg.seed + int(self.model.num_timesteps))
            else:
                self.model = PPO(
                    ppo.policy,
                    venv,
                    learning_rate=schedule(ppo.learning_rate),
                    n_steps=ppo.n_steps,
                    batch_size=ppo.batch_size,
                    n_epochs=ppo.n_epochs,
                    gamma=ppo.gamma,
                    gae_lambda=ppo.gae_lambda,
                    clip_range=schedule(ppo.clip_range),
                    ent_coef=ppo.ent_coef,
                    vf_coef=ppo.vf_coef,
                    max_grad_norm=ppo.max_grad_norm,
                    target_kl=ppo.target_kl,
                    policy_kwargs=ppo.policy_kwargs.to_sb3(),
                    tensorboard_log=str(self.run_dir / P.TENSORBOARD_DIR),
                    seed=cfg.seed,
                    device="cpu",
                    verbose=0,
                )
        except BaseException:
            venv.close()
            raise
        self.venv = venv

    def learn(self, resume: bool) -> str:
        """Train to ``ppo.n_timesteps`` (or the budget, or a stop request); return the status."""
        target = self.config.ppo.n_timesteps
        remaining = target - int(self.model.num_timesteps)
        status = "finished"
        if self.show_progress:
            from tqdm import tqdm

            self.bar = tqdm(
                total=target,
                initial=int(self.model.num_timesteps),
                unit="step",
                dynamic_ncols=True,
                mininterval=1.0,
            )
        try:
            if remaining > 0:
                self.model.learn(
                    total_timesteps=remaining,
                    callback=_build_callback(self),
                    reset_num_timesteps=not resume,
                    tb_log_name="PPO",
                    progress_bar=False,
                )
            if self.stop.requested:
                status = "interrupted"
            elif self.budget_spent:
                status = "budget spent"
            elif self.evaluate_during and self.last_eval != int(self.model.num_timesteps):
                self.evaluate()
        finally:
            if self.bar is not None:
                self.bar.close()
        return status

    def finish(self, status: str, export: bool = True) -> None:
        """Save the resumable state, the curve and (from the best model) best_gait.json."""
        self.checkpoint()
        plot_learning_curve(self.run_dir / P.CURVE_FILE, self.header, self.rows)
        if export:
            self.export_gait()
        self.write_record(status)

    def close(self) -> None:
        if self.eval_env is not None:
            self.eval_env.close()
        self.venv.close()

    def export_gait(self, which: str = "auto") -> Optional[Path]:
        """best_gait.json: the steady-state gait of the best model at every eval speed."""
        path = self.run_dir / P.GAIT_FILE
        best = self.run_dir / P.BEST_MODEL_FILE
        if which == "auto":
            which = "best" if best.exists() else "last"
        if which == "best":
            model = P.load_model(best)
            normalizer = (
                P.load_normalizer(self.run_dir / P.BEST_VECNORM_FILE)
                if self.vecnorm is not None
                else None
            )
        else:
            model, normalizer = self.model, self.normalizer()
        doc = export_gait_doc(
            model, normalizer, self.config, source=f"PPO run {self.run_dir} ({which} model)"
        )
        doc["metadata"].update(
            {"run_dir": str(self.run_dir), "model": which, "seed": self.config.seed}
        )
        from dogzilla_gait.policies.gait_file import write_json_atomic

        write_json_atomic(path, doc, overwrite=True)
        return path


def export_gait_doc(
    model: Any, normalizer: Optional[P.ObsNormalizer], config: TrainConfig, source: str
) -> Dict[str, Any]:
    """The gait-file document of a policy: its steady state at every eval target speed."""
    env = eval_env(config)
    try:
        ex = config.gait_export
        chooser = P.policy_chooser(model, normalizer, env)
        table = []
        policy_metrics = {}
        for v in config.eval.target_speeds_mps:
            params, metrics = P.steady_state_params(
                env,
                chooser,
                v,
                seed=config.eval.seed,
                cycles=ex.cycles,
                average_last=ex.average_last,
            )
            table.append((float(v), params))
            policy_metrics[f"{v:.3f}"] = {
                "speed_error_rms_mps": metrics["speed_error_rms_mps"],
                "falls": metrics["falls"],
            }
    finally:
        env.close()
    return P.gait_document(
        table,
        sample_period_s=config.env.control_period_s,
        source=source,
        metadata={
            "policy_run_metrics": policy_metrics,
            "steady_state": {"cycles": ex.cycles, "average_last": ex.average_last},
        },
        eval_speeds=config.eval.target_speeds_mps,
        eval_episodes=config.eval.episodes,
        eval_seed=config.eval.seed,
        eval_cycles=config.eval.cycles,
    )


def start_run(config: TrainConfig, run_dir: Path, command: str) -> Dict[str, Any]:
    """Write config.yaml and run.json of a new run; return the record."""
    from dogzilla_gait.train.artifacts import new_run_dir, run_record

    new_run_dir(run_dir)
    write_yaml_atomic(run_dir / P.CONFIG_FILE, to_plain(config))
    record = run_record(command, config.seed, status="starting", progress={})
    write_run_json(run_dir, record)
    return record


def resume_record(run_dir: Path, command: str) -> Dict[str, Any]:
    """The record of a run to resume, with this resumption noted."""
    from dogzilla_gait.train.artifacts import git_revision

    for name in (P.CONFIG_FILE, P.RUN_FILE, P.MODEL_FILE):
        if not (run_dir / name).exists():
            raise ArtifactError(
                f"{run_dir} has no {name}: nothing to resume",
                "pass a run directory made by `train`",
            )
    record = read_json(run_dir / P.RUN_FILE, "run record")
    record.setdefault("resumed", []).append(
        {
            "command": command,
            "git": git_revision(),
            "from_timesteps": record.get("progress", {}).get("timesteps"),
        }
    )
    return record


def train(
    config: TrainConfig,
    run_dir: Path,
    command: str,
    resume: bool = False,
    stop: Optional[StopFlag] = None,
    budget_sim_s: Optional[float] = None,
    progress: bool = True,
    evaluate_during: bool = True,
) -> Dict[str, Any]:
    """Train (or resume) a run; return its final ``run.json`` record (``status``: how it ended)."""
    stop = stop or StopFlag()
    record = resume_record(run_dir, command) if resume else start_run(config, run_dir, command)
    trainer = Trainer(config, run_dir, record, stop, budget_sim_s, progress, evaluate_during)
    trainer.build(resume)
    try:
        status = trainer.learn(resume)
        trainer.finish(status)
    finally:
        trainer.close()
    trainer.record["status"] = status
    return trainer.record
