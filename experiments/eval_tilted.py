"""The geometric controller on crowded swarms with tilted links, n = 2..16.

    python experiments/eval_tilted.py [--episodes 50] [--ns 2-16] [--d-safe 0.375] [--out FILE]
    python experiments/eval_tilted.py --worked-example [--episodes 50]

For each n: the paper's payload (1 x 0.8 x 0.2 m, 1.5 kg) and the env's default quads
(0.755 kg, rotor-tip radius 0.125 m: collision distance 0.25 m), links of 1 m. The tilt is
the extended sizing's: the least tilt at which the quads are d_safe apart (default
3 x 0.125 = 0.375 m, the sizing's ``3 r_q``; ``slung_env.design.layouts.fit_tilt``; 0
where the vertical layout already is). Protocol:
``slung_env.evaluation.evaluate(GeometricController(cfg), cfg, episodes=E)`` (seeds
10000.., success = no termination in 10 s and, over the last 2 s, error < 0.1 m and tilt
< 5 deg), with the reset's clearance rule (``HoverTask._keep_quads_apart``). "altered" is
the fraction of the E starts the rule scaled down and the mean factor of their largest
link tilt. Where the vertical layout builds (spacing >= 0.25 m) but is tighter than
d_safe, the vertical config is evaluated too. Prints a markdown table and the machine;
``--out`` also writes them.

``--worked-example``: the README's small payload instead (0.3 x 0.3 x 0.1 m, 3 kg; quads
0.12 m, 0.755 kg, 15 N): ``size_swarm(..., max_tilt_deg=30)`` picks n and the tilt, and the
env is built with them (``quad_radius=0.12``, ``max_thrust=15``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from agents.geometric import GeometricController  # noqa: E402
from slung_env.config import EnvConfig  # noqa: E402
from slung_env.design.layouts import fit_tilt  # noqa: E402
import numpy as np  # noqa: E402

from slung_env.physics.dynamics import SlungState, vector_angle  # noqa: E402
from slung_env.evaluation import EVAL_SEED, evaluate  # noqa: E402
from slung_env.params import PAPER_DIMS  # noqa: E402
from slung_env.tasks import make_task  # noqa: E402
from slung_env.tasks.hover import sample_perturbed  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
from machine import machine_info  # noqa: E402  (benchmarks/machine.py)

D_SAFE = 3 * 0.125


def _ns(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def _terms(m: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in m["terminations"].items() if k != "time_limit") or "-"


def _altered(cfg, E: int) -> str:
    """Fraction of the protocol's starts the clearance rule scaled, and the mean factor of
    their largest link tilt (angle from the hover's q_i over the raw draw's angle from e3)."""
    task = make_task(cfg, E)
    task.reset(seeds=[EVAL_SEED + k for k in range(E)])
    raw = sample_perturbed(cfg.reset, task.hover_start(np.arange(E)),
                           [np.random.default_rng(EVAL_SEED + k) for k in range(E)])
    a, b = SlungState.from_array(task.S), SlungState.from_array(raw)
    r = (np.max(vector_angle(a.q, task.hover_equilibrium().q[None]), axis=1)
         / np.max(vector_angle(b.q, np.array([0.0, 0.0, 1.0])), axis=1))
    hit = r < 1.0 - 1e-9
    return f"{hit.mean():.0%}" + (f" (x{r[hit].mean():.2f})" if hit.any() else "")


def worked_example(episodes: int) -> str:
    from slung_env.design.sizing import size_swarm
    from slung_env.params import G

    res = size_swarm(15.0, 0.12, 0.755 * G, 3.0 * G, (0.3, 0.3, 0.1), max_tilt_deg=30.0)
    cfg = EnvConfig(n=res.n, dims=(0.3, 0.3, 0.1), payload_mass=3.0, quad_radius=0.12,
                    max_thrust=15.0, hover_link_tilt_deg=res.link_tilt_deg)
    m = evaluate(GeometricController(cfg), cfg, episodes=episodes)
    return (f"worked example: n = {res.n}, tilt {res.link_tilt_deg:.4f} deg, hover share "
            f"{cfg.hover_thrusts[0]:.4f} N of 15 N, spacing {cfg.hover_spacing:.4f} m, "
            f"collision distance {cfg.collision_distance:.2f} m; {episodes} episodes: success "
            f"{m['success_rate']:.0%} ({_terms(m)}), mean final error "
            f"{m['mean_final_position_error']:.1e} m; starts altered {_altered(cfg, episodes)}")


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--ns", type=_ns, default=list(range(2, 17)), help="e.g. 2-16 or 8,10,12")
    ap.add_argument("--d-safe", type=float, default=D_SAFE,
                    help="quad spacing (m) the tilt is sized for; default %(default)s")
    ap.add_argument("--out", default=os.path.join(results, "tilted_eval_latest.txt"),
                    help="also write the report here")
    ap.add_argument("--worked-example", action="store_true",
                    help="evaluate the README's small-payload example instead")
    a = ap.parse_args(argv)
    if a.worked_example:
        print(worked_example(a.episodes))
        return 0
    lines = [f"geometric controller, evaluation protocol, {a.episodes} episodes per config "
             f"(seed {EVAL_SEED}), paper payload, default quads, links 1 m; tilt = least tilt "
             f"for {a.d_safe:.3f} m quad spacing", "",
             "| n | tilt (deg) | quad spacing (m) | hover share (N) | success | other "
             "terminations | mean final error (m) | starts altered (link-tilt factor) | "
             "vertical links |",
             "|---|---|---|---|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    t_all = time.perf_counter()
    for n in a.ns:
        tilt = math.degrees(fit_tilt(n, PAPER_DIMS, a.d_safe, max_tilt=math.radians(80)))
        cfg = EnvConfig(n=n, hover_link_tilt_deg=tilt)
        m = evaluate(GeometricController(cfg), cfg, episodes=a.episodes)
        vert = "same (tilt 0)"
        if tilt > 0:
            vcfg = EnvConfig(n=n)
            try:
                vcfg.check()
            except ValueError:
                vert = "refused (spacing < 0.25 m)"
            else:
                v = evaluate(GeometricController(vcfg), vcfg, episodes=a.episodes)
                vert = f"{v['success_rate']:.0%} ({_terms(v)})"
        row = (f"| {n} | {tilt:.3f} | {cfg.hover_spacing:.4f} | {cfg.hover_thrusts[0]:.4f} | "
               f"**{m['success_rate']:.0%}** | {_terms(m)} | "
               f"{m['mean_final_position_error']:.1e} | {_altered(cfg, a.episodes)} | {vert} |")
        lines.append(row)
        print(row, flush=True)
    info = machine_info()
    tail = ["", f"total {time.perf_counter() - t_all:.0f} s; machine: {info['cpu']}, "
            f"{info['usable_cpus']} usable CPUs, numba {info['numba']}, numpy {info['numpy']}, "
            f"load average {info['load_average']}"]
    print("\n".join(tail))
    if a.out:
        with open(a.out, "w") as fh:
            fh.write("\n".join(lines + tail) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
