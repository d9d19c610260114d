#!/usr/bin/env python
"""Bit identity of this tree's episodes with an earlier commit's: the same seeded episodes
run in this tree and in a temporary ``git worktree`` of ``--base`` (default ``HEAD``),
and every recorded array compared exactly (``np.array_equal``, NaN equal to NaN).

Cases (``CASES``): the plain path row by row (B = 1) and in blocks with a padded last
block (B = 19 = 2 blocks of 8 + 3; B = 18, and B = 10 for engine-out and realism ctbr: a
last block of ``kernel.ROW_TAIL`` systems), cable links, engine-out (releases and caps),
track, and the realism pipeline (the ``realistic`` preset with pushes, per action mode;
models only at the control rate), each 60 steps of seeded random actions with the
adapters' auto-reset of ended systems. Recorded per step: state, inputs, observations,
global state, reward, codes, tensions, quad positions, and with realism the measured state
and the applied wrench.

    python benchmarks/bits_vs_commit.py [--base 5f5546e] [--base-tree PATH]

``--base-tree``: an existing checkout of the base to run instead of a temporary worktree
(numba's cache is keyed by the source paths, so a kept checkout starts warm).

Exit status 0 where every array of every case is equal, 1 otherwise (the differing
arrays are listed).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from machine import short_rev, worktree  # noqa: E402

#: name -> (num_envs, make_task keywords)
CASES = {
    "hover B=1": (1, dict(task="hover")),
    "hover B=19": (19, dict(task="hover")),
    "hover B=18": (18, dict(task="hover")),
    "cable B=19": (19, dict(task="hover", link_model="cable")),
    "engine_out B=10": (10, dict(task="engine_out")),
    "track B=11": (11, dict(task="track")),
    "realistic B=1": (1, dict(task="hover", preset="realistic", push_rate=5.0,
                              push_impulse=0.3)),
    "realistic B=19": (19, dict(task="hover", preset="realistic", push_rate=5.0,
                                push_impulse=0.3)),
    "realistic ctbr B=10": (10, dict(task="hover", preset="realistic", action_mode="ctbr")),
    "realistic cable B=11": (11, dict(task="hover", preset="realistic", link_model="cable",
                                      noise_link=0.0, bias_link=0.0, noise_link_rate=0.0,
                                      bias_link_rate=0.0)),
    "control-rate models B=19": (19, dict(task="hover", action_latency=2, obs_latency=1,
                                          thrust_coeff_range=0.05, noise_position=0.01)),
}

#: Run inside each tree: writes one .npz of every case's records to argv[1].
PROBE = r"""
import sys
import numpy as np
from slung_env.tasks import make_task
cases = eval(sys.argv[2])
out = {}
for name, (B, kw) in cases.items():
    t = make_task(num_envs=B, **kw)
    t.reset(seeds=range(B))
    rng = np.random.default_rng(0)
    for k in range(60):
        term, trunc = t.step(rng.uniform(-0.4, 0.4, (B, t.n, t.action_map.action_dim)))
        rec = dict(S=t.S, inputs=t.inputs, obs=t.obs, gs=t.global_state, reward=t.reward,
                   code=t.code, T=t.tensions, X=t.quad_pos)
        if t.realism is not None:
            if t.S_measured is not None:
                rec["Sm"] = t.S_measured
            if t.realism.applied_wrench is not None:
                rec["W"] = t.realism.applied_wrench
        for key, a in rec.items():
            out[f"{name}|{k}|{key}"] = np.array(a, copy=True)
        done = np.flatnonzero(term | trunc)
        if done.size:
            t.reset(done, seeds=[1000 * k + int(b) for b in done])
np.savez(sys.argv[1], **out)
"""


def run(tree: str, path: str) -> None:
    env = dict(os.environ, PYTHONPATH=tree, PYTHONDONTWRITEBYTECODE="1")
    subprocess.run([sys.executable, "-c", PROBE, path, repr(CASES)], cwd=tree, env=env,
                   check=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="HEAD")
    ap.add_argument("--base-tree", default=None)
    args = ap.parse_args(argv)
    base = short_rev(args.base, args.base_tree or ROOT)
    tree = contextlib.nullcontext(args.base_tree) if args.base_tree else worktree(args.base, ROOT)
    with tree as wt, tempfile.TemporaryDirectory() as tmp:
        a, b = os.path.join(tmp, "this.npz"), os.path.join(tmp, "base.npz")
        run(ROOT, a)
        run(wt, b)
        new, old = np.load(a), np.load(b)
        bad = sorted(set(new.files) ^ set(old.files))
        bad += [k for k in sorted(set(new.files) & set(old.files))
                if not np.array_equal(new[k], old[k], equal_nan=True)]
        cases = sorted({k.split("|")[0] for k in new.files})
        print(f"{len(cases)} cases, {len(new.files)} arrays compared with {base}: "
              + ("all equal" if not bad else f"{len(bad)} differ"))
        for k in bad[:40]:
            print("  differs:", k)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
