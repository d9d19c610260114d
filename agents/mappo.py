"""MAPPO in Stable-Baselines3: decentralised shared actors, a centralised critic.

SB3 has no centralised critic, so MAPPO is PPO with a custom policy over the
parameter-sharing vector env ``slung_env.envs.vector.SB3MAPPOVecEnv``: sub-env ``k = b n + i``
observes ``[quad i's observation (task.obs_dim) | system b's global state
(task.state_dim)]``. ``MAPPOPolicy`` splits that vector at ``local_dim`` (= ``task.obs_dim``,
read from the env, never a literal): the actor network (shared by every quad) reads only
the local part, the value network only the global state. At execution time the actor
needs nothing but the quad's own observation (``tests/test_mappo.py`` checks that its
action does not change when the state part changes).

The observation normalisation (``VecNormalize``) is per entry, so normalising the
concatenated vector does not mix the two parts.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from slung_env.envs.vector import mappo_observations  # noqa: F401  (re-exported)


def _mlp(in_dim: int, sizes, activation_fn) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    last = in_dim
    for h in sizes:
        layers += [nn.Linear(last, h), activation_fn()]
        last = h
    return nn.Sequential(*layers), last


class SplitMlpExtractor(nn.Module):
    """SB3's ``MlpExtractor`` interface with the input split at ``local_dim``: the policy
    net sees ``x[..., :local_dim]``, the value net ``x[..., local_dim:]``."""

    def __init__(self, feature_dim: int, net_arch, activation_fn, local_dim: int,
                 device="cpu"):
        super().__init__()
        if not 0 < local_dim < feature_dim:
            raise ValueError(f"local_dim must be in (0, {feature_dim}), got {local_dim}")
        if isinstance(net_arch, dict):
            pi, vf = net_arch.get("pi", []), net_arch.get("vf", [])
        else:
            pi = vf = list(net_arch or [])
        self.local_dim = int(local_dim)
        self.policy_net, self.latent_dim_pi = _mlp(self.local_dim, pi, activation_fn)
        self.value_net, self.latent_dim_vf = _mlp(feature_dim - self.local_dim, vf, activation_fn)
        self.to(device)

    def forward(self, features: torch.Tensor):
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return self.policy_net(features[..., :self.local_dim])

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.value_net(features[..., self.local_dim:])


class MAPPOPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` whose actor reads the first ``local_dim`` observation entries
    and whose critic reads the rest (see the module docstring). ``local_dim`` is a policy
    keyword, saved with the model (``policy_kwargs``)."""

    def __init__(self, *args, local_dim: int, **kwargs):
        self.local_dim = int(local_dim)
        kwargs.setdefault("share_features_extractor", True)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = SplitMlpExtractor(self.features_dim, self.net_arch,
                                               self.activation_fn, self.local_dim, self.device)


__all__ = ["MAPPOPolicy", "SplitMlpExtractor", "mappo_observations"]
