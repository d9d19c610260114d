"""What training over several team sizes in one VecEnv costs (``slung_env.envs.teams``).

    python benchmarks/bench_teams.py [--systems 16] [--sizes 3 5 8] [--neighbors 4]

``SB3MixedTeamVecEnv`` keeps one batch per team size. This times, per SB3 step of every
sub-env, the mixed env against the same teams' ``SB3SharedVecEnv``s stepped one after the
other (what the mixed env adds: slicing the actions and concatenating the results), and
against one ``SB3SharedVecEnv`` of about as many sub-envs at a single size (the largest
of ``--sizes``). All at the env's default timing (25 Hz, 8 substeps), with the hover
action, ``--rounds`` interleaved rounds of ``--calls`` steps (best and median reported).

Writes ``benchmarks/results/teams_latest.json`` with the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402

from machine import machine_info, write_record  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--systems", type=int, default=16, help="systems per team size")
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 5, 8])
    ap.add_argument("--neighbors", type=int, default=4)
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "teams_latest.json"))
    args = ap.parse_args(argv)
    if args.systems < 1 or args.calls < 1 or args.rounds < 1 or min(args.sizes) < 1:
        ap.error("--systems, --calls, --rounds and every size must be >= 1")
    from slung_env import EnvConfig
    from slung_env.envs.teams import SB3MixedTeamVecEnv
    from slung_env.envs.vector import SB3SharedVecEnv

    cfg = EnvConfig.make(neighbors=args.neighbors)
    mixed = SB3MixedTeamVecEnv(args.systems, cfg, args.sizes)
    alone = [SB3SharedVecEnv(args.systems, cfg.replace(n=n)) for n in args.sizes]
    big = max(args.sizes)
    single = SB3SharedVecEnv(max(1, round(mixed.num_envs / big)), cfg.replace(n=big))
    envs = {"mixed": [mixed], "teams_one_by_one": alone, "one_size": [single]}
    for group in envs.values():
        for e in group:
            e.reset()
            for t in (e.teams if hasattr(e, "teams") else [e]):
                t.task.reset(perturb=False)
    zero = {id(e): np.zeros((e.num_envs, 4), np.float32) for g in envs.values() for e in g}

    def loop(group):
        for _ in range(args.calls):
            for e in group:
                e.step_async(zero[id(e)])
                e.step_wait()

    for g in envs.values():
        loop(g)                                  # compile and warm up
    times = {k: [] for k in envs}
    for _ in range(args.rounds):
        for k, g in envs.items():
            t = time.perf_counter()
            loop(g)
            times[k].append((time.perf_counter() - t) / args.calls)
    subs = {k: sum(e.num_envs for e in g) for k, g in envs.items()}
    res = {k: {"sub_envs": subs[k], "best_ms_per_step": round(1e3 * min(v), 3),
               "median_ms_per_step": round(1e3 * statistics.median(v), 3),
               "best_us_per_sub_env_step": round(1e6 * min(v) / subs[k], 3)}
           for k, v in times.items()}
    res["mixed_over_teams_one_by_one"] = round(
        min(times["mixed"]) / min(times["teams_one_by_one"]), 3)
    res["mixed_over_one_size_per_sub_env"] = round(
        res["mixed"]["best_us_per_sub_env_step"] / res["one_size"]["best_us_per_sub_env_step"], 3)
    record = {"settings": vars(args) | {"timing": "25 Hz, 8 substeps of 5 ms (the default)",
                                         "one_size_n": big},
              "results": res, "machine": machine_info()}
    write_record(args.out, json.dumps(record, indent=2))
    print(json.dumps(res, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
