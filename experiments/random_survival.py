"""How long a random policy keeps the system up, per action abstraction.

The exploration a stock RL algorithm starts with: every action drawn N(0, std^2) per
component and clipped to the box (SB3's Gaussian policy at ``log_std_init`` 0 is std 1),
from the default perturbed starts (seeds 0..B-1). Prints the mean survival time and the
termination reasons per ``action_mode``.

    python experiments/random_survival.py --modes normalized ctbr ctatt --systems 256
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
from machine import machine_info  # noqa: E402  (benchmarks/machine.py)


def survival(mode: str, systems: int, std: float, seconds: float, seed: int) -> dict:
    from slung_env import EnvConfig
    from slung_env.tasks import make_task

    cfg = EnvConfig.make(action_mode=mode)
    t = make_task(cfg, num_envs=systems)
    t.reset(seeds=range(systems))
    rng = np.random.default_rng(seed)
    alive = np.ones(systems, bool)
    steps = np.zeros(systems)
    why = collections.Counter()
    lo, hi = t.action_map.bounds()
    for _ in range(int(round(seconds * cfg.control_hz))):
        a = np.clip(rng.normal(0.0, std, (systems, t.n, len(lo))), lo, hi)
        term, _ = t.step(a)
        for b in np.nonzero(term & alive)[0]:
            why[t.REASONS[int(t.code[b])]] += 1
        alive &= ~term
        steps += alive
    return {"action_mode": mode, "std": std, "systems": systems,
            "mean_survival_s": float(steps.mean() / cfg.control_hz),
            "survived": int(alive.sum()), "reasons": dict(why)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", nargs="+", default=["normalized", "ctbr", "ctatt"])
    ap.add_argument("--systems", type=int, default=256)
    ap.add_argument("--std", type=float, default=1.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0, help="seed of the action noise")
    args = ap.parse_args()
    print(json.dumps(machine_info()))
    for mode in args.modes:
        r = survival(mode, args.systems, args.std, args.seconds, args.seed)
        print(f"{mode:>14}: survival {r['mean_survival_s']:.2f} s, {r['survived']} of "
              f"{r['systems']} to the end; reasons {r['reasons']}")


if __name__ == "__main__":
    main()
