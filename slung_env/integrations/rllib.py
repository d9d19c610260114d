"""PPO on Ray RLlib (extra ``rllib``): the shared policy over the PettingZoo env, or the
central policy over the batched Gymnasium vector env.

Two modes (``MODES``):

* ``shared`` (the default): RLlib's ``ParallelPettingZooEnv`` wraps
  ``parallel_env(**env_config)`` (one system of n quads per env copy) and every quad maps
  to ONE RLlib module (``"shared"``: parameter sharing, decentralised observations, the
  team reward per quad). RLlib steps each env copy in Python, about 1k system steps/s per
  runner. Its defaults (``DEFAULTS["shared"]``) are the central recipe below (SB3's
  initialisation, log std -1, ``MeanStdFilter`` per quad, gamma 0.995, no KL penalty, no
  clipping) with 4 env copies per runner, fragments of 250 steps and minibatches of 1500
  quad steps (docs/marl.md: 75 % hover in 20 minutes on 2 cores).
* ``central``: one policy on the global state (``4 n`` actions). Each env runner builds the
  batched ``slung_env.envs.vector.SlungGymVectorEnv`` of ``num_envs_per_env_runner`` systems
  through RLlib's ``VECTOR_ENTRY_POINT`` mode (NEXT_STEP autoreset, RLlib's convention):
  one compiled step for all of a runner's systems. Its defaults (``DEFAULTS["central"]``)
  are ``train.py --mode central``'s (docs/training.md): gamma 0.995, learning rate 1e-3,
  [128, 128] tanh, 5 epochs over minibatches of 4096, SB3's initialisation (orthogonal
  hidden layers of gain sqrt 2, the policy's output layer of gain 0.01: the first actions
  are near zero, i.e. hover thrust and no moment, where RLlib's default output layer
  starts at means of about +-0.5 per action), initial log std -1 (a free,
  state-independent log std, as SB3's), observations normalised by RLlib's
  ``MeanStdFilter`` connector (running statistics merged over the runners, as
  ``VecNormalize``), no KL penalty (RLlib's PPO adds one by default; SB3's has none:
  the clipped ratio alone). The value loss is not clipped and the gradient not clipped
  (RLlib's ``grad_clip`` is one global norm over policy and value, and the returns are
  not normalised: a large value gradient would otherwise shrink the policy's).

The env runners are Ray actors, so sampling scales over the cores of every node of the
cluster the driver joins:

    ray get-auth-token --generate                      # Ray 2.61: token auth (copy the
                                                       # token to every node)
    ray start --head --port 6379 --num-cpus 2          # on the head node
    ray start --address HEAD_IP:6379                   # on each worker node (optional)
    python train.py --backend rllib --address auto --num-env-runners 2 --out runs/rllib
    python train.py --backend rllib --mode central --max-minutes 25 --out runs/rllib_central

(``python -m slung_env.integrations.rllib ...`` takes the same flags.) ``--address local``
starts a private in-process instance instead (no cluster). See docs/marl.md.

Without the extra, importing this module works (``import slung_env`` never imports ray)
and ``ppo_config`` / ``train`` raise ``ImportError`` naming ``pip install -e ".[rllib]"``.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import time

from . import require

ENV_NAME = "slung_env_parallel"
CENTRAL_ENV_NAME = "slung_env_central"
MODULE = "shared"
#: RLlib's single-agent module id (``ray.rllib.core.DEFAULT_MODULE_ID``)
CENTRAL_MODULE = "default_policy"
MODES = ("shared", "central")
_EXTRA = "rllib"

#: ``ppo_config``'s settings per mode (any of them can be overridden by keyword).
DEFAULTS = {
    "shared": dict(num_envs_per_env_runner=4, rollout_fragment_length=250,
                   train_batch_size=None, minibatch_size=1500, num_epochs=5, lr=3e-4,
                   gamma=0.995, hidden=(128, 128), normalize_obs=True, log_std_init=-1.0,
                   grad_clip=None, vf_clip_param=None, use_kl_loss=False, pi_output_gain=0.01,
                   orthogonal_init=True),
    "central": dict(num_envs_per_env_runner=64, rollout_fragment_length=128,
                    train_batch_size=None, minibatch_size=4096, num_epochs=5, lr=1e-3,
                    gamma=0.995, hidden=(128, 128), normalize_obs=True, log_std_init=-1.0,
                    grad_clip=None, vf_clip_param=None, use_kl_loss=False, pi_output_gain=0.01,
                    orthogonal_init=True),
}


def _ray():
    ray = require("ray", _EXTRA, "RLlib training")
    require("ray.rllib", _EXTRA, "RLlib training")
    return ray


def env_creator(env_config: dict | None = None):
    """The RLlib multi-agent env: ``ParallelPettingZooEnv(parallel_env(**env_config))``.
    ``env_config`` holds EnvConfig keywords (``n``, ``task``, ``episode_seconds``, ...)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from ..envs.parallel_env import parallel_env

    cfg = {k: v for k, v in dict(env_config or {}).items()}
    return ParallelPettingZooEnv(parallel_env(**cfg))


