"""Cost per step against the number of quads, n = 2..16 (the scaling figure).

    python benchmarks/bench_scaling.py [--ns 2-16] [--rounds 7] [--fig docs/scaling.png]
                                       [--out benchmarks/results/bench_scaling_latest.txt]

Protocol, per n: the default config at the speed protocol's timing (``benchmarks/protocol.py``:
paper payload, default quads, 100 Hz control, 2 RK4 substeps of 5 ms), with the links tilted by the extended sizing's least tilt for 0.375 m
quad spacing where the vertical layout is tighter (``layouts.fit_tilt``; the tilt does not
change the work per step), started at the exact hover and stepped with the hover action
(the step counter is rewound, so no episode ends inside a timed loop). Parts:

* kernel, B = 1: ``dynamics.advance`` of one system by one RK4 step (5 ms);
* kernel, per system at B = 512: one RK4 step of a batch of 512 systems, divided by 512
  (``advance`` runs it on all cores: batches >= ``PARALLEL_MIN_BATCH``);
* task: ``HoverTask.step`` (B = 1): actions -> 2 RK4 substeps -> measurement, observation,
  reward, termination;
* env: ``SlungParallelEnv.step`` (PettingZoo, dicts in and out) on top of it.

Each part is a loop of calls timed with ``time.perf_counter``; every part of every n is
timed in turn, ``--rounds`` times (interleaved over parts AND n, so a burst of load from
other processes hits all n alike), and the best round is kept (the median is printed
too). The machine (CPU, cores, load, versions) is printed with the numbers.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from slung_env.config import EnvConfig  # noqa: E402
from slung_env.design.layouts import fit_tilt  # noqa: E402
from slung_env.physics.dynamics import advance, hover_state, hover_thrusts  # noqa: E402
from slung_env.params import PAPER_DIMS  # noqa: E402
from slung_env.envs.parallel_env import SlungParallelEnv  # noqa: E402

from machine import machine_info  # noqa: E402
from protocol import SPEED_TIMING  # noqa: E402

BATCH = 512


def _ns(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b) + 1)) if b else [int(x) for x in text.split(",")]


def _timed(parts: dict, rounds: int) -> dict:
    """{name: (best, median)} us per call; ``parts`` maps name -> (fn, calls, divisor)."""
    times = {k: [] for k in parts}
    for fn, calls, _ in parts.values():          # warm-up (compiles)
        for _ in range(max(1, calls // 4)):
            fn()
    for _ in range(rounds):
        for name, (fn, calls, div) in parts.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            times[name].append((time.perf_counter() - t0) / calls / div * 1e6)
    return {k: (min(v), statistics.median(v)) for k, v in times.items()}


def setup(n: int) -> tuple[float, dict]:
    """The tilt (deg) and the timed parts of n quads: name -> (fn, calls, divisor)."""
    tilt = math.degrees(fit_tilt(n, PAPER_DIMS, 0.375, max_tilt=math.radians(80)))
    cfg = EnvConfig(n=n, hover_link_tilt_deg=tilt, **SPEED_TIMING)
    p = cfg.system_params
    h = hover_state(p, link_tilt=cfg.system.link_tilt)
    S1 = h.data[None].copy()
    U1 = np.zeros((1, n, 4))
    U1[..., 0] = hover_thrusts(p, link_tilt=cfg.system.link_tilt)
    SB = np.repeat(S1, BATCH, axis=0)
    UB = np.repeat(U1, BATCH, axis=0)
    env = SlungParallelEnv(config=cfg)
    task = env.task
    env.reset(seed=0, options={"perturb": False})
    zero = {a: np.zeros(4, dtype=np.float32) for a in env.possible_agents}
    A = np.zeros((1, n, 4))
    dt = cfg.physics_dt

    def env_step():
        env.step(zero)
        task.t[0] = 0

    def task_step():
        task.step(A)
        task.t[0] = 0

    parts = {
        "kernel, B = 1 (one RK4 step)": (lambda: advance(S1, U1, task.P, dt, 1), 400, 1),
        f"kernel, per system at B = {BATCH}": (lambda: advance(SB, UB, task.P, dt, 1), 4, BATCH),
        "task: HoverTask.step (B = 1)": (task_step, 300, 1),
        "env: ParallelEnv.step": (env_step, 300, 1),
    }
    return tilt, parts


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ns", type=_ns, default=list(range(2, 17)))
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--fig", default=None, help="write the figure (PNG) here")
    ap.add_argument("--out", default=os.path.join(results, "bench_scaling_latest.txt"),
                    help="also write the report here")
    a = ap.parse_args(argv)
    info = machine_info()
    head = [f"bench_scaling: cost per step against n ({a.rounds} interleaved rounds, best "
            "(median) us per call)",
            f"machine: {info['cpu']}; {info['usable_cpus']} usable of {info['logical_cpus']} "
            f"logical CPUs; numba {info['numba']} ({info['numba_threads']} threads), numpy "
            f"{info['numpy']}, python {info['python']}; load average at start "
            f"{[round(x, 2) for x in info['load_average']]}"]
    print("\n".join(head), flush=True)
    built = {n: setup(n) for n in a.ns}
    flat = {(n, name): part for n, (_, parts) in built.items() for name, part in parts.items()}
    timed = _timed(flat, a.rounds)
    rows, data = [], {}
    for n in a.ns:
        tilt = built[n][0]
        res = data[n] = {name: timed[(n, name)] for name in built[n][1]}
        if not rows:
            rows.append("| n | tilt (deg) | " + " | ".join(res) + " |")
            rows.append("|---|---|" + "---|" * len(res))
            print("\n".join(rows), flush=True)
        row = (f"| {n} | {tilt:.2f} | "
               + " | ".join(f"{b:.2f} ({m:.2f})" for b, m in res.values()) + " |")
        rows.append(row)
        print(row, flush=True)
    tail = f"threading layer after the run: {machine_info()['numba_threading_layer']}"
    print(tail)
    if a.out:
        with open(a.out, "w") as fh:
            fh.write("\n".join(head + [""] + rows + ["", tail]) + "\n")
    if a.fig:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.5, 4.8))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        ns = sorted(data)
        for name in data[ns[0]]:
            ax.plot(ns, [data[n][name][0] for n in ns], "o-", ms=4, label=name)
        ax.set_xlabel("number of quads n")
        ax.set_ylabel("time per call (µs, best of rounds)")
        ax.set_yscale("log")
        ax.set_xticks(ns)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"cost per step vs n ({info['cpu']}, {info['usable_cpus']} cores)",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(a.fig, dpi=110)
        print(f"figure: {a.fig}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
