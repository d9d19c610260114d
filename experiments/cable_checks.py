"""The cable model's verification numbers, as published in ``docs/cables.md``.

Writes ``experiments/results/cable_checks.md`` (``--out`` to change) with:

* the MuJoCo agreement (spatial tendons with ``springlength="0 l"``, RK4 at 1e-4 s, no
  contacts) over 1 s of the slack-and-snap schedule of ``tests/test_cables.py``, for n = 2..8;
* the hover stretch and the static-hover drift over 10 s at the default 5 ms step;
* the energy drift without damping and thrust against dt;
* the payload's distance from the rigid model's trajectory against the stiffness k;
* the speed of ``SlungVecEnv`` on cables and on rigid links in one run (system steps per
  second and simulated seconds per second at the env's default timing).

    PYTHONPATH=. python experiments/cable_checks.py [--out experiments/results/cable_checks.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

from machine import machine_info, write_record  # noqa: E402  (benchmarks/machine.py)
from slung_env import SystemParams, hover_state, hover_thrusts, step  # noqa: E402
from slung_env.physics import dynamics as dyn  # noqa: E402
from tests.test_cables import agreement, perturbed, rigid_limit_errors  # noqa: E402


def mujoco_rows() -> list:
    rows = []
    for n in range(2, 9):
        err, smin, smax, _, _ = agreement(n, 100 + n)
        rows.append(f"| {n} | {err:.1e} | {100 * smin:.2f} | {100 * smax:.2f} |")
    return rows


def hover_rows() -> list:
    rows = []
    for n in (2, 3, 6, 16):
        for tilt in (0.0, 20.0):
            p = SystemParams.paper_example(n).replace(link_model="cable")
            s = hover_state(p, link_tilt=np.radians(tilt))
            f = hover_thrusts(p, link_tilt=np.radians(tilt))
            s1 = step(p, s, f, np.zeros((n, 3)), dyn.DEFAULT_DT, 2000)
            stretch = dyn.cable_stretch(p, s) / p.l
            rows.append(f"| {n} | {tilt:g} | {100 * stretch.max():.3f} | "
                        f"{np.abs(s1.data - s.data).max():.1e} |")
    return rows


def energy_rows() -> list:
    p = SystemParams.paper_example(3).replace(link_model="cable", cable_damping=0.0)
    s = perturbed(p, 7, scale=2.0)
    E0 = dyn.energy(p, s)
    rows = []
    for dt in (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4):
        s1 = step(p, s, np.zeros(3), np.zeros((3, 3)), dt, int(round(0.5 / dt)))
        rows.append(f"| {dt * 1e3:g} | {abs(dyn.energy(p, s1) - E0) / abs(E0):.1e} |")
    return rows


def rigid_limit_rows() -> list:
    ks = (3e2, 1e3, 3e3, 1e4, 3e4, 1e5)
    return [f"| {k:g} | {e:.2e} |" for k, e in zip(ks, rigid_limit_errors(ks))]


def speed_rows(B: int = 4096, steps: int = 60, rounds: int = 3) -> list:
    """SlungVecEnv at the env's default timing (25 Hz, 8 RK4 substeps of 5 ms), random
    actions, alternating the two models ``rounds`` times; best of each."""
    from slung_env import SlungVecEnv

    envs = {m: SlungVecEnv(B, link_model=m) for m in ("rigid", "cable")}
    rng = np.random.default_rng(0)
    best = {m: 0.0 for m in envs}
    for _ in range(rounds):
        for m, env in envs.items():
            env.reset(seed=0)
            shape = (steps, B, env.task.n, env.task.action_map.action_dim)
            a = rng.uniform(-0.2, 0.2, shape).astype(np.float32)
            env.step(a[0])
            t0 = time.perf_counter()
            for k in range(steps):
                env.step(a[k])
            best[m] = max(best[m], B * steps / (time.perf_counter() - t0))
    sim = 1.0 / envs["rigid"].config.control_hz
    out = [f"| {m} | {best[m] / 1e3:.0f}k | {best[m] * sim / 1e3:.1f}k |" for m in envs]
    out.append(f"| cable / rigid | {best['cable'] / best['rigid']:.2f}x | |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "experiments", "results",
                                                  "cable_checks.md"))
    ap.add_argument("--no-speed", action="store_true", help="skip the speed rows")
    args = ap.parse_args(argv)
    parts = [
        "# Cable model checks (`experiments/cable_checks.py`)", "",
        "Machine: " + ", ".join(f"{k} {v}" for k, v in machine_info().items()), "",
        "## MuJoCo agreement: 1 s of slack and snap, RK4 at 1e-4 s, cable_damping = 0", "",
        "| n | max position error (m) | least stretch (% of l) | largest stretch (% of l) |",
        "|---|---|---|---|", *mujoco_rows(), "",
        "## Static hover at the default 5 ms step, 10 s", "",
        "| n | link tilt (deg) | hover stretch (% of l) | max state drift |", "|---|---|---|---|",
        *hover_rows(), "",
        "## Energy drift, c = 0, f = M = 0, 0.5 s from a perturbed hover", "",
        "| dt (ms) | relative energy drift |", "|---|---|", *energy_rows(), "",
        "## Distance from the rigid model after 1 s (payload position), dt = 0.2 ms", "",
        "| k (N/m) | max error (m) |", "|---|---|", *rigid_limit_rows(), "",
    ]
    if not args.no_speed:
        parts += ["## SlungVecEnv, B = 4096, 25 Hz (8 x 5 ms RK4), random actions, best of 3",
                  "", "| link model | env steps/s | simulated s per s |", "|---|---|---|",
                  *speed_rows(), ""]
    text = "\n".join(parts)
    write_record(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
