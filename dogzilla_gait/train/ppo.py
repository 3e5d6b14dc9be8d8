"""PPO training on the CPU (Stable-Baselines3) into a run directory.

One process holds the policy (``torch_threads`` threads, 1 by default, so a run
reproduces); the envs run in ``SubprocVecEnv`` workers, in rollout workers that collect
whole rollouts with a copy of the policy (:mod:`~dogzilla_gait.train.rollout_workers`,
whose :class:`~dogzilla_gait.train.rollout_workers.WorkerPPO` this module trains with) or
in-process (``DummyVecEnv``), wrapped by ``VecNormalize``. One callback does the
bookkeeping: counting simulated seconds, periodic evaluation with
:func:`~dogzilla_gait.envs.evaluate.evaluate_params` on fixed held-out seeds and target
speeds, best model, checkpoints, the progress bar, and stopping on a budget or a Ctrl-C
(the caller's :class:`~dogzilla_gait.train.stop.StopFlag`).
The training envs are built by :mod:`~dogzilla_gait.train.vec_env`, ``metrics.csv`` and the
curve written by :mod:`~dogzilla_gait.train.learning_curve`, ``best_gait.json`` by
:mod:`~dogzilla_gait.train.gait_export`.

Run directory (names in :mod:`dogzilla_gait.train.policy`)::

    config.yaml             resolved config (every key, defaults filled in)
    run.json                command line, git revision, seed, versions, progress, status
    model.zip               latest model; vecnormalize.pkl: its observation statistics
    best_model.zip          best held-out evaluation; best_vecnormalize.pkl
    checkpoints/            step_<N>.zip + step_<N>_vecnormalize.pkl
    metrics.csv             one row per evaluation
    learning_curve.png      evaluation reward and tracking error over timesteps
    best_gait.json          the best model's steady-state gait per target speed
                            (DogzillaGait-v1 runs; a residual policy is no fixed gait)
    tb/                     TensorBoard logs
"""

from __future__ import annotations

import contextlib
import math
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

from dogzilla_gait.atomic import atomic_path, undone_on_error
from dogzilla_gait.envs import ENV_ID, metrics
from dogzilla_gait.envs.evaluate import evaluate_params
from dogzilla_gait.envs.gait_env import DogzillaGaitEnv
from dogzilla_gait.train import policy
from dogzilla_gait.train.artifacts import (
    resume_record,
    start_run,
    write_run_json,
)
from dogzilla_gait.train.config import TrainConfig, schedule
from dogzilla_gait.train.gait_export import export_gait_doc
from dogzilla_gait.train.learning_curve import (
    metrics_header,
    metrics_row,
    plot_learning_curve,
    read_metrics,
    write_metrics,
)
from dogzilla_gait.train.residual_eval import evaluate_residual_policy
from dogzilla_gait.train.stop import StopFlag
from dogzilla_gait.train.vec_env import eval_env, make_vec_env, pin_threads


