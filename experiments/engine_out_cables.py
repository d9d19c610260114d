"""The engine-out map on cables beside rigid links, vertical and tilted, 6 s and 14 s.

The cells of ``experiments/engine_out_map.py`` (n = 3..8 at the paper's masses and layout,
``dead_weight`` and ``release``, thrusts below, near and above the LP threshold s*; a
random quad fails at a random time in (1, 2.5) s, small start perturbations, the failure-
aware ``GeometricController``), run for each link model (``rigid``, ``cable`` at its
default stiffness and damping) and each hover link tilt (0 and ``--tilt-deg``), in
episodes of 6 s and 14 s. Per cell: the task's success ("survived": no termination, and
over the last 2 s the payload within 0.3 m and 10 degrees of level), the terminations, the
peak link tension of any episode (N) and the largest payload tilt (degrees). The LP
verdict is the vertical links' (``failure_verdict``): with tilted links it is a guide.

    PYTHONPATH=. python experiments/engine_out_cables.py [--episodes 10] [--jobs 2]

writes ``experiments/results/engine_out_cables.md`` (the tables) and ``.json`` (the rows).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "benchmarks"))

from engine_out_map import MODES, NS, SEED, thrusts, verdict_class  # noqa: E402
from machine import machine_info, write_record  # noqa: E402  (benchmarks/machine.py)

MODELS = ("rigid", "cable")
SECONDS = (6.0, 14.0)


def run_cells(link_model: str, tilt_deg: float, episodes: int) -> list:
    """Every cell of one (link model, tilt), in both episode lengths."""
    from agents import GeometricController
    from slung_env import EnvConfig
    from slung_env.design.engine_out import failure_verdict
    from slung_env.evaluation import evaluate

    rows = []
    for n in NS:
        for mode in MODES:
            for level, thrust in thrusts(n, mode).items():
                for secs in SECONDS:
                    cfg = EnvConfig.make(task="engine_out", n=n, failure_mode=mode,
                                         max_thrust=thrust, episode_seconds=secs,
                                         failure_window=(1.0, 2.5), link_model=link_model,
                                         hover_link_tilt_deg=tilt_deg,
                                         reset=EnvConfig().reset.scaled(0.25))
                    p = cfg.system_params
                    verdicts = [failure_verdict(p.rho, p.m0, p.m, thrust, k, mode, g=p.g)
                                for k in range(n)]
                    worst = min(verdicts, key=lambda v: v.margin)
                    m = evaluate(GeometricController(cfg), cfg, episodes=episodes,
                                 seed=SEED + 1000 * n)
                    r = {"link_model": link_model, "tilt_deg": tilt_deg, "n": n, "mode": mode,
                         "level": level, "thrust": thrust, "seconds": secs,
                         "lp_feasible": worst.feasible, "required": worst.required_thrust,
                         "margin_fraction": worst.margin_fraction,
                         "degenerate": any(v.degenerate for v in verdicts),
                         "survived": m["success_rate"], "terminations": m["terminations"],
                         "peak_tension": m["peak_tension"], "max_tilt": m["max_tilt_deg"]}
                    r["class"] = verdict_class(r)
                    rows.append(r)
                    print(f"{link_model} tilt {tilt_deg:g} n={n} {mode:<11} {level:<5} "
                          f"{secs:4.0f} s: survived {100 * r['survived']:3.0f}%  peak T "
                          f"{r['peak_tension']:6.1f} N  max tilt {r['max_tilt']:5.1f}  "
                          f"{r['terminations']}", flush=True)
    return rows


def _cell(r: dict) -> str:
    term = ", ".join(f"{k} {v}" for k, v in r["terminations"].items() if k != "time_limit")
    return f"{100 * r['survived']:.0f}% ({r['peak_tension']:.0f} N, {r['max_tilt']:.0f}°" + (
        f"; {term})" if term else ")")


def table(rows: list, mode: str, tilt: float) -> list:
    """One table per failure mode and tilt: a row per cell, a column per (model, length)."""
    cols = [(m, s) for m in MODELS for s in SECONDS]
    out = ["| n | level | thrust (N) | LP | " + " | ".join(f"{m}, {s:.0f} s" for m, s in cols)
           + " |", "|---|---|---|---|" + "---|" * len(cols)]
    key = {(r["link_model"], r["seconds"], r["n"], r["level"]): r for r in rows
           if r["mode"] == mode and r["tilt_deg"] == tilt}
    for n in NS:
        for level in ("below", "near", "above"):
            any_r = key.get(("rigid", SECONDS[0], n, level)) or key.get(("cable", SECONDS[0], n,
                                                                          level))
            if any_r is None:
                continue
            lp = ("never" if math.isinf(any_r["required"]) else
                  f"{any_r['class']} ({100 * any_r['margin_fraction']:+.0f}%)")
            cells = [_cell(key[(m, s, n, level)]) if (m, s, n, level) in key else "-"
                     for m, s in cols]
            out.append(f"| {n} | {level} | {any_r['thrust']:.2f} | {lp} | " + " | ".join(cells)
                       + " |")
    return out


def summary(rows: list) -> list:
    """Survival of the cells the LP calls feasible with a 10 % margin (``survive``)."""
    out = ["| link model | tilt | mode | episode | feasible cells >= 95 % | mean survival |",
           "|---|---|---|---|---|---|"]
    for m in MODELS:
        for tilt in sorted({r["tilt_deg"] for r in rows}):
            for mode in MODES:
                for s in SECONDS:
                    sel = [r for r in rows if (r["link_model"], r["tilt_deg"], r["mode"],
                                               r["seconds"]) == (m, tilt, mode, s)
                           and r["class"] == "survive"]
                    if not sel:
                        continue
                    ok = sum(r["survived"] >= 0.95 for r in sel)
                    mean = sum(r["survived"] for r in sel) / len(sel)
                    out.append(f"| {m} | {tilt:g}° | {mode} | {s:.0f} s | {ok} of {len(sel)} | "
                               f"{100 * mean:.0f}% |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--tilt-deg", type=float, default=20.0)
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (one per map)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "engine_out_cables"))
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.jobs < 1 or not 0 < args.tilt_deg < 90:
        ap.error("--episodes and --jobs must be >= 1 and --tilt-deg in (0, 90)")
    t0 = time.time()
    work = [(m, t) for m in MODELS for t in (0.0, args.tilt_deg)]
    with ProcessPoolExecutor(args.jobs) as ex:
        parts = list(ex.map(run_cells, *zip(*work), [args.episodes] * len(work)))
    rows = [r for part in parts for r in part]
    elapsed = time.time() - t0
    info = machine_info()
    lines = [
        "# The engine-out map on cables and on rigid links", "",
        f"*(Written by `experiments/engine_out_cables.py --episodes {args.episodes} --tilt-deg "
        f"{args.tilt_deg:g}`: {elapsed:.0f} s on {args.jobs} processes; {info['cpu']}.)*", "",
        "Each cell: survived (peak link tension of any episode, largest payload tilt; the "
        "terminations other than the time limit). Cables at the default k = 1500 N/m, "
        "c = 0.75 N s/m; rigid links at the task's default `dead_link_damping`.", "",
        "## Summary: the cells the vertical LP calls feasible with >= 10 % margin", "",
        *summary(rows), "",
    ]
    for tilt in (0.0, args.tilt_deg):
        for mode in MODES:
            lines += [f"## {mode}, links tilted {tilt:g}°", "", *table(rows, mode, tilt), ""]
    write_record(os.path.join(args.out, "engine_out_cables.md"), "\n".join(lines))
    write_record(os.path.join(args.out, "engine_out_cables.json"), json.dumps(
        {"machine": info, "episodes": args.episodes, "rows": rows}, indent=1, default=float))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
