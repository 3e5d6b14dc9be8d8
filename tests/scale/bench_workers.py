"""Search throughput with 1 and 2 workers on one PostgreSQL study (trials per minute).

    .venv/bin/python -m tests.scale.bench_workers [--trials 40]

Starts a private PostgreSQL server (as the tests do), runs `dogzilla-gait search` with
one worker, then with two workers on a fresh study, and prints completed trials per
minute of wall time for each (the default configs/search.yaml trial: 4 cycles).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.scale.postgres import PostgresServer

REPO = Path(__file__).resolve().parents[2]


def run_workers(url: str, study: str, n_workers: int, trials: int, root: Path) -> float:
    cmd = [
        sys.executable, "-m", "dogzilla_gait", "search", "--config", "configs/search.yaml",
        "--storage", url, "--study", study, "--trials", str(trials), "--no-progress",
        "--set", "eval.target_speeds_mps=[0.1]", "--set", "eval.cycles=2",
    ]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(REPO))
    start = time.perf_counter()
    procs = [
        subprocess.Popen(
            cmd + ["--out", str(root / f"{study}-{i}")],
            cwd=REPO,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for i in range(n_workers)
    ]
    for p in procs:
        _, err = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"worker failed: {err}")
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=40)
    args = parser.parse_args()
    server = PostgresServer()
    url = server.start()
    try:
        root = Path(tempfile.mkdtemp(prefix="bench-workers-"))
        rates = {}
        for n in (1, 2):
            wall = run_workers(url, f"bench{n}", n, args.trials, root)
            rates[n] = args.trials / wall * 60.0
            print(
                f"{n} worker(s): {args.trials} trials in {wall:.1f} s = {rates[n]:.1f} trials/min"
            )
        print(f"speed-up with 2 workers: {rates[2] / rates[1]:.2f}x (2 CPU cores)")
    finally:
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
