#!/usr/bin/env python
"""Side-by-side throughput of this tree against an earlier commit, in one run, and the
agreement of their kernels.

The earlier commit (default ``HEAD~1``; ``--base e15cb4c`` is the scalar kernel, without
the SIMD blocks) is checked out into a temporary ``git worktree``; both trees are
measured by the same probe in alternating subprocess rounds (so load on the shared machine
hits both alike; which tree goes first swaps every round, so use an even ``--rounds``), and
the best round of each is compared as a ratio. Per n (``--n 3 6``)
and numba thread count (``--threads 1 2``; the workqueue layer, the package default):

* ``kernel.step_serial`` / ``dynamics.advance`` (parallel from 256 systems) at B systems:
  one RK4 step with re-projection, perturbed hover, hover thrusts (system-steps/s);
* ``task.step`` (physics, actions, observations, reward, termination; no infos or resets),
  ``SlungVecEnv.step`` (plus infos and same-step auto-resets) and ``SB3SharedVecEnv``
  (``step_async`` + ``step_wait``, B n sub-envs), hover, shared parameters, random actions
  in [-0.2, 0.2] (env-steps/s = systems stepped per second);
* at B = 1 (threads: 1 only): ``dynamics.step_packed`` and the public ``dynamics.step`` on a
  ``SlungState``, in microseconds per call;
* this tree only: ``task.step`` with per-system physical parameters and with the external
  wrench switched on.

Agreement: both trees step the same 64 random far-from-hover states (``--scale`` times
the ``bench_physics`` perturbation, default 4) 1,000 times (dt = 5 ms) with random held
inputs, for the plain path, per-system parameters, a random wrench and released
quads; the largest absolute difference of the packed states is printed per case.

Usage: ``python benchmarks/bench_vs_commit.py [--base COMMIT] [--B 4096] [--n 3 6]
[--threads 1 2] [--rounds 5] [--steps 200]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

#: Run inside each tree (its own ``slung_env`` first on sys.path); prints one JSON line.
PROBE = r"""
import json, sys, time
import numpy as np
B, n, steps, extra = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
threads = [int(t) for t in sys.argv[5].split(",")]
import numba
import os
if os.path.isdir(os.path.join("slung_env", "physics")):     # the tree's own layout (cwd)
    from slung_env.physics import dynamics as dyn, kernel
    from slung_env.envs.vector import SB3SharedVecEnv, SlungVecEnv
else:  # a tree from before the physics and envs packages (an import attempt could reach
    # the installed package's modules through its editable finder)
    from slung_env import dynamics as dyn, kernel
    from slung_env.vector import SB3SharedVecEnv, SlungVecEnv
from slung_env.params import SystemParams
def rate(fn, per_call, calls, warm=5, k=3):
    for _ in range(warm):
        fn()
    best = 0.0
    for _ in range(k):
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        best = max(best, per_call * calls / (time.perf_counter() - t))
    return best
rng = np.random.default_rng(0)
acts = [rng.uniform(-0.2, 0.2, (B, n, 4)) for _ in range(8)]
out = {}
p = SystemParams.paper_example(n)
v = SlungVecEnv(B, n=n, control_hz=100.0, substeps=2)   # protocol.SPEED_TIMING
v.reset(seed=0)
S = v.task.S.copy()
U = np.zeros((B, n, 4)); U[..., 0] = dyn.hover_thrusts(p)
P = dyn.packed_params(p)
task = v.task
sb3 = SB3SharedVecEnv(B, n=n, control_hz=100.0, substeps=2)
sb3.reset()
k = [0]
def vec_step():
    k[0] += 1
    v.step(acts[k[0] % 8])
def task_step():
    k[0] += 1
    task.step(acts[k[0] % 8])
    task.t[:] = 0
def sb3_step():
    k[0] += 1
    sb3.step_async(acts[k[0] % 8].reshape(B * n, 4))
    sb3.step_wait()
