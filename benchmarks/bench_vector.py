"""Throughput of the batched vector envs (``slung_env.envs.vector``) against the per-env routes.

    python benchmarks/bench_vector.py                       # the full table (n = 3)
    python benchmarks/bench_vector.py --sizes 64 1024 --min-time 2
    python benchmarks/bench_vector.py --supersuit-check     # what the SuperSuit route does

Every row steps B systems of n quads with seeded random actions, uniform in the action box
(a fresh batch each step), at the speed protocol's timing (``benchmarks/protocol.py``: 100 Hz
control, 2 RK4 substeps of 5 ms; ``--default-timing``: the env's 25 Hz and 8), 10 s episodes,, and includes reward, observations, infos and the auto-reset of
the systems that end (random actions end ~0.85 % of the systems per step once past the first
~150 steps, which the warm-up skips). Each row reports the best and the median of a few
timed runs: the machine may be shared. Rows:

* ``SB3SharedVecEnv``   SB3 VecEnv with parameter sharing (B n sub-envs)
* ``SB3CentralVecEnv``  SB3 VecEnv, centralised (B sub-envs, 4 n actions)
* ``SlungVecEnv``       the batched multi-agent env (dict-of-arrays infos)
* ``SlungGymVectorEnv`` the Gymnasium VectorEnv (same-step autoreset)
* ``HoverTask.step only``  ``HoverTask.step`` alone (small actions, no resets, no infos):
  the floor under all rows
* ``supersuit``         the per-env route: ``pettingzoo_env_to_vec_env_v1(parallel_env())`` +
  ``concat_vec_envs_v1(..., B, num_cpus=0, base_class="stable_baselines3")`` (built from B
  fresh envs rather than cloudpickle copies; unseeded: a seeded reset raises, see
  ``--supersuit-check``)
* ``DummyVecEnv(SlungGymEnv)`` the per-env centralised route: SB3's ``DummyVecEnv`` over B
  single-agent envs

env-steps/s counts system steps (B per call); agent-steps/s = n x env-steps/s (quad steps).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine import machine_info, threading_layer  # noqa: E402  (benchmarks/machine.py)
from protocol import add_timing_argument, timing  # noqa: E402  (benchmarks/protocol.py)

from slung_env import EnvConfig, HoverTask
from slung_env.envs.vector import (
    SB3CentralVecEnv,
    SB3SharedVecEnv,
    SlungGymVectorEnv,
    SlungVecEnv,
)


# ----------------------------------------------------------------------------- machine
def machine() -> dict:
    info = machine_info(("numpy", "numba", "gymnasium", "pettingzoo", "stable_baselines3",
                         "supersuit", "torch"))
    info["SLUNG_PARALLEL_MIN_BATCH"] = os.environ.get("SLUNG_PARALLEL_MIN_BATCH", "256 (default)")
    return info


def load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


# ----------------------------------------------------------------------------- runners
class _Actions:
    """Seeded random actions, uniform in the box, a fresh float32 batch every step (the
    draw, ~1 % of a step, is timed with the step; it is the same in every row)."""

    def __init__(self, rng, shape, low, high):
        self.rng, self.shape = rng, shape
        self.low = np.asarray(low, dtype=np.float32)
        self.span = np.asarray(high, dtype=np.float32) - self.low

    def __call__(self):
        return self.rng.random(self.shape, dtype=np.float32) * self.span + self.low


def _time(step, min_time: float, min_steps: int, warmup: int, repeats: int) -> list:
    """``warmup`` untimed steps, then ``repeats`` timed runs of >= min_time s and >= min_steps
    steps each; returns [(steps, seconds)] per run (the machine is shared: report the best)."""
    i = 0
    for i in range(warmup):
        step(i)
    runs = []
    for _ in range(repeats):
        steps, t0 = 0, time.perf_counter()
        while True:
            i += 1
            step(i)
            steps += 1
            dt = time.perf_counter() - t0
            if steps >= min_steps and dt >= min_time:
                break
        runs.append((steps, dt))
    return runs


def bench_sb3(cls, B, cfg, rng, **kw):
    env = cls(B, cfg)
    env.seed(0)
    env.reset()
    sp = env.action_space
    acts = _Actions(rng, (env.num_envs, *sp.shape), sp.low, sp.high)
    return _time(lambda i: env.step(acts()), **kw)


def bench_slung(B, cfg, rng, **kw):
    env = SlungVecEnv(B, cfg)
    env.reset(seed=0)
    sp = env.single_action_space
    acts = _Actions(rng, (B, cfg.n, 4), sp.low, sp.high)
    return _time(lambda i: env.step(acts()), **kw)


def bench_gym_vector(B, cfg, rng, **kw):
    env = SlungGymVectorEnv(B, cfg)
    env.reset(seed=0)
    sp = env.single_action_space
    acts = _Actions(rng, (B, *sp.shape), sp.low, sp.high)
    return _time(lambda i: env.step(acts()), **kw)


def bench_task(B, cfg, rng, **kw):
    """``HoverTask.step`` alone (physics + observations + reward + termination) with small
    random actions (10 % of the box) and no resets: the floor under every adapter."""
    task = HoverTask(cfg, B)
    task.reset(seeds=list(range(B)))
    acts = _Actions(rng, (B, cfg.n, 4), -0.1, 0.1)

    def step(i):
        task.step(acts())
        task.t[:] = 0                       # no time limit
    return _time(step, **kw)


def reset_cost(cfg, B=256, reps=3) -> float:
    """Seconds per system of ``HoverTask.reset`` (the per-ended-system auto-reset)."""
    task = HoverTask(cfg, B)
    task.reset(seeds=list(range(B)))
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        task.reset(np.arange(B))
        best = min(best, (time.perf_counter() - t0) / B)
    return best


def bench_supersuit(B, cfg, rng, **kw):
    """What ``concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(parallel_env()), B, num_cpus=0,
    base_class="stable_baselines3")`` builds (``SB3VecEnvWrapper(ConcatVecEnv([...] * B))``),
    but with B fresh envs instead of ``cloudpickle`` copies of one: a copy must survive
    pickling, which is the env's business, not the route's cost."""
    import supersuit as ss
    from supersuit.vector.concat_vec_env import ConcatVecEnv
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    from slung_env.envs.parallel_env import parallel_env

    first = ss.pettingzoo_env_to_vec_env_v1(parallel_env(config=cfg))
    fns = [lambda: first] + [lambda: ss.pettingzoo_env_to_vec_env_v1(parallel_env(config=cfg))] * (B - 1)
    venv = SB3VecEnvWrapper(ConcatVecEnv(fns, first.observation_space, first.action_space))
    venv.reset()                                # reset(seed=...) raises: see --supersuit-check
    sp = venv.action_space
    acts = _Actions(rng, (venv.num_envs, *sp.shape), sp.low, sp.high)
    return _time(lambda i: venv.step(acts()), **kw)


def bench_dummy(B, cfg, rng, **kw):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from slung_env.envs.gym_env import SlungGymEnv

    venv = DummyVecEnv([lambda: SlungGymEnv(config=cfg) for _ in range(B)])
    venv.seed(0)
    venv.reset()
    sp = venv.action_space
    acts = _Actions(rng, (B, *sp.shape), sp.low, sp.high)
    return _time(lambda i: venv.step(acts()), **kw)


ROWS = {
    "SB3SharedVecEnv": lambda B, cfg, rng, **kw: bench_sb3(SB3SharedVecEnv, B, cfg, rng, **kw),
    "SB3CentralVecEnv": lambda B, cfg, rng, **kw: bench_sb3(SB3CentralVecEnv, B, cfg, rng, **kw),
    "SlungVecEnv": bench_slung,
    "SlungGymVectorEnv": bench_gym_vector,
    "HoverTask.step only": bench_task,
    "supersuit": bench_supersuit,
    "DummyVecEnv(SlungGymEnv)": bench_dummy,
}
OLD = ("supersuit", "DummyVecEnv(SlungGymEnv)")


def run(args) -> dict:
    cfg = EnvConfig(n=args.n, **timing(args))
    settings = {"n": cfg.n, "control_hz": cfg.control_hz, "substeps": cfg.substeps,
                "physics_dt": cfg.physics_dt, "episode_seconds": cfg.episode_seconds,
                "action_mode": cfg.action_mode,
                "actions": "uniform in the box, seeded, a fresh batch each step (draw timed)", "min_time_s": args.min_time,
                "min_steps": args.min_steps, "warmup_steps": args.warmup,
                "repeats": args.repeats}
    out = {"machine": machine(), "settings": settings, "load_before": load(), "results": []}
    out["reset_us_per_system"] = 1e6 * reset_cost(cfg)
    print(f"HoverTask.reset: {out['reset_us_per_system']:.0f} us per system", flush=True)
    for B in args.sizes:
        for name in args.rows:
            if name in OLD and B not in args.old_sizes:
                continue
            rng = np.random.default_rng(12345)
            try:
                runs = ROWS[name](B, cfg, rng, min_time=args.min_time, min_steps=args.min_steps,
                                  warmup=args.warmup, repeats=args.repeats)
            except Exception as exc:   # the per-env routes may not work: say so in the table
                out["results"].append({"row": name, "B": B, "error": f"{type(exc).__name__}: {exc}"})
                print(f"{name:26s} B={B:5d}  FAILED {type(exc).__name__}: {exc}", flush=True)
                continue
            rates = sorted(B * st / dt for st, dt in runs)
            best, median = rates[-1], float(np.median(rates))
            out["results"].append({"row": name, "B": B, "runs": runs, "env_steps_per_s": best,
                                   "env_steps_per_s_median": median,
                                   "agent_steps_per_s": best * cfg.n,
                                   "ms_per_step": 1e3 * B / best, "load": load()})
            print(f"{name:26s} B={B:5d}  best {best:10,.0f} env-steps/s {best * cfg.n:10,.0f} "
                  f"agent-steps/s {1e3 * B / best:8.3f} ms/step; median {median:10,.0f} "
                  f"(load {load()})", flush=True)
    out["machine"]["numba_threading_layer"] = threading_layer()
    out["load_after"] = load()
    return out


def markdown(out: dict) -> str:
    m, s = out["machine"], out["settings"]
    lines = [
        f"Machine: {m['cpu']}, {m['usable_cpus']} usable CPUs (of {m['logical_cpus']}), "
        f"numba {m['numba']} with {m['numba_threads']} threads ({m['numba_threading_layer']}); "
        f"Python {m['python']}, numpy {m['numpy']}, gymnasium {m['gymnasium']}, "
        f"pettingzoo {m['pettingzoo']}, SB3 {m['stable_baselines3']}, supersuit {m['supersuit']}, "
        f"torch {m['torch']}. Load average (1/5/15 min) before {out['load_before']}, after "
        f"{out['load_after']}.",
        "",
        f"Settings: n = {s['n']}, {s['control_hz']:g} Hz control, {s['substeps']} RK4 substeps "
        f"(dt = {s['physics_dt']:g} s), {s['episode_seconds']:g} s episodes, {s['action_mode']} "
        f"actions {s['actions']}; auto-reset, reward, observations and infos included. Each "
        f"row: {s['warmup_steps']} untimed warm-up steps, then the best (and the median) of "
        f"{s['repeats']} timed runs of >= {s['min_time_s']:g} s and >= {s['min_steps']} steps. "
        f"One ``HoverTask.reset`` costs "
        f"{out['reset_us_per_system']:.0f} us per system.",
        "",
        "| env | B | env-steps/s (best) | agent-steps/s (best) | ms / step (best) | env-steps/s (median) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in out["results"]:
        if "error" in r:
            lines.append(f"| {r['row']} | {r['B']} | fails: {r['error'][:80]} | | | |")
        else:
            lines.append(f"| {r['row']} | {r['B']} | {r['env_steps_per_s']:,.0f} | "
                         f"{r['agent_steps_per_s']:,.0f} | {r['ms_per_step']:.3f} | "
                         f"{r['env_steps_per_s_median']:,.0f} |")
    res = {(r["row"], r["B"]): r for r in out["results"] if "error" not in r}
    ratios = []
    for new, old in (("SB3SharedVecEnv", "supersuit"), ("SB3CentralVecEnv", "DummyVecEnv(SlungGymEnv)")):
        for B in sorted({b for (_, b) in res}):
            if (new, B) in res and (old, B) in res:
                ratios.append(f"{new} / {old} at B = {B}: "
                              f"{res[(new, B)]['env_steps_per_s'] / res[(old, B)]['env_steps_per_s']:.1f}x")
    if ratios:
        lines += ["", "Speed-up over the old route: " + "; ".join(ratios) + "."]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- SuperSuit check
SUPERSUIT_CHECK = r'''
import traceback, numpy as np, supersuit as ss
from stable_baselines3 import PPO
from slung_env.envs.parallel_env import parallel_env

def make(B=2, **cfg):
    return ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(parallel_env(**cfg)), B,
                                 num_cpus=0, base_class="stable_baselines3")

def attempt(label, fn):
    print(f"--- {label}")
    try:
        print("ok:", fn())
    except Exception as exc:
        print(f"RAISES {type(exc).__name__}: {exc}")

v = make()
attempt("venv.seed(0); venv.reset()   [SB3's PPO(seed=...) calls env.seed(seed)]",
        lambda: (v.seed(0), v.reset().shape))
attempt("venv.reset(seed=0)", lambda: make().reset(seed=0).shape)
attempt("PPO('MlpPolicy', venv, seed=0)", lambda: type(PPO("MlpPolicy", make(), seed=0, n_steps=8, batch_size=8)).__name__)
import cloudpickle
fresh, copy = parallel_env(), cloudpickle.loads(cloudpickle.dumps(parallel_env()))
print("--- concat_vec_envs_v1 steps cloudpickled copies of the env; a copy's reset(seed=7) "
      "equals the env's:", np.array_equal(fresh.reset(seed=7)[0]["quad_0"], copy.reset(seed=7)[0]["quad_0"]))
def time_limit_check(v, label):
    print(f"--- {label}: a 5-step time limit (episode_seconds=0.2), zero actions, vs a twin ParallelEnv")
    tw = parallel_env(episode_seconds=0.2)
    v.venv.reset(seed=7); tw.reset(seed=7)     # seeding only works one level down
    for t in range(5):
        obs, rew, dones, infos = v.step(np.zeros((3, 4), np.float32))
        tobs, _, tterm, ttrunc, tinfo = tw.step({a: np.zeros(4, np.float32) for a in tw.possible_agents})
    print("twin ParallelEnv: terminations", set(tterm.values()), "truncations", set(ttrunc.values()),
          "reason", repr(tinfo["quad_0"]["reason"]))
    print("supersuit: dones", dones, dones.dtype)
    print("supersuit: 'TimeLimit.truncated' in infos:", ["TimeLimit.truncated" in i for i in infos])
    print("supersuit: infos[k]['reason']:", [i.get("reason") for i in infos])
    print("supersuit: terminal_observation == twin's last obs:",
          all(np.array_equal(infos[k]["terminal_observation"], tobs[a]) for k, a in enumerate(tw.possible_agents)))
    print("supersuit: infos[0]['tensions'] == twin's last-step tensions:",
          np.array_equal(infos[0]["tensions"], tinfo["quad_0"]["tensions"]))

time_limit_check(make(1, episode_seconds=0.2), "concat_vec_envs_v1")
from supersuit.vector.concat_vec_env import ConcatVecEnv
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper
m = ss.pettingzoo_env_to_vec_env_v1(parallel_env(episode_seconds=0.2))
time_limit_check(SB3VecEnvWrapper(ConcatVecEnv([lambda: m], m.observation_space, m.action_space)),
                 "the same wiring around the env itself (no cloudpickle copy)")
'''


def supersuit_check() -> str:
    """Run the check in a fresh interpreter and return its output."""
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-W", "ignore", "-c", SUPERSUIT_CHECK], cwd=root,
                          capture_output=True, text=True, timeout=600)
    return proc.stdout + (proc.stderr[-3000:] if proc.returncode else "")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--old-sizes", type=int, nargs="+", default=[1, 64, 1024],
                    help="sizes at which the old routes run (slow)")
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds per timed run (at least)")
    ap.add_argument("--min-steps", type=int, default=10, help="steps per timed run (at least)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per row (best reported)")
    ap.add_argument("--warmup", type=int, default=200,
                    help="untimed steps first: random actions end the first episodes after "
                    "~20-150 steps, then ~0.85 %% of the systems per step (steady state)")
    ap.add_argument("--threading-layer", choices=["omp", "workqueue", "tbb"], default=None,
                    help="numba threading layer (default: numba's choice)")
    ap.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    add_timing_argument(ap)
    ap.add_argument("--supersuit-check", action="store_true",
                    help="only run the SuperSuit route check and print what happens")
    args = ap.parse_args(argv)
    if args.supersuit_check:
        print(supersuit_check())
        return
    import numba

    if args.threading_layer:
        numba.config.THREADING_LAYER = args.threading_layer   # before the first parallel call
    if args.threads:
        numba.set_num_threads(args.threads)
    out = run(args)
    print()
    print(json.dumps(out["machine"], indent=1))
    print()
    print(markdown(out))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
