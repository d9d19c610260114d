"""RLlib sampling throughput with 1 and 2 env runners, and the scaling efficiency.

    ray start --head --num-cpus 2          # a real local cluster (or any cluster)
    python benchmarks/bench_rllib.py --address auto --iterations 5

For each runner count: a fresh shared-policy PPO (slung_env.integrations.rllib), the
first iteration dropped (warm-up: env construction, numba), then env steps sampled per
second of sampling time (RLlib's ``env_runner_sampling_timer``) and per second of the
whole iteration (sampling + the PPO update on the driver). Efficiency = rate(k) /
(k rate(1)). Prints the machine and load; writes --json.
"""

from __future__ import annotations

import argparse
import json
import os
import time


def measure(address, runners, iterations, fragment):
    from slung_env.integrations.rllib import connect, ppo_config, remote_runner_pids

    connect(address)
    algo = ppo_config(runners, {"n": 3}, rollout_fragment_length=fragment, num_epochs=1,
                      minibatch_size=fragment).build_algo()
    try:
        pids = remote_runner_pids(algo)
        rows = []
        for _ in range(iterations):
            t = time.perf_counter()
            res = algo.train()
            wall = time.perf_counter() - t
            er = res["env_runners"]
            rows.append({"steps": int(er["num_env_steps_sampled"]),
                         "sample_s": float(res["timers"]["env_runner_sampling_timer"]),
                         "iter_s": wall})
        rows = rows[1:]
        steps = sum(r["steps"] for r in rows)
        return {"num_env_runners": runners, "runner_pids": pids, "iterations": rows,
                "env_steps_per_s_sampling": steps / sum(r["sample_s"] for r in rows),
                "env_steps_per_s_iteration": steps / sum(r["iter_s"] for r in rows)}
    finally:
        algo.stop()


def main() -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--address", default="auto")
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--fragment", type=int, default=1000, help="env steps per runner per iteration")
    ap.add_argument("--json", default=os.path.join(results, "bench_rllib_latest.json"))
    a = ap.parse_args()
    import sys

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from machine import machine_info

    load0 = os.getloadavg()
    out = {"machine": machine_info(("numpy", "numba", "torch", "ray", "gymnasium")),
           "loadavg_at_start": load0}
    res = [measure(a.address, k, a.iterations, a.fragment) for k in (1, 2)]
    base = res[0]
    for r in res:
        k = r["num_env_runners"]
        for key in ("env_steps_per_s_sampling", "env_steps_per_s_iteration"):
            r[key.replace("env_steps_per_s", "efficiency")] = r[key] / (k * base[key])
        print(f"{k} env runner(s): {r['env_steps_per_s_sampling']:8.0f} env-steps/s sampling "
              f"(efficiency {r['efficiency_sampling']:.2f}), {r['env_steps_per_s_iteration']:8.0f} "
              f"per iteration wall (efficiency {r['efficiency_iteration']:.2f})", flush=True)
    out["loadavg_at_end"] = os.getloadavg()
    out["results"] = res
    print(f"load average at start {load0}, at end {out['loadavg_at_end']}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