def evaluate_policy(
    model: Any,
    normalizer: Optional[policy.ObsNormalizer],
    env: DogzillaGaitEnv,
    config: TrainConfig,
) -> Dict[str, Any]:
    """Held-out evaluation of the deterministic policy at every eval target speed.

    Returns:
        ``{"score": mean reward per cycle over speeds, "per_speed": [metrics, ...]}``.
    """
    chooser = policy.policy_chooser(model, normalizer, env)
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
    score = float(np.mean([r[metrics.MEAN_REWARD] for r in rows]))
    return {"score": score, "per_speed": rows}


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
        self.rows = read_metrics(run_dir / policy.METRICS_FILE)
        progress_doc = record.get("progress", {})
        self.sim_s = float(progress_doc.get("sim_s", 0.0))
        self.wall_before = float(progress_doc.get("wall_s", 0.0))
        self.best_score = progress_doc.get("best_score")
        self.last_eval = progress_doc.get("last_eval_timesteps")
        self.t0 = time.perf_counter()
        self.model: Any = None
        self.vecnorm: Any = None
        self.eval_env: Any = None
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
            errs = [r[metrics.SPEED_ERROR_RMS] for r in self.last_result["per_speed"]]
            info["rms_err"] = f"{np.mean(errs):.3f}"
        if self.best_score is not None:
            info["best"] = f"{self.best_score:.3f}"
        self.bar.set_postfix(info, refresh=False)

    def normalizer(self) -> Optional[policy.ObsNormalizer]:
        return (
            None if self.vecnorm is None else policy.ObsNormalizer.from_vecnormalize(self.vecnorm)
        )

    def evaluate(self) -> Dict[str, Any]:
        """Held-out evaluation now; update metrics.csv, TensorBoard, the best model."""
        steps = int(self.model.num_timesteps)
        if self.eval_env is None:
            self.eval_env = eval_env(self.config)
        evaluate = evaluate_policy
        if self.config.env_id != ENV_ID:  # a residual policy acts every tick
            evaluate = evaluate_residual_policy
        result = evaluate(self.model, self.normalizer(), self.eval_env, self.config)
        self.last_result = result
        self.last_eval = steps
        self.rows.append(metrics_row(steps, self.sim_s, self.wall_s, result))
        write_metrics(self.run_dir / policy.METRICS_FILE, self.header, self.rows)
        logger = self.model.logger
        logger.record("eval/score", result["score"])
        logger.record("eval/sim_s", self.sim_s)
        for r in result["per_speed"]:
            tag = f"{r[metrics.TARGET_SPEED]:.3f}"
            logger.record(f"eval/rms_err_mps_{tag}", r[metrics.SPEED_ERROR_RMS])
            logger.record(f"eval/falls_{tag}", r["falls"])
        logger.dump(steps)
        if self.best_score is None or result["score"] > self.best_score:
            self.best_score = result["score"]
            save_model(
                self.model,
                self.vecnorm,
                self.run_dir / policy.BEST_MODEL_FILE,
                self.run_dir / policy.BEST_VECNORM_FILE,
            )
            self.record.setdefault("progress", {})["best_timesteps"] = steps
        plot_learning_curve(self.run_dir / policy.CURVE_FILE, self.header, self.rows)
        self.write_record("running")
        return result

    def checkpoint(self) -> None:
        """checkpoints/step_<N>.zip and its statistics, plus model.zip: the resumable state."""
        steps = int(self.model.num_timesteps)
        ckpt = self.run_dir / policy.CHECKPOINT_DIR
        save_model(
            self.model,
            self.vecnorm,
            ckpt / f"step_{steps}.zip",
            ckpt / f"step_{steps}_vecnormalize.pkl",
        )
        save_model(
            self.model,
            self.vecnorm,
            self.run_dir / policy.MODEL_FILE,
            self.run_dir / policy.VECNORM_FILE,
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
        from stable_baselines3.common.vec_env import VecNormalize

        from dogzilla_gait.train.rollout_workers import WorkerPPO as PPO

        cfg = self.config
        ppo = cfg.ppo
        pin_threads(cfg.torch_threads)
        venv = make_vec_env(cfg)
        norm = ppo.normalize_config
        try:
            if norm is not None:
                if resume:
                    venv = VecNormalize.load(str(self.run_dir / policy.VECNORM_FILE), venv)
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
                self.model = PPO.load(self.run_dir / policy.MODEL_FILE, env=venv, device="cpu")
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
                    tensorboard_log=str(self.run_dir / policy.TENSORBOARD_DIR),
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

            # PPO collects whole rollouts (n_steps per env), so it stops at the first
            # multiple of a rollout at or past the target: that is the work to show. On a
            # simulated-time budget the step count is not known in advance.
            rollout = int(self.model.n_steps) * int(self.model.n_envs)
            planned = int(self.model.num_timesteps) + rollout * math.ceil(
                max(remaining, 0) / rollout
            )
            self.bar = tqdm(
                total=None if self.budget_sim_s is not None else planned,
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
        plot_learning_curve(self.run_dir / policy.CURVE_FILE, self.header, self.rows)
        if export and self.config.env_id == ENV_ID:  # a residual policy is no fixed gait
            self.export_gait()
        self.write_record(status)

    def close(self) -> None:
        if self.eval_env is not None:
            self.eval_env.close()
        self.venv.close()

    def export_gait(self, which: str = "auto") -> Optional[Path]:
        """best_gait.json: the steady-state gait of the best model at every eval speed."""
        path = self.run_dir / policy.GAIT_FILE
        best = self.run_dir / policy.BEST_MODEL_FILE
        if which == "auto":
            which = "best" if best.exists() else "last"
        if which == "best":
            model = policy.load_model(best)
            normalizer = (
                policy.load_normalizer(self.run_dir / policy.BEST_VECNORM_FILE)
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
        from dogzilla_gait.atomic import write_json_atomic

        write_json_atomic(path, doc, overwrite=True)
        return path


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
    # A new run that fails before training (env, model) leaves no folder behind.
    with contextlib.nullcontext() if resume else undone_on_error(run_dir):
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
