"""The geometric controller under ``preset="realistic"``: success on the
evaluation protocol per action mode and first seed, as in ``docs/realism.md``.

    python experiments/eval_realism.py [--modes normalized,ctbr,physical,rotor_thrusts]
        [--seeds 10000 20000 30000] [--episodes 100] [--json FILE]

Each cell is ``slung_env.evaluation.evaluate`` of ``agents.registry.make_baseline(
"geometric", cfg)`` (``realistic_gains()`` when a realism model is on) with ``cfg =
EnvConfig.make(preset="realistic", action_mode=mode)``, n = 3, over ``--episodes``
episodes from the first seed. Deterministic: the same command gives the same numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from agents.registry import make_baseline  # noqa: E402
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
from machine import machine_info  # noqa: E402  (benchmarks/machine.py)
from slung_env.config import EnvConfig  # noqa: E402
from slung_env.evaluation import EVAL_SEED, evaluate  # noqa: E402


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--modes", default="normalized,ctbr,physical,rotor_thrusts")
    ap.add_argument("--seeds", type=int, nargs="+", default=[EVAL_SEED])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--json", default=os.path.join(results, "realism_geometric_latest.json"))
    args = ap.parse_args(argv)
    rows = []
    for seed in args.seeds:
        for mode in args.modes.split(","):
            cfg = EnvConfig.make(preset="realistic", action_mode=mode)
            t0 = time.perf_counter()
            r = evaluate(make_baseline("geometric", cfg), cfg, episodes=args.episodes,
                         seed=seed)
            rows.append({"mode": mode, "seed": seed, "success_rate": r["success_rate"],
                         "mean_return": r["mean_return"],
                         "mean_final_position_error": r["mean_final_position_error"],
                         "mean_final_tilt_deg": r["mean_final_tilt_deg"],
                         "terminations": r["terminations"],
                         "seconds": time.perf_counter() - t0})
            print(f"seed {seed:>6} {mode:<14} success {r['success_rate']:.0%}  return "
                  f"{r['mean_return']:.1f}  final error {r['mean_final_position_error']:.3f} m  "
                  f"{r['terminations']}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"episodes": args.episodes, "machine": machine_info(), "rows": rows},
                      fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
