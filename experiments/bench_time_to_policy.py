"""Time to policy: how fast ``train.py`` reaches 95 % success, and what its settings trade.

Two parts, each a series of real ``train.py`` runs in subprocesses, one after another (a
benchmark must own the machine):

* ``check``: ``python train.py --max-minutes M --seed s`` (every other setting default)
  for each seed, then its final evaluation (100 episodes, seeds 10000..10099, disjoint from
  the training and validation seeds): success, the time and the steps at which validation
  first reached 95 %, throughput. The acceptance check is M = 1 on seeds 0, 1.
* ``sweep``: variants of the PPO settings (``VARIANTS``, each a list of ``train.py``
  flags over the defaults), no time cap: steps/s against the samples to 95 % validation
  success, the trade-off curve.

    python experiments/bench_time_to_policy.py check --minutes 1 --seeds 0 1 \\
        --json experiments/results/time_to_policy_latest.json
    python experiments/bench_time_to_policy.py sweep --json experiments/results/time_to_policy_sweep.json \\
        --plot docs/time_to_policy.png
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
from machine import machine_info  # noqa: E402  (benchmarks/machine.py)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: name -> train.py flags over the defaults (agents/training/hyperparams.json, "shared").
VARIANTS = {
    "default": [],
    "net 128x128": ["--net", "128,128"],
    "64 systems": ["--num-envs", "64", "--batch-size", "6144"],
    "lr 5e-4": ["--learning-rate", "0.0005"],
    "10 epochs": ["--n-epochs", "10"],
    "2 torch threads": ["--torch-threads", "2"],
}


def train_run(flags: list, out: str, seed: int) -> dict:
    """One ``train.py`` run (its final evaluation included); its records."""
    cmd = [sys.executable, os.path.join(ROOT, "train.py"), "--out", out, "--seed", str(seed),
           "--no-gif", "--no-progress", *flags]
    t = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    with open(os.path.join(out, "throughput.json")) as fh:
        thr = json.load(fh)
    with open(os.path.join(out, "eval_log.json")) as fh:
        log = json.load(fh)
    with open(os.path.join(out, "eval.json")) as fh:
        evals = json.load(fh)
    name = next(k for k in evals if k.startswith("ppo_"))     # the run's mode: ppo_<mode>
    final = evals[name]
    return {"flags": flags, "seed": seed, "policy": name, "command_s": round(wall, 1),
            "train_s": thr["wall_s"], "timesteps": thr["timesteps"],
            "steps_per_s": thr["steps_per_s"], "update_share": thr["update_share"],
            "time_to_95": log.get("time_to_95"),
            "validation": [(e["timesteps"], e["wall_s"], e["success_rate"]) for e in log["evals"]],
            "final_success": final["success_rate"],
            "final_yaw_deg": final.get("mean_final_yaw_deg"),
            "loadavg_end": thr.get("loadavg_1min_at_end")}


def report(rows: list) -> None:
    for r in rows:
        t95 = r["time_to_95"]
        t95 = f"{t95['wall_s']:6.1f} s / {t95['timesteps']:>9d} steps" if t95 else "not reached"
        print(f"{r.get('variant', 'check'):<18} seed {r['seed']}: {r['steps_per_s']:>8.0f} steps/s, "
              f"95 % validation at {t95}; final eval {r['final_success']:.0%} after "
              f"{r['train_s']} s ({r['timesteps']} steps)", flush=True)


def plot(rows: list, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for r in rows:
        t95 = r["time_to_95"]
        x = t95["timesteps"] if t95 else r["timesteps"]
        ax.scatter(x / 1e6, r["steps_per_s"] / 1e3, marker="o" if t95 else "x",
                   label=f"{r['variant']} (seed {r['seed']})" + ("" if t95 else ": not reached"))
    ax.set_xlabel("SB3 timesteps to 95 % validation success (millions)")
    ax.set_ylabel("training throughput (k timesteps/s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("train.py (n = 3): speed against samples to 95 %")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("part", choices=("check", "sweep"))
    ap.add_argument("--minutes", type=float, default=1.0, help="check: --max-minutes")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS),
                    help=f"sweep: which of {list(VARIANTS)}")
    ap.add_argument("--json", default=os.path.join(results, "time_to_policy_latest.json"))
    ap.add_argument("--plot", default=None)
    a = ap.parse_args(argv)
    unknown = [v for v in a.variants if v not in VARIANTS]
    if unknown:
        ap.error(f"--variants: unknown {unknown}; known: {list(VARIANTS)}")
    info = machine_info(("numpy", "numba", "torch", "stable_baselines3"))
    print(json.dumps(info), flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        if a.part == "check":
            for s in a.seeds:
                rows.append(train_run(["--max-minutes", str(a.minutes)], os.path.join(tmp, f"s{s}"), s))
                report(rows[-1:])
        else:
            for v in a.variants:
                for s in a.seeds:
                    r = train_run(VARIANTS[v], os.path.join(tmp, f"{len(rows)}"), s)
                    r["variant"] = v
                    rows.append(r)
                    report(rows[-1:])
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"part": a.part, "minutes": a.minutes if a.part == "check" else None,
                       "machine": info, "loadavg_end": list(os.getloadavg()), "runs": rows},
                      fh, indent=1)
    if a.plot and a.part == "sweep":
        plot(rows, a.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
