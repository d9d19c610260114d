"""Throughput of the PettingZoo ParallelEnv and the Gymnasium env, and where the time goes.

    python benchmarks/bench_env.py [--n 3] [--calls 500] [--rounds 60] [--profile]

Protocol: the default config at the speed protocol's timing (``benchmarks/protocol.py``:
n quads, 100 Hz control, 2 RK4 substeps of 5 ms; ``--default-timing``: the env's own 25 Hz
and 8 substeps), started at the
exact hover and stepped with the hover action, so every step does the full work and no
episode ends inside a timed loop (the step counter is rewound; a separate loop with real
episode ends and resets is reported too).

Every measured part is a loop of ``--calls`` calls timed with ``time.perf_counter``; all
parts are timed in turn, ``--rounds`` times (interleaved, so a burst of load from other
processes hits all parts alike), and the best round of each part is reported with the
median. The parts:

* ``HoverTask.step`` (the task; B = 1) and inside it ``apply_actions`` (checks + the
  compiled clip/map kernel) and the step's compiled pass as the task resolved it
  (``batch.Pass``: physics, measurement, observation, reward, termination in one call),
  with the physics (``dynamics.advance``) and the measurement alone beside it; the rest
  of ``HoverTask.step`` is its Python glue. A reset's update (the measurement and the
  hooks through ``run_jobs``, typed on every call) is timed for comparison;
* the ParallelEnv adapter: reading the actions dict, the observation dict, the
  reward/termination/truncation dicts, the infos.

``--profile`` adds a cProfile listing of the ParallelEnv loop.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from slung_env.batch import run_rows  # noqa: E402
from slung_env.envs.gym_env import SlungGymEnv  # noqa: E402
from slung_env.envs.parallel_env import SlungParallelEnv  # noqa: E402
from slung_env.physics.dynamics import advance  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from protocol import add_timing_argument, timing  # noqa: E402  (benchmarks/protocol.py)


def timed_rounds(parts: dict, calls: int, rounds: int) -> dict:
    """{name: (best, median)} µs per call of each ``fn`` in ``parts``, interleaved."""
    times = {k: [] for k in parts}
    for fn in parts.values():  # warm-up
        for _ in range(min(calls, 200)):
            fn()
    for _ in range(rounds):
        for name, fn in parts.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            times[name].append((time.perf_counter() - t0) / calls * 1e6)
    return {k: (min(v), statistics.median(v)) for k, v in times.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--calls", type=int, default=500, help="calls per timed loop")
    ap.add_argument("--rounds", type=int, default=60, help="interleaved rounds (best kept)")
    ap.add_argument("--profile", action="store_true")
    add_timing_argument(ap)
    args = ap.parse_args(argv)

    import numba

    env = SlungParallelEnv(n=args.n, **timing(args))
    genv = SlungGymEnv(n=args.n, **timing(args))
    cfg, task, gtask = env.config, env.task, genv.task
    load = f", load average {os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else ""
    print("bench_env: ParallelEnv / Gymnasium env step throughput and breakdown")
    print(f"  python {platform.python_version()}, numpy {np.__version__}, numba "
          f"{numba.__version__}, {os.cpu_count()} CPUs, numba threads "
          f"{numba.get_num_threads()}{load}")
    print(f"  config: n={cfg.n}, control_hz={cfg.control_hz:g}, substeps={cfg.substeps}, "
          f"physics_dt={cfg.physics_dt:g} s, max_steps={cfg.max_steps}, "
          f"action_mode={cfg.action_mode}; obs_dim={task.obs.shape[-1]}, "
          f"state_dim={task.global_state.shape[-1]}")
    print(f"  protocol: exact hover, hover action, {args.rounds} interleaved rounds x "
          f"{args.calls} calls per part; best (median) us per call")

    opts = {"perturb": False}
    zero = {a: np.zeros(4, dtype=np.float32) for a in env.possible_agents}
    gzero = np.zeros(4 * cfg.n, dtype=np.float32)
    A = np.zeros((1, cfg.n, 4))
    env.reset(seed=0, options=opts)
    genv.reset(seed=0, options=opts)
    measure_fn, measure_args = task._measure_job(task, task.wrench)    # 0 substeps: measure
    agents = env.possible_agents
    row = env._row

    def env_step():
        env.step(zero)
        task.t[0] = 0  # rewind: never reach the time limit in the timed loop

    def gym_step():
        genv.step(gzero)
        gtask.t[0] = 0

    def env_episodes():  # real episode ends (every max_steps) and resets
        if not env.agents:
            env.reset(options=opts)
        env.step(zero)

    def task_step():
        task.step(A)
        task.t[0] = 0

    def dicts():
        dict.fromkeys(agents, row.reward.item())
        dict.fromkeys(agents, False)
        dict.fromkeys(agents, False)

    parts = {
        "ParallelEnv.step": env_step,
        "SlungGymEnv.step": gym_step,
        "ParallelEnv loop with resets": env_episodes,
        "HoverTask.step": task_step,
        "  apply_actions": lambda: task.apply_actions(A),
        "    action map alone": lambda: task.action_map.apply(A, task),
        "  the step's compiled pass": lambda: task._job_memo["pass"].run(1),
        "    physics alone (advance)": lambda: advance(task.S, task.inputs, task.P,
                                                      cfg.physics_dt, cfg.timing.substeps),
        "    measurement alone": lambda: run_rows(measure_fn, 1, measure_args),
        "a reset's update (run_jobs)": lambda: task.update(None),
        "adapter: read actions dict": lambda: env._read_actions(zero),
        "adapter: observation dict": lambda: dict(zip(agents, row.obs.copy())),
        "adapter: reward/term/trunc dicts": dicts,
        "adapter: infos": lambda: env._infos(""),
    }
    env.reset(options=opts)
    for _ in range(2):                  # the second step resolves the task's pass
        task_step()
    res = timed_rounds(parts, args.calls, args.rounds)

    def line(name):
        b, m = res[name]
        return f"  {name:36s} {b:7.2f}  ({m:7.2f})"

    b_env, b_gym = res["ParallelEnv.step"][0], res["SlungGymEnv.step"][0]
    print(f"\nParallelEnv.step   n={cfg.n}: {b_env:6.2f} us -> {1e6 / b_env:8.0f} steps/s best, "
          f"{1e6 / res['ParallelEnv.step'][1]:8.0f} median   (target >= 20000)")
    print(f"  with episode ends and resets: "
          f"{1e6 / res['ParallelEnv loop with resets'][0]:8.0f} steps/s best")
    print(f"SlungGymEnv.step   n={cfg.n}: {b_gym:6.2f} us -> {1e6 / b_gym:8.0f} steps/s best, "
          f"{1e6 / res['SlungGymEnv.step'][1]:8.0f} median")
    print("\nbreakdown, us per call, best (median):")
    for name in parts:
        if not name.startswith(("ParallelEnv", "SlungGymEnv")):
            print(line(name))
    task_b = res["HoverTask.step"][0]
    inner = sum(res[k][0] for k in ("  apply_actions", "  the step's compiled pass"))
    adapter = sum(v[0] for k, v in res.items() if k.startswith("adapter"))
    print(f"  {'HoverTask.step Python glue':36s} {task_b - inner:7.2f}")
    print(f"\n  ParallelEnv.step {b_env:.2f} us = HoverTask.step {task_b:.2f} "
          f"({100 * task_b / b_env:.0f} %) + adapter {b_env - task_b:.2f} "
          f"(its parts alone: {adapter:.2f})")
    kernels = sum(res[k][0] for k in ("    action map alone", "  the step's compiled pass"))
    print(f"  compiled work (action map + the step's pass): {kernels:.2f} us")

    if args.profile:
        import cProfile
        import pstats

        env.reset(options=opts)
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(20 * args.calls):
            env_episodes()
        pr.disable()
        print()
        pstats.Stats(pr).sort_stats("tottime").print_stats(15)
    return 0


if __name__ == "__main__":
    sys.exit(main())