numba.set_num_threads(threads[0])
out["kernel.step_serial [system-steps/s]"] = rate(
    lambda: kernel.step_serial(S, U, P, 0.005, 1, None, None), B, max(2, steps // 4))
for th in threads:
    numba.set_num_threads(th)
    out[f"advance, {th} thread(s) [system-steps/s]"] = rate(
        lambda: dyn.advance(S, U, P, 0.005), B, max(2, steps // 4))
    out[f"task.step, {th} thread(s)"] = rate(task_step, B, steps)
    out[f"SlungVecEnv.step, {th} thread(s)"] = rate(vec_step, B, steps)
    out[f"SB3SharedVecEnv, {th} thread(s)"] = rate(sb3_step, B, steps)
numba.set_num_threads(threads[0])
S1, U1 = S[:1].copy(), U[:1].copy()
st = dyn.SlungState.from_array(S1[0].copy())
M = np.zeros((n, 3))
f = U1[0, :, 0].copy()
out["B = 1 step_packed [us]"] = 1e6 / rate(lambda: dyn.step_packed(p, S1, U1, 0.005), 1, 4000)
out["B = 1 step(SlungState) [us]"] = 1e6 / rate(lambda: dyn.step(p, st, f, M, 0.005), 1, 4000)
if extra:
    numba.set_num_threads(threads[0])
    task.set_system_params(np.arange(B), [p.replace(m0=p.m0 * (1 + 0.01 * (b % 7))) for b in range(B)])
    task.reset(seeds=list(range(B)))
    out[f"task.step, per-system params, {threads[0]} thread(s)"] = rate(task_step, B, steps)
    task.enable_wrench()
    out[f"task.step, per-system params + wrench, {threads[0]} thread(s)"] = rate(task_step, B, steps)
print(json.dumps(out))
"""

#: Steps the same random states in each tree; saves the final states (npz) to argv[3].
AGREE = r"""
import sys
import numpy as np
from scipy.spatial.transform import Rotation
import os
if os.path.isdir(os.path.join("slung_env", "physics")):     # the tree's own layout (cwd)
    from slung_env.physics import dynamics as dyn, kernel
else:  # a tree from before the physics package
    from slung_env import dynamics as dyn, kernel
from slung_env.params import SystemParams
n, scale, path, steps = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], int(sys.argv[4])
B = 64
rng = np.random.default_rng(1000 + n)
p = SystemParams.paper_example(n)
s = dyn.SlungState.stack([dyn.hover_state(p)] * B)
s.x0[...] += 0.05 * scale * rng.normal(size=(B, 3))
s.v0[...] += 0.05 * scale * rng.normal(size=(B, 3))
s.R0[...] = Rotation.from_rotvec(0.05 * scale * rng.normal(size=(B, 3))).as_matrix()
s.Omega0[...] = 0.05 * scale * rng.normal(size=(B, 3))
q = s.q + 0.05 * scale * rng.normal(size=(B, n, 3))
s.q[...] = q / np.linalg.norm(q, axis=-1, keepdims=True)
w = 0.05 * scale * rng.normal(size=(B, n, 3))
s.omega[...] = w - np.sum(w * s.q, axis=-1, keepdims=True) * s.q
s.R[...] = Rotation.from_rotvec(0.05 * scale * rng.normal(size=(B * n, 3))).as_matrix().reshape(B, n, 3, 3)
s.Omega[...] = 0.05 * scale * rng.normal(size=(B, n, 3))
U = np.zeros((B, n, 4))
U[..., 0] = dyn.hover_thrusts(p) * (1 + 0.05 * rng.normal(size=(B, n)))
U[..., 1:] = 0.002 * rng.normal(size=(B, n, 3))
P = dyn.packed_params(p)
PB = np.repeat(P, B, axis=0)
PB[:, kernel.PM0] *= 1 + 0.05 * rng.uniform(size=B)
E = 0.2 * rng.normal(size=(B, 6 + 6 * n))
A = np.ones((B, n)); A[::3, n - 1] = 0.0
out = {}
for name, args in (("plain", (P, None, None)), ("per-system params", (PB, None, None)),
                   ("wrench", (P, E, None)), ("released quads", (P, None, A))):
    S = s.data.copy()
    for _ in range(steps):
        dyn.advance(S, U, args[0], 0.005, 1, args[1], args[2])
    out[name] = S
np.savez(path, **out)
"""


def _env(tree: str, threads: int) -> dict:
    return dict(os.environ, PYTHONPATH=tree, NUMBA_NUM_THREADS=str(threads))


def run(tree: str, B: int, n: int, steps: int, extra: bool, threads: list) -> dict:
    r = subprocess.run([sys.executable, "-c", PROBE, str(B), str(n), str(steps), "1" if extra else "0",
                        ",".join(map(str, threads))],
                       cwd=tree, env=_env(tree, max(threads)), capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"probe failed in {tree}:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def agreement(old: str, new: str, n: int, scale: float, steps: int, tmp: str) -> dict:
    """Largest |old - new| of the packed states after ``steps`` steps, per case."""
    res = []
    for tree, tag in ((old, "old"), (new, "new")):
        path = os.path.join(tmp, f"agree_{tag}_{n}.npz")
        subprocess.run([sys.executable, "-c", AGREE, str(n), str(scale), path, str(steps)], cwd=tree,
                       env=_env(tree, 1), check=True, capture_output=True)
        res.append(np.load(path))
    return {k: float(np.max(np.abs(res[0][k] - res[1][k]))) for k in res[0].files}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="HEAD~1")
    ap.add_argument("--B", type=int, default=4096)
    ap.add_argument("--n", type=int, nargs="+", default=[3, 6])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--agree-steps", type=int, default=1000)
    ap.add_argument("--scale", type=float, default=4.0,
                    help="perturbation of the agreement states, x bench_physics' (default 4)")
    a = ap.parse_args(argv)
    sys.path.insert(0, HERE)
    from machine import machine_info, short_rev, worktree

    base, head = short_rev(a.base, ROOT), short_rev("HEAD", ROOT)
    dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip())
    print("machine:", json.dumps(machine_info(("numpy", "numba"))))
    print(f"settings: B = {a.B}, n in {a.n}, numba threads {a.threads}, default config at the speed "
          f"protocol's timing (100 Hz, 2 RK4 substeps of 5 ms, in both trees), numba workqueue layer, {a.steps} timed env steps (kernel: {max(2, a.steps // 4)} calls) x 3 "
          f"per round, {a.rounds} alternating rounds (first tree swapped each round), best reported")
    tables = {}
    agree = {}
    with worktree(a.base, ROOT) as wt, tempfile.TemporaryDirectory() as tmp:
        for n in a.n:
            run(wt, 64, n, 5, False, a.threads)               # compile both trees' caches first
            run(ROOT, 64, n, 5, True, a.threads)
            best_old, best_new = {}, {}
            order = ((wt, best_old, False), (ROOT, best_new, True))
            for r in range(a.rounds):
                # who goes first swaps every round: the first probe of a round ran
                # measurably faster on the shared VM (a null run, both trees the same
                # code, read 0.79-0.93 for the second one)
                for tree, best, extra in (order if r % 2 == 0 else order[::-1]):
                    for k, v in run(tree, a.B, n, a.steps, extra, a.threads).items():
                        better = min if k.endswith("[us]") else max
                        best[k] = better(best.get(k, v), v)
                print(f"  n = {n}: round {r + 1}/{a.rounds} done", flush=True)
            tables[n] = (best_old, best_new)
            agree[n] = agreement(wt, ROOT, n, a.scale, a.agree_steps, tmp)
    print(f"load average at end: {list(os.getloadavg())}")
    for n, (best_old, best_new) in tables.items():
        print(f"\nn = {n}, B = {a.B} (B = 1 rows: microseconds per call; ratio = speed-up, new over old)")
        print(f"{'env-steps/s':52s} {'base ' + base:>14s} {'this tree ' + head + ('+' if dirty else ''):>18s} "
              f"{'ratio':>7s}")
        for k, v in best_new.items():
            old = best_old.get(k)
            speedup = (old / v if k.endswith("[us]") else v / old) if old else None
            ratio = f"{speedup:7.3f}" if speedup else "     -"
            fmt = ".2f" if k.endswith("[us]") else ",.0f"
            print(f"{k:52s} {format(old, fmt) if old else 'nan':>14s} {format(v, fmt):>18s} {ratio}")
        print(f"agreement after {a.agree_steps} steps of 5 ms (max |old - new| of the packed state, "
              f"perturbation x{a.scale}): " + ", ".join(f"{k} {d:.1e}" for k, d in agree[n].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
