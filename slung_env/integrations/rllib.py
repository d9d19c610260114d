"""Shared-policy PPO on Ray RLlib over the PettingZoo env (extra ``rllib``).

The distributed path: RLlib's ``ParallelPettingZooEnv`` wraps ``parallel_env(**env_config)``
(one system of n quads per env copy) and every quad maps to ONE RLlib module
(``"shared"``: parameter sharing, decentralised observations, the team reward per quad).
The env runners are Ray actors, so sampling scales over the cores of every node of the
cluster the driver joins:

    ray get-auth-token --generate                      # Ray 2.61: token auth (copy the
                                                       # token to every node)
    ray start --head --port 6379 --num-cpus 2          # on the head node
    ray start --address HEAD_IP:6379                   # on each worker node (optional)
    python train.py --backend rllib --address auto --num-env-runners 2 --out runs/rllib

(``python -m slung_env.integrations.rllib ...`` takes the same flags.) ``--address local``
starts a private in-process instance instead (no cluster). See docs/marl.md.

Without the extra, importing this module works (``import slung_env`` never imports ray)
and ``ppo_config`` / ``train`` raise ``ImportError`` naming ``pip install -e ".[rllib]"``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from . import require

ENV_NAME = "slung_env_parallel"
MODULE = "shared"
_EXTRA = "rllib"


def _ray():
    ray = require("ray", _EXTRA, "RLlib training")
    require("ray.rllib", _EXTRA, "RLlib training")
    return ray


def env_creator(env_config: dict | None = None):
    """The RLlib multi-agent env: ``ParallelPettingZooEnv(parallel_env(**env_config))``.
    ``env_config`` holds EnvConfig keywords (``n``, ``task``, ``episode_seconds``, ...)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from ..parallel_env import parallel_env

    cfg = {k: v for k, v in dict(env_config or {}).items()}
    return ParallelPettingZooEnv(parallel_env(**cfg))


def _shared(agent_id, *args, **kwargs) -> str:
    return MODULE


def ppo_config(num_env_runners: int = 2, env_config: dict | None = None, *,
               num_envs_per_env_runner: int = 1, rollout_fragment_length: int = 500,
               train_batch_size: int | None = None, minibatch_size: int = 1000,
               num_epochs: int = 5, lr: float = 3e-4, gamma: float = 0.99,
               hidden=(128, 128), seed: int | None = 0):
    """The ``PPOConfig`` of shared-policy PPO (RLlib's new API stack): ``num_env_runners``
    remote env runners (Ray actors, 1 CPU each), each with ``num_envs_per_env_runner`` env
    copies; one learner on the driver. ``train_batch_size`` (env steps per iteration)
    defaults to ``max(1, num_env_runners) * num_envs_per_env_runner *
    rollout_fragment_length``."""
    _ray()
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env(ENV_NAME, env_creator)
    if train_batch_size is None:
        train_batch_size = max(1, num_env_runners) * num_envs_per_env_runner * rollout_fragment_length
    cfg = (
        PPOConfig()
        .environment(ENV_NAME, env_config=dict(env_config or {"n": 3}))
        .framework("torch")
        .env_runners(num_env_runners=num_env_runners,
                     num_envs_per_env_runner=num_envs_per_env_runner,
                     rollout_fragment_length=rollout_fragment_length,
                     num_cpus_per_env_runner=1)
        .learners(num_learners=0)
        .multi_agent(policies={MODULE}, policy_mapping_fn=_shared)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            MODULE: RLModuleSpec(model_config=DefaultModelConfig(
                fcnet_hiddens=list(hidden), fcnet_activation="tanh",
                vf_share_layers=False))}))
        .training(train_batch_size_per_learner=int(train_batch_size),
                  minibatch_size=int(minibatch_size), num_epochs=int(num_epochs), lr=lr,
                  gamma=gamma, lambda_=0.95, clip_param=0.2, vf_clip_param=100.0,
                  grad_clip=0.5)
        .reporting(metrics_num_episodes_for_smoothing=20)
        .debugging(seed=seed)
    )
    return cfg