def central_env_creator(env_config: dict | None = None):
    """The RLlib single-agent env of the central mode. RLlib's ``VECTOR_ENTRY_POINT`` mode
    calls it with ``env_config["num_envs"]``: then the batched ``SlungGymVectorEnv`` of that
    many systems (NEXT_STEP autoreset); without it, one ``SlungGymEnv``. The other keys are
    EnvConfig keywords."""
    from ..envs.gym_env import SlungGymEnv
    from ..envs.vector import SlungGymVectorEnv

    cfg = {k: v for k, v in dict(env_config or {}).items() if k != "num_envs"}
    if "num_envs" in dict(env_config or {}):
        return SlungGymVectorEnv(int(env_config["num_envs"]), autoreset_mode="NextStep", **cfg)
    return SlungGymEnv(**cfg)


def _shared(agent_id, *args, **kwargs) -> str:
    return MODULE


def _obs_filter_connector(env=None, spaces=None, device=None, *, multi_agent: bool):
    """RLlib's env-to-module connector factory: a ``MeanStdFilter`` (per agent when
    ``multi_agent``)."""
    from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

    return MeanStdFilter(multi_agent=multi_agent)


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    return mode


def module_id(mode: str) -> str:
    """The RLlib module that acts in ``mode``."""
    return MODULE if _check_mode(mode) == "shared" else CENTRAL_MODULE


def ppo_config(num_env_runners: int = 2, env_config: dict | None = None, *,
               mode: str = "shared", seed: int | None = 0, **settings):
    """The ``PPOConfig`` (RLlib's new API stack) of ``mode`` (``MODES``; see the module
    docstring): ``num_env_runners`` remote env runners (Ray actors, 1 CPU each), each with
    ``num_envs_per_env_runner`` env copies (central: systems of one vector env); one
    learner on the driver. ``settings`` override ``DEFAULTS[mode]``:
    ``num_envs_per_env_runner``, ``rollout_fragment_length``, ``train_batch_size`` (env
    steps per iteration; default ``max(1, num_env_runners) * num_envs_per_env_runner *
    rollout_fragment_length``), ``minibatch_size``, ``num_epochs``, ``lr``, ``gamma``,
    ``hidden``, ``normalize_obs`` (RLlib's ``MeanStdFilter``), ``log_std_init`` (None: the
    network's own log std output; a number: a free log std started there), ``grad_clip``
    and ``vf_clip_param`` (None: off), ``use_kl_loss`` (RLlib's adaptive KL penalty),
    ``pi_output_gain`` (None: RLlib's initialisation of the policy's output layer; a
    number: orthogonal of that gain, zero bias) and ``orthogonal_init`` (the encoder's
    layers orthogonal of gain sqrt 2, zero biases).

    The module is ``rllib_module.SlungPPOTorchRLModule``: it applies ``log_std_init`` and
    ``pi_output_gain`` (model config keys) in its own ``setup``, so the learner and every
    env runner build the same initialisation; ``cfg.build_algo()`` needs nothing after it."""
    _ray()
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    from .rllib_module import LOG_STD_INIT, PI_OUTPUT_GAIN, SlungPPOTorchRLModule

    _check_mode(mode)
    unknown = sorted(set(settings) - set(DEFAULTS[mode]))
    if unknown:
        raise ValueError(f"ppo_config: unknown settings {unknown}; known: {sorted(DEFAULTS[mode])}")
    st = {**DEFAULTS[mode], **settings}
    if st["train_batch_size"] is None:
        st["train_batch_size"] = (max(1, num_env_runners) * st["num_envs_per_env_runner"]
                                  * st["rollout_fragment_length"])
    init = (dict(fcnet_kernel_initializer="orthogonal_",
                 fcnet_kernel_initializer_kwargs={"gain": 2.0 ** 0.5},
                 fcnet_bias_initializer="zeros_") if st["orthogonal_init"] else {})
    model = DefaultModelConfig(fcnet_hiddens=list(st["hidden"]), fcnet_activation="tanh",
                               vf_share_layers=False,
                               free_log_std=st["log_std_init"] is not None, **init)
    spec = RLModuleSpec(module_class=SlungPPOTorchRLModule, model_config={
        **dataclasses.asdict(model), LOG_STD_INIT: st["log_std_init"],
        PI_OUTPUT_GAIN: st["pi_output_gain"]})
    runners = dict(num_env_runners=num_env_runners,
                   num_envs_per_env_runner=st["num_envs_per_env_runner"],
                   rollout_fragment_length=st["rollout_fragment_length"],
                   num_cpus_per_env_runner=1)
    cfg = PPOConfig().framework("torch").learners(num_learners=0)
    if mode == "shared":
        register_env(ENV_NAME, env_creator)
        cfg = (cfg.environment(ENV_NAME, env_config=dict(env_config or {"n": 3}))
               .multi_agent(policies={MODULE}, policy_mapping_fn=_shared)
               .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={MODULE: spec})))
        if st["normalize_obs"]:
            runners["env_to_module_connector"] = functools.partial(_obs_filter_connector,
                                                                   multi_agent=True)
    else:
        register_env(CENTRAL_ENV_NAME, central_env_creator)
        cfg = (cfg.environment(CENTRAL_ENV_NAME, env_config=dict(env_config or {"n": 3}))
               .rl_module(rl_module_spec=spec))
        runners["gym_env_vectorize_mode"] = "vector_entry_point"
        if st["normalize_obs"]:
            runners["env_to_module_connector"] = functools.partial(_obs_filter_connector,
                                                                   multi_agent=False)
    big = 1e12                                          # RLlib's "off" for the clips
    cfg = (cfg.env_runners(**runners)
           .training(train_batch_size_per_learner=int(st["train_batch_size"]),
                     minibatch_size=int(st["minibatch_size"]), num_epochs=int(st["num_epochs"]),
                     lr=st["lr"], gamma=st["gamma"], lambda_=0.95, clip_param=0.2,
                     vf_clip_param=big if st["vf_clip_param"] is None else st["vf_clip_param"],
                     grad_clip=st["grad_clip"], entropy_coeff=0.0,
                     use_kl_loss=bool(st["use_kl_loss"]))
           .reporting(metrics_num_episodes_for_smoothing=100 if mode == "central" else 20)
           .debugging(seed=seed))
    return cfg


