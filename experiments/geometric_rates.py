"""The geometric controller against the control rate (docs/geometric.md, "Gains and the
control rate").

For each control rate (5 ms physics steps: ``substeps = 200 / hz``) and two gain sets, the
rate-sized defaults (``GeometricGains()``, sized by ``for_rate``) and fixed 100 Hz gains
(kq 25, kw 9, kR 400, kW 36, what ``for_rate`` gives from 40 Hz on), it runs:

* ``hover``: the evaluation protocol (100 episodes, seeds 10000.., n = 3): success, final
  position error (m);
* ``track``: the figure-eight 2 m wide at 1 m/s peak (n = 3, 20 episodes) and the random
  references (n = 3, 100 episodes): success, RMS position error (m);
* ``tilted``: n = 12 at the extended sizing's least tilt for 0.375 m spacing (50 episodes):
  success.

    python experiments/geometric_rates.py [--rates 25 50 100] [--json FILE]

Deterministic: the same command gives the same numbers (no timing is measured).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents import GeometricController  # noqa: E402
from agents.geometric import GeometricGains  # noqa: E402
from slung_env import EnvConfig  # noqa: E402
from slung_env.design.layouts import fit_tilt  # noqa: E402
from slung_env.evaluation import evaluate  # noqa: E402

#: Fixed 100 Hz gains (what ``for_rate`` gives from 40 Hz on).
FIXED_100HZ = {"kq": 25.0, "kw": 9.0, "kR": 400.0, "kW": 36.0}
GAINS = {"rate-sized (default)": {}, "fixed 100 Hz gains": FIXED_100HZ}


def row(hz: float, gains: dict) -> dict:
    timing = {"control_hz": hz, "substeps": int(round(200 / hz))}
    g = dataclasses.replace(GeometricGains(), **gains)
    out = {"control_hz": hz, "substeps": timing["substeps"],
           "gains": dataclasses.asdict(g.for_rate(hz))}
    cfg = EnvConfig.make(n=3, **timing)
    m = evaluate(GeometricController(cfg, gains=g), cfg, episodes=100)
    out["hover"] = {"success": m["success_rate"], "final_error_m": m["mean_final_position_error"],
                    "terminations": dict(m["terminations"])}
    for ref, eps in (("figure_eight", 20), ("random", 100)):
        extra = {"reference_size": 2.0, "reference_speed": 1.0} if ref == "figure_eight" else {}
        cfg = EnvConfig.make(task="track", n=3, reference=ref, **extra, **timing)
        m = evaluate(GeometricController(cfg, gains=g), cfg, episodes=eps)
        out[ref] = {"success": m["success_rate"], "rms_m": m["rms_position_error"],
                    "max_m": m["max_position_error"]}
    tilt = math.degrees(fit_tilt(12, (1.0, 0.8, 0.2), 0.375, max_tilt=math.radians(80)))
    cfg = EnvConfig.make(n=12, hover_link_tilt_deg=tilt, **timing)
    m = evaluate(GeometricController(cfg, gains=g), cfg, episodes=50)
    out["tilted_n12"] = {"success": m["success_rate"], "terminations": dict(m["terminations"])}
    return out


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[20.0, 25.0, 40.0, 50.0, 100.0])
    ap.add_argument("--json", default=os.path.join(results, "geometric_rates.json"))
    a = ap.parse_args(argv)
    for hz in a.rates:
        if not (hz > 0 and (200 / hz).is_integer()):
            ap.error(f"--rates: each rate must divide 200 Hz (5 ms physics steps), got {hz:g}")
    rows = []
    print("| rate | gains (kq, kw, kR, kW) | hover | figure-eight RMS | random refs "
          "| tilted n = 12 |")
    print("|---|---|---|---|---|---|")
    for hz in a.rates:
        for name, gains in GAINS.items():
            r = row(hz, gains)
            r["name"] = name
            rows.append(r)
            g = r["gains"]
            print(f"| {hz:g} Hz ({r['substeps']} substeps) | {name}: {g['kq']:g}, {g['kw']:g}, "
                  f"{g['kR']:g}, {g['kW']:g} | {r['hover']['success']:.0%} | "
                  f"{r['figure_eight']['rms_m']:.3f} m ({r['figure_eight']['success']:.0%}) | "
                  f"{r['random']['success']:.0%}, {r['random']['rms_m']:.3f} m | "
                  f"{r['tilted_n12']['success']:.0%} |", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
