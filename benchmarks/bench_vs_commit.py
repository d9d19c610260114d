#!/usr/bin/env python
"""Side-by-side throughput of this tree against an earlier commit, in one run.

The earlier commit (default ``HEAD~1``) is checked out into a temporary ``git worktree``;
both trees are measured by the same code in alternating subprocess rounds (so load on the
shared machine hits both alike), and the best round of each is compared as a ratio:

* ``SlungVecEnv.step`` at B systems (physics, actions, observations, reward, termination,
  infos, same-step auto-resets), hover, shared parameters, random actions in [-0.2, 0.2];
* ``task.step`` alone (no infos or resets);
* this tree only: the same with per-system physical parameters (``set_system_params``,
  every system its own row) and with the external-wrench input switched on (zeros).

Usage: ``python benchmarks/bench_vs_commit.py [--base COMMIT] [--B 4096] [--n 3]
[--rounds 5] [--steps 200]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

#: Run inside each tree (its own ``slung_env`` first on sys.path); prints one JSON line.
PROBE = r"""
import json, sys, time
import numpy as np
B, n, steps, extra = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
from slung_env.vector import SlungVecEnv
def rate(env_step, warm=20):
    for _ in range(warm):
        env_step()
    t = time.perf_counter()
    for _ in range(steps):
        env_step()
    return B * steps / (time.perf_counter() - t)
rng = np.random.default_rng(0)
acts = [rng.uniform(-0.2, 0.2, (B, n, 4)) for _ in range(8)]
out = {}
v = SlungVecEnv(B, n=n)
v.reset(seed=0)
k = [0]
def vec_step():
    k[0] += 1
    v.step(acts[k[0] % 8])
out["SlungVecEnv.step"] = rate(vec_step)
task = v.task
def task_step():
    k[0] += 1
    task.step(acts[k[0] % 8])
    task.t[:] = 0
out["task.step"] = rate(task_step)
if extra:
    from slung_env.params import SystemParams
    p = task.params
    task.set_system_params(np.arange(B), [p.replace(m0=p.m0 * (1 + 0.01 * (b % 7))) for b in range(B)])
    task.reset(seeds=list(range(B)))
    out["task.step, per-system params"] = rate(task_step)
    task.enable_wrench()
    out["task.step, per-system params + wrench"] = rate(task_step)
print(json.dumps(out))
"""


def run(tree: str, B: int, n: int, steps: int, extra: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=tree)
    r = subprocess.run([sys.executable, "-c", PROBE, str(B), str(n), str(steps), "1" if extra else "0"],
                       cwd=tree, env=env, capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="HEAD~1")
    ap.add_argument("--B", type=int, default=4096)
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=200)
    a = ap.parse_args(argv)
    sys.path.insert(0, HERE)
    from machine import machine_info

    base = subprocess.run(["git", "rev-parse", "--short", a.base], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip())
    print("machine:", json.dumps(machine_info(("numpy", "numba"))))
    print(f"settings: B = {a.B}, n = {a.n}, default config (100 Hz, 2 RK4 substeps), "
          f"{a.steps} timed steps per round after 20 warm-up steps, {a.rounds} alternating rounds, "
          "best round reported")
    with tempfile.TemporaryDirectory() as tmp:
        wt = os.path.join(tmp, "base")
        subprocess.run(["git", "worktree", "add", "--detach", wt, a.base], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            run(wt, 64, a.n, 5, False)               # compile both trees' caches first
            run(ROOT, 64, a.n, 5, True)
            best_old, best_new = {}, {}
            for r in range(a.rounds):
                for tree, best, extra in ((wt, best_old, False), (ROOT, best_new, True)):
                    for k, v in run(tree, a.B, a.n, a.steps, extra).items():
                        best[k] = max(best.get(k, 0.0), v)
                print(f"  round {r + 1}/{a.rounds} done", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", wt], cwd=ROOT,
                           capture_output=True)
    print(f"\n{'env-steps/s':40s} {'base ' + base:>14s} {'this tree ' + head + ('+' if dirty else ''):>18s} {'ratio':>7s}")
    for k, v in best_new.items():
        old = best_old.get(k)
        ratio = f"{v / old:7.3f}" if old else "     -"
        print(f"{k:40s} {old or float('nan'):14,.0f} {v:18,.0f} {ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
