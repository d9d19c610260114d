"""Cost of the realism options: env-steps/s of the ``hover`` task with ``preset="realistic"``
against the plain hover, in one run.

    python benchmarks/bench_realism.py [--B 4096] [--steps 100] [--rounds 5] [--json FILE]

Protocol: ``Task.step`` of B systems (the batched core every adapter calls), n = 3, the
speed protocol's timing (``benchmarks/protocol.py``: 100 Hz, 2 substeps of 5 ms), driven by the constant-thrust action (the zero
action); systems that end are reset in the same loop (a partial reset, as a vector env
does), so both variants do their reset work. Each variant and action mode is timed in
turn, ``--rounds`` times interleaved (load from other processes hits all alike), after a
warm-up; the best round is reported with the median, in env-steps/s (B x steps / s), and
the fraction of plain both as best / best and as the median over the rounds of each
round's plain-to-preset time ratio ("paired": the two run back to back in one round).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from machine import machine_info  # noqa: E402  (benchmarks/machine.py: the script's own folder)
from protocol import SPEED_TIMING  # noqa: E402  (benchmarks/protocol.py)
from slung_env.tasks import make_task  # noqa: E402


def loop(task, steps: int) -> float:
    a = np.zeros((task.B, task.n, 4))
    t0 = time.perf_counter()
    for _ in range(steps):
        term, trunc = task.step(a)
        done = np.flatnonzero(term | trunc)
        if done.size:
            task.reset(done)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--B", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--modes", default="normalized,ctbr")
    ap.add_argument("--json", default=os.path.join(results, "realism_cost_latest.json"))
    args = ap.parse_args(argv)
    variants = {}
    for mode in args.modes.split(","):
        variants[f"plain/{mode}"] = make_task(num_envs=args.B, action_mode=mode, **SPEED_TIMING)
        variants[f"realistic/{mode}"] = make_task(num_envs=args.B, action_mode=mode,
                                                  preset="realistic", **SPEED_TIMING)
    for task in variants.values():
        task.reset(seeds=range(task.B))
        loop(task, 5)                                   # warm-up (compiles)
    times = {k: [] for k in variants}
    for _ in range(args.rounds):
        for k, task in variants.items():
            times[k].append(loop(task, args.steps))
    res = {}
    for k, v in times.items():
        res[k] = {"best_steps_per_s": args.B * args.steps / min(v),
                  "median_steps_per_s": args.B * args.steps / statistics.median(v)}
    print(f"B = {args.B}, {args.steps} steps x {args.rounds} rounds, "
          f"{os.cpu_count()} CPUs")
    print(f"{'variant':<24} {'best steps/s':>14} {'median steps/s':>15} {'vs plain':>9} "
          f"{'paired':>7}")
    for k, r in res.items():
        plain = "plain/" + k.split("/")[1]
        base = res[plain]["best_steps_per_s"]
        r["fraction_of_plain"] = r["best_steps_per_s"] / base
        # each round times plain then preset back to back: the median of the rounds' ratios
        # is robust to the machine's slow and fast phases, which best / best is not
        r["paired_fraction_median"] = statistics.median(
            p / q for p, q in zip(times[plain], times[k]))
        print(f"{k:<24} {r['best_steps_per_s']:>14,.0f} {r['median_steps_per_s']:>15,.0f} "
              f"{r['fraction_of_plain']:>8.0%} {r['paired_fraction_median']:>6.0%}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"B": args.B, "steps": args.steps, "rounds": args.rounds,
                       "machine": machine_info(), "results": res}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