def connect(address: str = "auto"):
    """Join the Ray cluster at ``address`` (``"auto"``: the one ``ray start`` began on this
    machine; ``"local"``: start a private one). Returns the ``ray`` module."""
    ray = _ray()
    if not ray.is_initialized():
        if address == "local":
            ray.init(include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    return ray


def remote_runner_pids(algo) -> list[int]:
    """Process ids of the algorithm's remote env runners (Ray workers); [] if it samples
    locally."""
    group = algo.env_runner_group
    if group.num_remote_env_runners() == 0:
        return []
    return list(group.foreach_env_runner(lambda r: os.getpid(), local_env_runner=False))


def iteration_row(result: dict, wall: float) -> dict:
    """The numbers of one ``algo.train()`` result that the reports keep."""
    er = result.get("env_runners", {})
    return {"iteration": int(result.get("training_iteration", 0)),
            "env_steps": int(er.get("num_env_steps_sampled_lifetime",
                                    result.get("num_env_steps_sampled_lifetime", 0)) or 0),
            "episode_return_mean": er.get("episode_return_mean"),
            "episode_len_mean": er.get("episode_len_mean"),
            "sample_s": (result.get("timers", {}) or {}).get("env_runner_sampling_timer"),
            "wall_s": round(wall, 2)}


def train(*, address: str = "auto", num_env_runners: int = 2, iterations: int = 10,
          minutes: float = 0.0, env_config: dict | None = None, out: str | None = None,
          evaluate_episodes: int = 0, **ppo_kwargs) -> dict:
    """Train shared-policy PPO for ``iterations`` (or until ``minutes`` of wall time);
    returns ``{"iterations": [...], "runner_pids": [...], ...}`` (written to
    ``out/rllib.json`` when ``out`` is given). ``evaluate_episodes`` > 0 runs the
    evaluation protocol on the trained module (``RLlibPolicy``) at the end."""
    ray = connect(address)
    cfg = ppo_config(num_env_runners, env_config, **ppo_kwargs)
    algo = cfg.build_algo()
    rows = []
    t0 = time.perf_counter()
    try:
        pids = remote_runner_pids(algo)
        for _ in range(int(iterations) if iterations else 10 ** 9):
            res = algo.train()
            rows.append(iteration_row(res, time.perf_counter() - t0))
            print(json.dumps(rows[-1]), flush=True)
            if minutes and time.perf_counter() - t0 > 60 * minutes:
                break
        result = {"address": address, "num_env_runners": num_env_runners,
                  "cluster_resources": {k: v for k, v in ray.cluster_resources().items()
                                        if not k.startswith("node:")},
                  "nodes": len(ray.nodes()), "driver_pid": os.getpid(), "runner_pids": pids,
                  "env_config": dict(env_config or {"n": 3}), "iterations": rows,
                  "loadavg_1min_at_end": round(os.getloadavg()[0], 2)}
        if evaluate_episodes:
            from ..config import EnvConfig
            from ..evaluation import evaluate

            pol = RLlibPolicy(algo.get_module(MODULE))
            result["evaluation"] = evaluate(pol, EnvConfig.make(None, **result["env_config"]),
                                            episodes=int(evaluate_episodes))
        if out:
            os.makedirs(out, exist_ok=True)
            with open(os.path.join(out, "rllib.json"), "w") as fh:
                json.dump(result, fh, indent=1, default=str)
            algo.save_to_path(os.path.abspath(os.path.join(out, "checkpoint")))
        return result
    finally:
        algo.stop()


class RLlibPolicy:
    """An RLlib RLModule (the shared one) as an ``agents.Policy``-like actor on a task:
    deterministic (the Gaussian's mean), every quad on its own observation."""

    name = "rllib_shared"

    def __init__(self, module):
        self.module = module

    def reset(self, task) -> None:
        pass

    def act_task(self, task):
        import numpy as np
        import torch
        from ray.rllib.core.columns import Columns

        obs = torch.as_tensor(task.obs.reshape(task.B * task.n, -1))
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: obs})
        logits = out[Columns.ACTION_DIST_INPUTS].numpy()
        k = logits.shape[-1] // 2
        return np.clip(logits[:, :k], -1.0, 1.0).astype(np.float64).reshape(task.B, task.n, k)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The ``--backend rllib`` flags (shared with ``train.py``)."""
    g = ap.add_argument_group("rllib (--backend rllib; extra: pip install -e \".[rllib]\")")
    g.add_argument("--address", default="auto",
                   help="Ray cluster address: auto (the cluster `ray start --head` began), "
                        "HOST:PORT, or local (a private instance)")
    g.add_argument("--num-env-runners", type=int, default=2,
                   help="remote env runners (Ray actors, 1 CPU each)")
    g.add_argument("--envs-per-runner", type=int, default=1)
    g.add_argument("--rollout-fragment-length", type=int, default=500)
    g.add_argument("--iterations", type=int, default=0, help="PPO iterations (0: until --max-minutes)")
    g.add_argument("--rllib-eval-episodes", type=int, default=100,
                   help="evaluation-protocol episodes at the end (0: none)")


def main_from_args(a) -> int:
    env_config = {"n": a.n_quads or 3}
    if getattr(a, "task", None):
        env_config["task"] = a.task
    if getattr(a, "episode_seconds", None):
        env_config["episode_seconds"] = a.episode_seconds
    minutes = a.max_minutes if a.max_minutes and not a.iterations else 0.0
    out = a.out or os.path.join("runs", f"rllib_n{env_config['n']}")
    res = train(address=a.address, num_env_runners=a.num_env_runners, iterations=a.iterations,
                minutes=minutes, env_config=env_config, out=out,
                evaluate_episodes=a.rllib_eval_episodes,
                num_envs_per_env_runner=a.envs_per_runner,
                rollout_fragment_length=a.rollout_fragment_length, seed=a.seed)
    if "evaluation" in res:
        print(f"evaluation: success {res['evaluation']['success_rate']:.0%}, "
              f"return {res['evaluation']['mean_return']:.1f}")
    print(f"wrote {os.path.join(out, 'rllib.json')}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m slung_env.integrations.rllib",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--n-quads", type=int, default=3)
    ap.add_argument("--task", default=None)
    ap.add_argument("--episode-seconds", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--max-minutes", type=float, default=5.0)
    add_arguments(ap)
    return main_from_args(ap.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["ENV_NAME", "MODULE", "RLlibPolicy", "connect", "env_creator", "ppo_config",
           "remote_runner_pids", "train"]
