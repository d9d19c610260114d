"""The geometric controller on cables beside rigid links, on the evaluation protocol.

100 seeded episodes (seeds 10000..10099, ``slung_env.evaluation.evaluate``) per row, with
the controller built as a user builds it (``GeometricController(config)``): ``hover`` at
n = 3 and 6, ``track`` on the 2 m figure-eight at 1 m/s (n = 3), and ``engine_out`` at
n = 6 with 20 N quads, ``release`` and ``dead_weight``.

    PYTHONPATH=. python experiments/eval_cables.py [--episodes 100]

writes ``experiments/results/eval_cables.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "benchmarks"))

from machine import machine_info, write_record  # noqa: E402  (benchmarks/machine.py)

ROWS = (
    ("hover", "hover, n = 3", {"n": 3}),
    ("hover", "hover, n = 6", {"n": 6}),
    ("track", "track, figure-eight 2 m at 1 m/s, n = 3",
     {"n": 3, "reference": "figure_eight", "reference_size": 2.0, "reference_speed": 1.0}),
    ("engine_out", "engine_out, n = 6, 20 N, release",
     {"n": 6, "max_thrust": 20.0, "failure_mode": "release"}),
    ("engine_out", "engine_out, n = 6, 20 N, dead_weight",
     {"n": 6, "max_thrust": 20.0, "failure_mode": "dead_weight"}),
)


def _cell(m: dict) -> str:
    term = ", ".join(f"{k} {v}" for k, v in m["terminations"].items() if k != "time_limit")
    rms = f", {m['rms_position_error']:.3f} m RMS" if "rms_position_error" in m else ""
    return f"{100 * m['success_rate']:.0f}%{rms}" + (f" ({term})" if term else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "eval_cables.md"))
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    from agents import GeometricController
    from slung_env import EnvConfig
    from slung_env.evaluation import evaluate

    t0 = time.time()
    lines = ["| scenario | rigid links | cables |", "|---|---|---|"]
    for task, label, kw in ROWS:
        cells = []
        for model in ("rigid", "cable"):
            cfg = EnvConfig.make(task=task, link_model=model, **kw)
            cells.append(_cell(evaluate(GeometricController(cfg), cfg,
                                        episodes=args.episodes)))
            print(label, model, cells[-1], flush=True)
        lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
    info = machine_info()
    text = "\n".join([
        "# The geometric controller on cables and on rigid links", "",
        f"*(Written by `experiments/eval_cables.py --episodes {args.episodes}`: "
        f"{time.time() - t0:.0f} s; {info['cpu']}.)*", "",
        f"Success on the evaluation protocol ({args.episodes} seeded episodes from seed "
        "10000), `GeometricController(config)`, the env's defaults otherwise (25 Hz; cables "
        "at k = 1500 N/m, c = 0.75 N s/m); the terminations other than the time limit.", "",
        *lines, ""])
    write_record(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