def obs_filter(algo):
    """The observation filter (``MeanStdFilter``) of the first remote env runner (RLlib
    merges the runners' statistics every iteration), or None without one: ``(mean, std,
    clip)`` (arrays per observation entry) for the central mode; for the shared mode, whose
    filter keeps statistics per agent, ``{agent_id: (mean, std, clip)}``."""
    from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

    def grab(runner):
        import numpy as np

        for c in runner._env_to_module.connectors:
            if isinstance(c, MeanStdFilter):
                if c._filters is None:
                    return None
                stats = {aid: (np.array(f.running_stats.mean, dtype=np.float64),
                               np.array(f.running_stats.std, dtype=np.float64), f.clip)
                         for aid, f in c._filters.items()}
                return stats if c._multi_agent else next(iter(stats.values()))
        return None

    group = algo.env_runner_group
    if group.num_remote_env_runners() > 0:
        return group.foreach_env_runner(grab, local_env_runner=False,
                                        remote_worker_ids=[1])[0]
    return grab(group.local_env_runner)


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
          evaluate_episodes: int = 0, mode: str = "shared", **ppo_kwargs) -> dict:
    """Train PPO in ``mode`` for ``iterations`` (or until ``minutes`` of wall time);
    returns ``{"iterations": [...], "runner_pids": [...], ...}`` (written to
    ``out/rllib.json`` when ``out`` is given). ``evaluate_episodes`` > 0 runs the
    evaluation protocol on the trained module (``RLlibPolicy``, with the run's observation
    filter) at the end."""
    ray = connect(address)
    cfg = ppo_config(num_env_runners, env_config, mode=mode, **ppo_kwargs)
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
        result = {"address": address, "mode": mode, "num_env_runners": num_env_runners,
                  "settings": {**DEFAULTS[mode], **ppo_kwargs,
                               "hidden": list(ppo_kwargs.get("hidden", DEFAULTS[mode]["hidden"]))},
                  "cluster_resources": {k: v for k, v in ray.cluster_resources().items()
                                        if not k.startswith("node:")},
                  "nodes": len(ray.nodes()), "driver_pid": os.getpid(), "runner_pids": pids,
                  "env_config": dict(env_config or {"n": 3}), "iterations": rows,
                  "loadavg_1min_at_end": round(os.getloadavg()[0], 2)}
        if evaluate_episodes:
            from ..config import EnvConfig
            from ..evaluation import evaluate

            pol = RLlibPolicy(algo.get_module(module_id(mode)), mode=mode,
                              obs_filter=obs_filter(algo))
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
    """An RLlib RLModule as an ``agents.Policy``-like actor on a task: deterministic (the
    Gaussian's mean). ``mode`` "shared": every quad on its own observation; "central": one
    action of ``4 n`` on the global state. ``obs_filter``: the run's ``MeanStdFilter``
    statistics (``obs_filter(algo)``: ``(mean, std, clip)``, or per agent
    ``{"quad_i": (mean, std, clip)}`` in the shared mode), applied as RLlib does, or
    None."""

    def __init__(self, module, mode: str = "shared", obs_filter=None):
        self.module = module
        self.mode = _check_mode(mode)
        self.obs_filter = obs_filter
        self.name = f"rllib_{mode}"

    def reset(self, task) -> None:
        pass

    def act_task(self, task):
        import numpy as np
        import torch
        from ray.rllib.core.columns import Columns

        x = task.obs if self.mode == "shared" else task.global_state   # (B, n, D) / (B, D)
        f = self.obs_filter
        if f is not None:
            if isinstance(f, dict):                     # per agent: quad i is "quad_i"
                parts = [f[f"quad_{i}"] for i in range(task.n)]
                mean, std = np.stack([p[0] for p in parts]), np.stack([p[1] for p in parts])
                clip = parts[0][2]
            else:
                mean, std, clip = f
            x = (x - mean) / (std + 1e-8)               # RLlib's SMALL_NUMBER
            if clip:
                x = np.clip(x, -clip, clip)
        x = x.reshape(task.B * task.n, -1) if self.mode == "shared" else x.reshape(task.B, -1)
        obs = torch.as_tensor(np.asarray(x, dtype=np.float32))
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: obs})
        logits = out[Columns.ACTION_DIST_INPUTS].numpy()
        k = logits.shape[-1] // 2                       # [mean, log std] per action
        return np.clip(logits[:, :k], -1.0, 1.0).astype(np.float64).reshape(task.B, task.n, -1)


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The ``--backend rllib`` flags (shared with ``train.py``)."""
    g = ap.add_argument_group("rllib (--backend rllib; extra: pip install -e \".[rllib]\")")
    g.add_argument("--address", default="auto",
                   help="Ray cluster address: auto (the cluster `ray start --head` began), "
                        "HOST:PORT, or local (a private instance)")
    g.add_argument("--num-env-runners", type=int, default=2,
                   help="remote env runners (Ray actors, 1 CPU each)")
    g.add_argument("--envs-per-runner", type=int, default=None,
                   help="env copies per runner (central: systems of its vector env); "
                        "default per mode (shared 4, central 64)")
    g.add_argument("--rollout-fragment-length", type=int, default=None,
                   help="env steps per copy per iteration; default per mode (250, 128)")
    g.add_argument("--iterations", type=int, default=0, help="PPO iterations (0: until --max-minutes)")
    g.add_argument("--rllib-eval-episodes", type=int, default=100,
                   help="evaluation-protocol episodes at the end (0: none)")


def main_from_args(a) -> int:
    """Train from parsed flags. ``a.env_overrides`` (``train.py --backend rllib`` sets it
    from its environment flags: ``--control-hz``, ``--preset``, ``--action-mode``,
    ``--set``, ...) are EnvConfig keywords every env copy is built with."""
    mode = getattr(a, "mode", None) or "shared"
    env_config = {"n": a.n_quads or 3}
    if getattr(a, "task", None):
        env_config["task"] = a.task
    if getattr(a, "episode_seconds", None):
        env_config["episode_seconds"] = a.episode_seconds
    env_config.update(getattr(a, "env_overrides", None) or {})
    minutes = a.max_minutes if a.max_minutes and not a.iterations else 0.0
    out = a.out or os.path.join("runs", f"rllib_{mode}_n{env_config['n']}")
    over = {k: v for k, v in (("num_envs_per_env_runner", a.envs_per_runner),
                              ("rollout_fragment_length", a.rollout_fragment_length))
            if v is not None}
    res = train(address=a.address, num_env_runners=a.num_env_runners, iterations=a.iterations,
                minutes=minutes, env_config=env_config, out=out, mode=mode,
                evaluate_episodes=a.rllib_eval_episodes, seed=a.seed, **over)
    if "evaluation" in res:
        print(f"evaluation: success {res['evaluation']['success_rate']:.0%}, "
              f"return {res['evaluation']['mean_return']:.1f}")
    print(f"wrote {os.path.join(out, 'rllib.json')}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m slung_env.integrations.rllib",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=MODES, default="shared")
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


__all__ = ["CENTRAL_ENV_NAME", "CENTRAL_MODULE", "DEFAULTS", "ENV_NAME", "MODES", "MODULE",
           "RLlibPolicy", "central_env_creator", "connect", "env_creator", "module_id",
           "obs_filter", "ppo_config", "remote_runner_pids", "train"]
