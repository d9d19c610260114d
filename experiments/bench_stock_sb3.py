"""Stock Stable-Baselines3 on the env's own reward: success against steps and wall time.

Unmodified SB3 algorithms with their DEFAULT hyperparameters (``PPO("MlpPolicy", venv,
seed=s)``, ``SAC("MlpPolicy", venv, seed=s)``), with ``VecNormalize`` (defaults) as the
only addition, on

* ``gym``: ``make_vec_env("SlungPayload-v0", n_envs=16)`` (the Gymnasium env: one central
  controller on the global state, ``4 n`` actions; what a new user tries first), or
* ``shared``: ``SB3SharedVecEnv(systems, config)`` (the parameter-sharing VecEnv: one SB3
  env per quad; a timestep is one quad-step, so 1M timesteps are 1M / n system steps).

Every ``--eval-every`` timesteps the policy is scored on the evaluation protocol
(``slung_env.evaluation.evaluate``: 100 episodes, seeds 10000..10099, disjoint from the
training seeds), deterministic actions, the training ``VecNormalize`` statistics frozen.
Wall time is training time only (the evaluations are excluded).

    python experiments/bench_stock_sb3.py --algo ppo --env gym --seeds 0 1 2 \\
        --steps 1000000 --set control_hz=100 --set substeps=2 \\
        --json experiments/results/stock_sb3_ppo_gym.json --plot docs/stock_sb3.png

(the record of that run, at 100 Hz; without ``--json`` a run appends to
``experiments/results/stock_sb3_latest.json``).

The acceptance check: PPO on ``gym``, 16 envs, median success of seeds 0, 1, 2
at 1M steps >= 90 %.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
from machine import machine_info  # noqa: E402  (benchmarks/machine.py)


def make_env(kind: str, systems: int, seed: int, n: int, sets: dict, box: float = 1.0):
    """The training VecEnv; ``box`` > 1 (gym only) widens the action box to ``[-box, box]``
    (gymnasium's ``RescaleAction`` maps it linearly back onto the env's ``[-1, 1]``)."""
    from stable_baselines3.common.env_util import make_vec_env

    import slung_env  # noqa: F401  (registers SlungPayload-v0)
    from slung_env import EnvConfig
    from slung_env.envs.gym_env import ENV_ID
    from slung_env.envs.vector import SB3SharedVecEnv

    if kind == "gym":
        wrap = None
        if box != 1.0:
            import gymnasium as gym

            def wrap(e):
                return gym.wrappers.RescaleAction(e, -box, box)
        return (make_vec_env(ENV_ID, n_envs=systems, seed=seed, env_kwargs={"n": n, **sets},
                             wrapper_class=wrap), "central")
    env = SB3SharedVecEnv(systems, EnvConfig(n=n, **sets))
    env.seed(seed)
    return env, "shared"


def score(model, vn, mode: str, n: int, episodes: int, sets: dict, box: float = 1.0) -> dict:
    from agents.ppo import ObsNormalizer, PPOPolicy
    from slung_env import EnvConfig
    from slung_env.evaluation import EVAL_SEED, evaluate

    class BoxPolicy(PPOPolicy):          # the action box of training, mapped back
        def act_task(self, task):
            return super().act_task(task) / box

    pol = (PPOPolicy if box == 1.0 else BoxPolicy)(
        model.policy, ObsNormalizer.from_vecnormalize(vn), mode,
        name=type(model).__name__.lower())
    m = evaluate(pol, EnvConfig(n=n, **sets), episodes=episodes, seed=EVAL_SEED)
    return {k: m[k] for k in ("success_rate", "mean_return", "mean_survival_time",
                              "mean_final_position_error", "mean_final_yaw_deg",
                              "terminations")}


def run(algo: str, kind: str, seed: int, steps: int, every: int, systems: int, n: int,
        episodes: int, threads: int, sets: dict, box: float = 1.0) -> dict:
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    torch.set_num_threads(threads)
    env, mode = make_env(kind, systems, seed, n, sets, box)
    if kind == "shared":
        env = VecMonitor(env)
    vn = VecNormalize(env)
    model = {"ppo": PPO, "sac": SAC}[algo]("MlpPolicy", vn, seed=seed, verbose=0)
    curve = []

    class Curve(BaseCallback):
        def _on_training_start(self):
            self.t0, self.eval_s, self.next = time.perf_counter(), 0.0, every

        def _on_step(self):
            if self.num_timesteps >= self.next:
                self.next += every
                t = time.perf_counter()
                row = {"timesteps": int(self.num_timesteps),
                       "wall_s": round(t - self.t0 - self.eval_s, 1),
                       **score(self.model, vn, mode, n, episodes, sets, box)}
                log_std = getattr(self.model.policy, "log_std", None)   # PPO's Gaussian
                if log_std is not None:
                    row["policy_std"] = round(float(log_std.exp().mean()), 4)
                self.eval_s += time.perf_counter() - t
                curve.append(row)
                print(f"  {algo} {kind} seed {seed}: {row['timesteps']:>9d} steps "
                      f"{row['wall_s']:7.1f} s  success {row['success_rate']:5.0%}  "
                      f"return {row['mean_return']:7.1f}  yaw {row['mean_final_yaw_deg']:5.1f} deg",
                      flush=True)
            return True

    model.learn(steps, callback=Curve())
    return {"algo": algo, "env": kind, "seed": seed, "curve": curve}


def plot(results: list, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for r in results:
        c = r["curve"]
        box = r.get("settings", {}).get("action_box", 1.0)
        label = f"{r['algo'].upper()} {r['env']} seed {r['seed']}" + "".join(
            f" {k}={v}" for k, v in r.get("set", {}).items()) + (f" box {box}" if box != 1 else "")
        for ax, key in zip(axes, ("timesteps", "wall_s")):
            ax.plot([p[key] for p in c], [100 * p["success_rate"] for p in c], "o-", label=label)
    axes[0].set_xlabel("SB3 timesteps")
    axes[1].set_xlabel("training wall time (s)")
    for ax in axes:
        ax.set_ylabel("success (%, 100 eval episodes)")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Stock SB3 (default hyperparameters + VecNormalize), env reward, n = 3")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    ap.add_argument("--env", choices=("gym", "shared"), default="gym")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--eval-every", type=int, default=250_000)
    ap.add_argument("--systems", type=int, default=16,
                    help="gym: SB3 envs; shared: systems (n SB3 envs each)")
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="an EnvConfig field for training and evaluation (JSON value; "
                         "repeatable); the issue's check uses none")
    ap.add_argument("--action-box", type=float, default=1.0, metavar="K",
                    help="gym only: train on the action box [-K, K], mapped linearly onto "
                         "the env's [-1, 1] (a smaller initial exploration std for stock "
                         "PPO; the issue's check uses 1)")
    ap.add_argument("--json", default=os.path.join(results, "stock_sb3_latest.json"),
                    help="append the results to this JSON file")
    ap.add_argument("--plot", default=None, help="figure of every run in the JSON file")
    a = ap.parse_args(argv)
    if a.steps < 1 or a.eval_every < 1 or a.systems < 1:
        ap.error("--steps, --eval-every and --systems must be >= 1")
    if not (np.isfinite(a.action_box) and a.action_box >= 1.0):
        ap.error(f"--action-box must be a finite number >= 1, got {a.action_box}")
    if a.action_box != 1.0 and a.env != "gym":
        ap.error("--action-box applies to --env gym only")
    sets = {}
    for item in a.set:
        if "=" not in item:
            ap.error(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            sets[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            sets[k.strip()] = v
    from slung_env import EnvConfig
    try:
        EnvConfig(n=a.n, **sets)
    except (TypeError, ValueError) as exc:
        ap.error(f"--set: {exc}")
    info = machine_info(("numpy", "numba", "torch", "stable_baselines3", "gymnasium"))
    print(json.dumps(info))
    results = [run(a.algo, a.env, s, a.steps, a.eval_every, a.systems, a.n, a.episodes,
                   a.torch_threads, sets, a.action_box) for s in a.seeds]
    final = [r["curve"][-1]["success_rate"] for r in results if r["curve"]]
    if final:
        print(f"{a.algo} {a.env}: success at {results[0]['curve'][-1]['timesteps']} steps per "
              f"seed {final}, median {np.median(final):.0%}")
    if a.json:
        old = []
        if os.path.exists(a.json):
            with open(a.json) as fh:
                old = json.load(fh).get("runs", [])
        def key(r):
            return (r["algo"], r["env"], r["seed"], json.dumps(r.get("set", {}), sort_keys=True),
                    r.get("settings", {}).get("action_box", 1.0))

        settings = {k: v for k, v in vars(a).items() if k not in ("json", "plot")}
        for r in results:
            r["set"], r["settings"], r["machine"] = sets, settings, info
        keep = [r for r in old if key(r) not in {key(x) for x in results}]
        with open(a.json, "w") as fh:
            json.dump({"runs": keep + results}, fh, indent=1)
        if a.plot:
            plot(keep + results, a.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
