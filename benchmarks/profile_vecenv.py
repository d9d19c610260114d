"""Where ``SlungVecEnv.step`` spends its time: cProfile over a batch of random-action steps.

Prints the env-steps/s of an unprofiled pass and then the profile's top entries by
cumulative time (the reset's share is ``tasks/base.py(reset)`` over ``vector.py(step)``).
Actions uniform in [-0.2, 0.2], at the speed protocol's timing (100 Hz, 2 substeps), as in
``bench_vs_commit.py``.

    python benchmarks/profile_vecenv.py --n 6 --B 4096 --steps 100
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from machine import machine_info  # noqa: E402
from protocol import SPEED_TIMING  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--B", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args()
    from slung_env.envs.vector import SlungVecEnv

    print(json.dumps(machine_info()))
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-0.2, 0.2, (args.B, args.n, 4)) for _ in range(8)]
    v = SlungVecEnv(args.B, n=args.n, **SPEED_TIMING)
    v.reset(seed=0)
    for k in range(20):
        v.step(acts[k % 8])
    t = time.perf_counter()
    for k in range(args.steps):
        v.step(acts[k % 8])
    print(f"n = {args.n}, B = {args.B}: {args.steps * args.B / (time.perf_counter() - t):,.0f} "
          "env-steps/s (unprofiled)")
    pr = cProfile.Profile()
    pr.enable()
    for k in range(args.steps):
        v.step(acts[k % 8])
    pr.disable()
    pstats.Stats(pr).sort_stats("cumulative").print_stats(args.top)


if __name__ == "__main__":
    main()
