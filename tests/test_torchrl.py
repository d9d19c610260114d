"""The native batched TorchRL env (extra ``torchrl``: pip install -e ".[torchrl]")."""

import numpy as np
import pytest

pytestmark = pytest.mark.torchrl
torch = pytest.importorskip("torch")
pytest.importorskip("torchrl", reason="needs the 'torchrl' extra: pip install -e \".[torchrl]\"")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from slung_env.integrations.torchrl_env import SlungTorchRLEnv  # noqa: E402
from slung_env.envs.parallel_env import parallel_env  # noqa: E402

from .timing import seconds  # noqa: E402


@pytest.mark.parametrize("n", [2, 3])
def test_check_env_specs_passes(n):
    check_env_specs(SlungTorchRLEnv(3, n=n, episode_seconds=seconds(10)), seed=0)


def test_multi_agent_keys_shapes_and_team_reward():
    env = SlungTorchRLEnv(4, n=3)
    t = env.task
    td = env.reset()
    assert td["quads", "observation"].shape == (4, 3, t.obs_dim)
    assert td["state"].shape == (4, t.state_dim)
    assert env.action_spec["quads", "action"].shape == (4, 3, 4)
    td = env.rand_step(td)
    r = td["next", "quads", "reward"]
    assert r.shape == (4, 3, 1)
    np.testing.assert_allclose(r[..., 0].numpy(), np.repeat(t.reward[:, None], 3, 1), rtol=1e-6)
    for k in ("done", "terminated", "truncated"):
        assert td["next", "quads", k].shape == (4, 3, 1) and td["next", k].shape == (4, 1)
    np.testing.assert_array_equal(td["next", "quads", "observation"].numpy(), t.obs)


def test_seeded_reset_matches_the_parallel_env():
    env = SlungTorchRLEnv(3, n=3)
    env.set_seed(11)
    s = env.reset()["state"].numpy()
    for b in range(3):
        pz = parallel_env(n=3)
        pz.reset(seed=11 + b)
        np.testing.assert_array_equal(s[b], pz.state())
    env.set_seed(11)
    np.testing.assert_array_equal(env.reset()["state"].numpy(), s)


def test_done_systems_reset_alone_in_rollouts():
    env = SlungTorchRLEnv(2, n=3, episode_seconds=seconds(5))          # 5 control steps
    env.set_seed(0)
    td = env.reset()
    zero = td.clone()
    zero["quads", "action"] = torch.zeros(2, 3, 4)
    env.task.t[1] = -100                                        # system 1 runs longer
    for _ in range(5):
        td, nxt = env.step_and_maybe_reset(zero.clone())
        zero["quads", "observation"] = nxt["quads", "observation"]
    done = td["next", "done"][:, 0]
    assert done.tolist() == [True, False]                       # time limit of system 0 only
    assert td["next", "truncated"][0, 0] and not td["next", "terminated"][0, 0]
    assert env.task.t.tolist() == [0, -95]                      # 0 was reset, 1 continued
    roll = env.rollout(12, break_when_any_done=False)
    assert roll["next", "done"].any() and roll.batch_size == (2, 12)
