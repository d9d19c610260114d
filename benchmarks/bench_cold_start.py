"""The first minute as a newcomer meets it: wall time of the README's first steps in a fresh
process, from empty compile caches and then from warm ones.

Each probe runs in its own subprocess with ``SLUNG_CACHE_DIR`` set to a new empty directory
(numba's cache for the package lives there, ``slung_env.physics.jit``), then again with the
same directory (warm). Probes:

* ``physics``: the README's first code block (``SystemParams.paper_example()``,
  ``hover_state``, ``hover_thrusts``, one ``step``, ``tensions``);
* ``parallel_env``: ``import slung_env; env = slung_env.parallel_env(); env.reset(seed=0);``
  one ``env.step`` of zero actions.

    python benchmarks/bench_cold_start.py [--out benchmarks/results/cold_start_latest.txt]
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

from machine import machine_info, write_record  # noqa: E402  (benchmarks/machine.py)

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


def run(code: str, cache: str) -> float:
    """Wall time (s) of ``code`` in a fresh interpreter with the package cache ``cache``."""
    env = dict(os.environ, SLUNG_CACHE_DIR=cache, PYTHONDONTWRITEBYTECODE="1")
    env.pop("NUMBA_CACHE_DIR", None)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                   capture_output=True)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "cold_start_latest.txt"))
    args = ap.parse_args(argv)
    rows = []
    for name, code in PROBES.items():
        with tempfile.TemporaryDirectory() as cache:
            cold = run(code, cache)
            warm = run(code, cache)
        rows.append(f"| {name} | {cold:.1f} | {warm:.1f} |")
        print(rows[-1], flush=True)
    info = machine_info()
    text = "\n".join([
        "# Cold start (`benchmarks/bench_cold_start.py`)", "",
        "Machine: " + ", ".join(f"{k} {v}" for k, v in info.items()), "",
        "Wall time of a fresh `python -c` (import included), from an empty compile cache and "
        "then from the cache that run left:", "",
        "| probe | cold (s) | warm (s) |", "|---|---|---|", *rows, ""])
    write_record(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
