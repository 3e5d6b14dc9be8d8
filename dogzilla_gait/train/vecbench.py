"""Which VecEnv is faster for this env: ``python -m dogzilla_gait.train.vecbench``.

Times PPO's learn loop (rollouts and updates, as in ``train``) with DummyVecEnv and
SubprocVecEnv at 2 and 4 envs, in alternating rounds so machine noise hits all alike,
and prints steps/s with the ratio to DummyVecEnv at 2 envs. The rollout size stays
512 steps whatever the number of envs. On a shared machine, run it with others idle.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Dict, List, Tuple

KINDS: Tuple[Tuple[str, int], ...] = (("dummy", 2), ("subproc", 2), ("dummy", 4), ("subproc", 4))


def learn_rate(kind: str, n_envs: int, timesteps: int) -> float:
    """Timesteps per second of ``PPO.learn`` with this vectorisation."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from dogzilla_gait.train.vec_env import EnvFactory, pin_threads

    pin_threads(1)
    kwargs = {"target_speed_range_mps": (0.03, 0.22), "max_cycles": 10}
    fns = [EnvFactory(kwargs, ignore_sigint=kind == "subproc") for _ in range(n_envs)]
    venv = SubprocVecEnv(fns, start_method="forkserver") if kind == "subproc" else DummyVecEnv(fns)
    venv = VecNormalize(venv, norm_reward=False)
    model = PPO("MlpPolicy", venv, n_steps=512 // n_envs, batch_size=64, device="cpu", seed=0)
    start = time.perf_counter()
    model.learn(timesteps)
    rate = timesteps / (time.perf_counter() - start)
    venv.close()
    return rate


def main() -> None:
    """Print the median steps/s of each vectorisation over alternating rounds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=2048, help="timesteps per round")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds")
    args = parser.parse_args()
    rates: Dict[Tuple[str, int], List[float]] = {k: [] for k in KINDS}
    for _ in range(args.rounds):
        for kind, n in KINDS:
            rates[(kind, n)].append(learn_rate(kind, n, args.timesteps))
    base = statistics.median(rates[("dummy", 2)])
    for (kind, n), values in rates.items():
        med = statistics.median(values)
        shown = " ".join(f"{v:.0f}" for v in values)
        print(f"{kind:8s} n_envs={n}  {med:6.0f} steps/s  x{med / base:.2f}  (rounds: {shown})")


if __name__ == "__main__":
    main()
