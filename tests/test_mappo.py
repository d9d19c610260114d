"""MAPPO (``train.py --mode mappo``): the actor reads only the quad's own observation, the
critic only the global state; the split comes from the task (``task.obs_dim``)."""

import numpy as np
import pytest
import torch

from agents.mappo import MAPPOPolicy
from agents.ppo import PPOPolicy
from slung_env.envs.vector import SB3MAPPOVecEnv, SB3SharedVecEnv, mappo_observations


def _model(env):
    from stable_baselines3 import PPO

    return PPO(MAPPOPolicy, env, n_steps=8, batch_size=8, seed=0, device="cpu",
               policy_kwargs=dict(local_dim=env.local_dim, net_arch=[16, 16]))


def test_observation_is_own_obs_then_state():
    env = SB3MAPPOVecEnv(2, n=3)
    shared = SB3SharedVecEnv(2, n=3)
    env.seed(4)
    shared.seed(4)
    o, s = env.reset(), shared.reset()
    t = env.task
    assert env.local_dim == t.obs_dim and env.state_dim == t.state_dim
    assert o.shape == (2 * 3, t.obs_dim + t.state_dim)
    np.testing.assert_array_equal(o[:, :env.local_dim], s)
    for k in range(6):                      # sub-env k = b n + i carries system b's state
        np.testing.assert_array_equal(o[k, env.local_dim:], t.global_state[k // 3])
    np.testing.assert_array_equal(mappo_observations(t), o)


def test_actor_ignores_the_state_part_and_critic_reads_it():
    env = SB3MAPPOVecEnv(2, n=3)
    model = _model(env)
    obs = env.reset()
    L = env.local_dim
    rng = np.random.default_rng(0)
    changed = obs.copy()
    changed[:, L:] = rng.normal(0.0, 5.0, changed[:, L:].shape)
    a0, _ = model.predict(obs, deterministic=True)
    a1, _ = model.predict(changed, deterministic=True)
    np.testing.assert_array_equal(a0, a1)
    pol = model.policy
    with torch.no_grad():
        d0 = pol.get_distribution(torch.as_tensor(obs)).distribution
        d1 = pol.get_distribution(torch.as_tensor(changed)).distribution
        torch.testing.assert_close(d0.mean, d1.mean, rtol=0, atol=0)
        torch.testing.assert_close(d0.stddev, d1.stddev, rtol=0, atol=0)
        v0 = pol.predict_values(torch.as_tensor(obs))
        v1 = pol.predict_values(torch.as_tensor(changed))
    assert not torch.allclose(v0, v1)                 # the critic does see the state
    local = obs.copy()
    local[:, :L] += 1.0
    a2, _ = model.predict(local, deterministic=True)
    assert not np.allclose(a0, a2)                    # and the actor its own observation
    with torch.no_grad():                             # the critic ignores the local part
        torch.testing.assert_close(pol.predict_values(torch.as_tensor(local)), v0,
                                   rtol=0, atol=0)


def test_ppopolicy_acts_on_a_task_in_mappo_mode():
    env = SB3MAPPOVecEnv(3, n=3)
    model = _model(env)
    env.reset()
    pol = PPOPolicy(model.policy, None, "mappo")
    a = pol.act_task(env.task)
    assert a.shape == (3, 3, 4) and np.isfinite(a).all()
    ref, _ = model.predict(mappo_observations(env.task), deterministic=True)
    np.testing.assert_allclose(a, ref.reshape(3, 3, 4))


def test_bad_split_is_refused():
    from agents.mappo import SplitMlpExtractor

    with pytest.raises(ValueError, match="local_dim"):
        SplitMlpExtractor(10, [8], torch.nn.Tanh, 10)
