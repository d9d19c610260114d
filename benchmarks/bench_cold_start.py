"""The first minute as a newcomer meets it, beside an earlier commit in the same run: the
wall time of the README's first steps in a fresh process, from empty compile caches and
then from warm ones, and the warm speed of a PettingZoo ``ParallelEnv.step`` at B = 1.

Each probe runs in its own subprocess, in this tree and in a temporary ``git worktree`` of
``--base`` (default ``bb44de3``, the package before the platform work), with
``SLUNG_CACHE_DIR`` (this package's numba cache, ``slung_env.physics.jit``) and
``NUMBA_CACHE_DIR`` (a tree that predates ``SLUNG_CACHE_DIR``) set to a new empty directory
(cold), then again with the same directory (warm); ``--cold-rounds`` times, the trees
alternating, each round with new empty directories (the record gives the median and the
range: one cold run on a shared machine can be seconds off). Probes:

* ``physics``: the README's first code block (``SystemParams.paper_example()``,
  ``hover_state``, ``hover_thrusts``, one ``step``, ``tensions``);
* ``parallel_env``: ``import slung_env; env = slung_env.parallel_env(); env.reset(seed=0);``
  one ``env.step`` of zero actions;
* ``step_b1`` (warm caches): ``ParallelEnv.step`` at B = 1 at 100 Hz with 2 RK4 substeps of
  5 ms in both trees (the base's default timing), exact hover, zero (hover) actions,
  resets at episode ends; the best of ``--rounds`` rounds of 5,000 steps, the trees
  alternating (which goes first swaps every round).

    python benchmarks/bench_cold_start.py [--base bb44de3] [--rounds 6] [--cold-rounds 3]
        [--out benchmarks/results/cold_start_latest.txt]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
sys.path.insert(0, HERE)

from machine import machine_info, short_rev, worktree, write_record  # noqa: E402

PROBES = {
    "physics": (
        "import numpy as np\n"
        "from slung_env import SystemParams, hover_state, hover_thrusts, step, tensions\n"
        "p = SystemParams.paper_example()\n"
        "s = hover_state(p)\n"
        "f, M = hover_thrusts(p), np.zeros((p.n, 3))\n"
        "s = step(p, s, f, M, dt=0.005)\n"
        "print(tensions(p, s, f, M))\n"),
    "parallel_env": (
        "import numpy as np\n"
        "import slung_env\n"
        "env = slung_env.parallel_env()\n"
        "obs, infos = env.reset(seed=0)\n"
        "env.step({a: np.zeros(4, np.float32) for a in env.agents})\n"),
}

STEP_B1 = (
    "import time\n"
    "import numpy as np\n"
    "import slung_env\n"
    "env = slung_env.parallel_env(control_hz=100.0, substeps=2)\n"
    "opts = {'perturb': False}\n"
    "env.reset(seed=0, options=opts)\n"
    "act = {a: np.zeros(4, np.float32) for a in env.agents}\n"
    "def steps(k):\n"
    "    for _ in range(k):\n"
    "        env.step(act)\n"
    "        if not env.agents:\n"
    "            env.reset(seed=0, options=opts)\n"
    "steps(500)\n"
    "t = time.perf_counter()\n"
    "steps(5000)\n"
    "print(5000 / (time.perf_counter() - t))\n")


def run(code: str, tree: str, cache: str) -> tuple[float, str]:
    """(wall time in s, stdout) of ``code`` in a fresh interpreter in ``tree`` (its own
    package first on the path) with the compile caches in ``cache``."""
    env = dict(os.environ, SLUNG_CACHE_DIR=cache, NUMBA_CACHE_DIR=os.path.join(cache, "numba"),
               PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=tree)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, check=True,
                       capture_output=True, text=True)
    return time.perf_counter() - t0, r.stdout


def _median_range(t: list) -> str:
    t = sorted(t)
    mid = t[len(t) // 2] if len(t) % 2 else 0.5 * (t[len(t) // 2 - 1] + t[len(t) // 2])
    return f"{mid:.1f} ({t[0]:.1f}-{t[-1]:.1f})" if len(t) > 1 else f"{mid:.1f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="bb44de3")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--cold-rounds", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "cold_start_latest.txt"))
    args = ap.parse_args(argv)
    base = short_rev(args.base, ROOT)
    rows = []
    with worktree(args.base, ROOT) as wt, tempfile.TemporaryDirectory() as tmp:
        trees = {"this tree": ROOT, f"base {base}": wt}
        order = list(trees.items())
        for name, code in PROBES.items():
            times = {label: ([], []) for label in trees}
            for r in range(args.cold_rounds):
                for label, tree in (order if r % 2 == 0 else order[::-1]):
                    cache = tempfile.mkdtemp(dir=tmp)
                    for t in times[label]:
                        t.append(run(code, tree, cache)[0])
            cells = [_median_range(t) for label in trees for t in times[label]]
            rows.append(f"| {name} | " + " | ".join(cells) + " |")
            print(rows[-1], flush=True)
        caches = {label: tempfile.mkdtemp(dir=tmp) for label in trees}
        best = dict.fromkeys(trees, 0.0)
        for r in range(args.rounds):
            for label, tree in (order if r % 2 == 0 else order[::-1]):
                best[label] = max(best[label], float(run(STEP_B1, tree, caches[label])[1]))
        this, old = best["this tree"], best[f"base {base}"]
    info = machine_info()
    text = "\n".join([
        "# Cold start and the B = 1 step (`benchmarks/bench_cold_start.py`)", "",
        "Machine: " + ", ".join(f"{k} {v}" for k, v in info.items()), "",
        f"Wall time (s) of a fresh `python -c` (import included), from empty compile caches "
        f"and then from the caches that run left, in this tree and at {base}: the median "
        f"of {args.cold_rounds} rounds, the trees alternating, with the range:", "",
        f"| probe | this tree, cold | this tree, warm | {base}, cold | {base}, warm |",
        "|---|---|---|---|---|", *rows, "",
        f"Warm `ParallelEnv.step` at B = 1, 100 Hz, 2 RK4 substeps of 5 ms, exact hover, zero "
        f"actions (best of {args.rounds} alternating rounds of 5,000 steps): this tree "
        f"{this:,.0f} steps/s, {base} {old:,.0f} steps/s, ratio {this / old:.2f}.", ""])
    write_record(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
