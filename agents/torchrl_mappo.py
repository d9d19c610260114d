"""MAPPO (or IPPO) on the native TorchRL env with TorchRL's own modules (extra ``torchrl``).

    python -m agents.torchrl_mappo --minutes 3 --out runs/torchrl_mappo
    python -m agents.torchrl_mappo --control-hz 100 --set w_heading=2   # env options

``--control-hz`` (keeping the 5 ms physics step, as in ``train.py``) and ``--set
FIELD=VALUE`` (any ``EnvConfig`` field) configure the env; default: the env's default.

Shared actor (``MultiAgentMLP``, ``share_params=True``, decentralised: each quad's own
observation) with a ``TanhNormal`` head in the action box; critic: an MLP on the global
``state`` (MAPPO, default) or each quad's own observation (``--critic local``: IPPO);
``Collector`` + ``GAE`` + ``ClipPPOLoss``, as in TorchRL's multi-agent PPO
tutorial. Writes ``curve.json`` (mean return of the episodes that ended in each batch,
frames, wall time) and ``curve.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def build(num_envs: int, n: int, critic: str, hidden: int, seed: int, **config):
    import torch
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv
    from torchrl.modules import MLP, MultiAgentMLP, ProbabilisticActor, TanhNormal

    from slung_env.integrations.torchrl_env import GROUP, SlungTorchRLEnv

    torch.manual_seed(seed)
    base = SlungTorchRLEnv(num_envs, n=n, **config)
    base.set_seed(seed)
    env = TransformedEnv(base, Compose(
        RewardSum(in_keys=[(GROUP, "reward")], out_keys=[(GROUP, "episode_reward")]),
        StepCounter()))
    obs_dim, state_dim = base.task.obs_dim, base.task.state_dim
    act = base.action_spec[GROUP, "action"]
    k = act.shape[-1]
    actor_net = nn.Sequential(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * k, n_agents=n,
                      centralised=False, share_params=True, depth=2, num_cells=hidden,
                      activation_class=nn.Tanh),
        NormalParamExtractor())
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(GROUP, "observation")],
                         out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
        spec=act, in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": act.space.low[0, 0], "high": act.space.high[0, 0]},
        return_log_prob=True)

    if critic == "state":                 # MAPPO: one value of the global state per system
        class StateValue(nn.Module):
            def __init__(self):
                super().__init__()
                self.mlp = MLP(in_features=state_dim, out_features=1, depth=2,
                               num_cells=hidden, activation_class=nn.Tanh)

            def forward(self, s):
                v = self.mlp(s)
                return v.unsqueeze(-2).expand(*v.shape[:-1], n, 1)

        value = TensorDictModule(StateValue(), in_keys=["state"],
                                 out_keys=[(GROUP, "state_value")])
    else:                                 # IPPO: each quad's own observation
        value = TensorDictModule(
            MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=n,
                          centralised=False, share_params=True, depth=2, num_cells=hidden,
                          activation_class=nn.Tanh),
            in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    return env, actor, value


def train(minutes: float, out: str, num_envs: int = 64, n: int = 3, steps: int = 100,
          critic: str = "state", hidden: int = 128, seed: int = 0, epochs: int = 4,
          minibatch: int = 1600, lr: float = 3e-4, gamma: float = 0.99,
          config: dict | None = None, flags: str = "") -> dict:
    """Train for ``minutes``; ``config``: ``EnvConfig`` keywords of the env (flat);
    ``flags``: the env flags as given on the command line (for the record)."""
    import torch
    from tensordict import TensorDict  # noqa: F401
    from torchrl.collectors import Collector
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    from slung_env.integrations.torchrl_env import GROUP

    torch.set_num_threads(1)
    env, actor, value = build(num_envs, n, critic, hidden, seed, **(config or {}))
    base_hz = env.base_env.config.control_hz
    frames = num_envs * steps
    collector = Collector(env, actor, frames_per_batch=frames, total_frames=-1,
                                  device="cpu")
    loss = ClipPPOLoss(actor_network=actor, critic_network=value, clip_epsilon=0.2,
                       entropy_coeff=0.0, normalize_advantage=True)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"),
                  value=(GROUP, "state_value"), done=(GROUP, "done"),
                  terminated=(GROUP, "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=0.95)
    opt = torch.optim.Adam(loss.parameters(), lr)
    curve = []
    t0 = time.perf_counter()
    total = 0
    for it, data in enumerate(collector):
        total += data.numel()
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        flat = data.reshape(-1)
        for _ in range(epochs):
            perm = torch.randperm(flat.shape[0])
            for j in range(0, flat.shape[0], minibatch):
                mb = flat[perm[j:j + minibatch]]
                lv = loss(mb)
                obj = lv["loss_objective"] + lv["loss_critic"] + lv["loss_entropy"]
                opt.zero_grad()
                obj.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
                opt.step()
        collector.update_policy_weights_()
        done = data["next", GROUP, "done"]
        ep = data["next", GROUP, "episode_reward"][done]
        row = {"iteration": it, "frames": total, "wall_s": round(time.perf_counter() - t0, 1),
               "episodes": int(done[..., 0, 0].sum()) if done.ndim == 4 else int(done.sum() // n),
               "mean_return": float(ep.mean()) if ep.numel() else None,
               "mean_episode_s": (float(data["next", "step_count"][data["next", "done"]]
                                        .float().mean()) / base_hz) if ep.numel() else None,
               "mean_step_reward": float(data["next", GROUP, "reward"].mean())}
        curve.append(row)
        print(row, flush=True)
        if time.perf_counter() - t0 > 60 * minutes:
            break
    collector.shutdown()
    os.makedirs(out, exist_ok=True)
    result = {"command": f"python -m agents.torchrl_mappo --minutes {minutes} --critic {critic} "
                         f"--num-envs {num_envs} --seed {seed}" + (f" {flags}" if flags else ""),
              "env": dict(config or {}), "control_hz": base_hz, "critic": critic,
              "num_envs": num_envs, "n": n, "frames_per_batch": frames,
              "loadavg_1min_at_end": round(os.getloadavg()[0], 2),
              "torch": torch.__version__, "curve": curve}
    import torchrl

    result["torchrl"] = torchrl.__version__
    with open(os.path.join(out, "curve.json"), "w") as fh:
        json.dump(result, fh, indent=1)
    _plot(curve, os.path.join(out, "curve.png"), critic, n)
    return result


def _plot(curve, path, critic, n):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    x = [r["frames"] for r in curve]
    ax.plot(x, [r["mean_return"] for r in curve], label="return of ended episodes")
    ax.set_xlabel("system steps (frames)")
    ax.set_ylabel("episode return (team reward)")
    ax2 = ax.twinx()
    ax2.plot(x, [r["mean_episode_s"] for r in curve], color="C1", alpha=0.6,
             label="episode length (s)")
    ax2.set_ylabel("episode length (s)", color="C1")
    ax.set_title(f"TorchRL {'MAPPO' if critic == 'state' else 'IPPO'} on SlungTorchRLEnv (n={n})")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=3.0)
    ap.add_argument("--out", default="runs/torchrl_mappo")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=100, help="steps per system per batch")
    ap.add_argument("--critic", choices=("state", "local"), default="state")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--control-hz", type=float, default=None,
                    help="actions per second, keeping the physics step (train.py's flag)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="an EnvConfig field (repeatable), e.g. --set episode_seconds=5")
    a = ap.parse_args(argv)
    from .training.gate import GateError

    try:
        config = env_overrides(a)
    except (GateError, ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    flags = " ".join(([f"--control-hz {a.control_hz:g}"] if a.control_hz is not None else [])
                     + [f"--set {item}" for item in a.set])
    n = config.pop("n", 3)
    train(a.minutes, a.out, a.num_envs, n=n, steps=a.steps, critic=a.critic, seed=a.seed,
          config=config, flags=flags)
    return 0


def env_overrides(a) -> dict:
    """The env's ``EnvConfig`` keywords from ``--control-hz`` and ``--set`` (``train.py``'s
    ``flag_overrides``, so both CLIs read them alike), checked by building the config."""
    from slung_env.config import EnvConfig

    from .training.config_io import flag_overrides

    ns = argparse.Namespace(task=None, n_quads=None, control_hz=a.control_hz,
                            episode_seconds=None, preset=None, action_mode=None, set=a.set)
    over = flag_overrides(ns)
    EnvConfig.make(**{"n": 3, **over})          # a bad field fails here, before torch loads
    return over


if __name__ == "__main__":
    raise SystemExit(main())
