#!/usr/bin/env python
"""Identity of the single-system adapters' returns with an earlier commit's: the same
seeded episodes of the PettingZoo ``ParallelEnv`` and the Gymnasium env run in this tree
and in a temporary ``git worktree`` of ``--base`` (default ``HEAD``), and everything each
``reset`` and ``step`` returns compared exactly: the same dict keys in the same order, the
same types, arrays of the same dtype, shape and values (NaN equal to NaN), floats equal.

Cases (``CASES``): each task's default config (hover, engine_out, track) and the physical
action mode, ``--steps`` steps (default 200) of seeded random actions (in and out of range;
float32, float64, int and list actions by turns), with a reset at each episode end.

    python benchmarks/adapter_vs_commit.py [--base bb7276f] [--base-tree PATH] [--steps 200]

``--base-tree``: an existing checkout of the base to run instead of a temporary worktree
(numba's cache is keyed by the source paths, so a kept checkout starts warm).

Exit status 0 where every return of every case is equal, 1 otherwise (the first
difference of each case is listed).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pickle
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from machine import short_rev, worktree  # noqa: E402

#: name -> EnvConfig keywords
CASES = {
    "hover": dict(task="hover", episode_seconds=1.0),
    "hover physical": dict(task="hover", action_mode="physical", episode_seconds=1.0),
    "engine_out": dict(task="engine_out"),
    "track": dict(task="track"),
}

#: Run inside each tree: pickles every case's returns to argv[1] (argv[2]: steps).
PROBE = r"""
import pickle, sys
import numpy as np
from slung_env.envs.parallel_env import parallel_env
from slung_env.envs.gym_env import SlungGymEnv

CASES = %r
steps = int(sys.argv[2])

def action(rng, k, j):
    a = rng.uniform(-1.3, 1.3, k)
    return (a.astype(np.float32), a, np.rint(a).astype(np.int64), a.tolist())[j %% 4]

out = {}
for name, kw in CASES.items():
    rec = []
    e = parallel_env(**kw)
    rng = np.random.default_rng(1)
    rec.append(e.reset(seed=3))
    for j in range(steps):
        if not e.agents:
            rec.append(e.reset())
        acts = {a: action(rng, e.action_space(a).shape[0], j) for a in e.agents}
        rec.append(e.step(acts))
        rec.append(e.state())
    g = SlungGymEnv(**kw)
    rec.append(g.reset(seed=3))
    done = False
    for j in range(steps):
        if done:
            rec.append(g.reset())
        r = g.step(action(rng, g.action_space.shape[0], j))
        done = r[2] or r[3]
        rec.append(r)
    out[name] = rec
with open(sys.argv[1], "wb") as f:
    pickle.dump(out, f)
"""


def run_probe(tree: str, path: str, steps: int) -> dict:
    env = dict(os.environ, PYTHONPATH=tree, PYTHONDONTWRITEBYTECODE="1")
    subprocess.run([sys.executable, "-c", PROBE % (CASES,), path, str(steps)], cwd=tree,
                   env=env, check=True)
    with open(path, "rb") as f:
        return pickle.load(f)


def first_difference(a, b, where: str = "") -> str | None:
    """Where ``a`` and ``b`` first differ (type, dict keys and their order, array dtype,
    shape or values), or None."""
    if type(a) is not type(b):
        return f"{where}: type {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, dict):
        if list(a) != list(b):
            return f"{where}: keys {list(a)} != {list(b)}"
        for k in a:
            d = first_difference(a[k], b[k], f"{where}[{k!r}]")
            if d:
                return d
        return None
    if isinstance(a, (tuple, list)):
        if len(a) != len(b):
            return f"{where}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{where}[{i}]")
            if d:
                return d
        return None
    if isinstance(a, np.ndarray):
        if a.dtype != b.dtype or a.shape != b.shape:
            return f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        eq = np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
        return None if eq else f"{where}: values differ"
    if isinstance(a, float) and a != a and b != b:
        return None
    return None if a == b else f"{where}: {a!r} != {b!r}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="HEAD")
    ap.add_argument("--base-tree", default=None)
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args(argv)
    with contextlib.ExitStack() as stack:
        if args.base_tree:
            base, wt = os.path.basename(os.path.abspath(args.base_tree)), args.base_tree
        else:
            base = short_rev(args.base, ROOT)
            wt = stack.enter_context(worktree(args.base, ROOT))
        tmp = stack.enter_context(tempfile.TemporaryDirectory())
        this = run_probe(ROOT, os.path.join(tmp, "this.pkl"), args.steps)
        old = run_probe(wt, os.path.join(tmp, "base.pkl"), args.steps)
    bad = 0
    for name in CASES:
        d = first_difference(this[name], old[name], name)
        print(f"{name:16s} {'equal' if d is None else 'DIFFERS: ' + d}"
              f"  ({len(this[name])} returns)")
        bad += d is not None
    print(f"this tree vs {base}: {'all equal' if not bad else f'{bad} case(s) differ'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
