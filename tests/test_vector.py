"""The batched vector envs (``slung_env.envs.vector``): equivalence with the PettingZoo env system by
system (auto-reset included), SB3 semantics (terminal observations, time-limit flags, seeding,
attribute access, wrappers, PPO determinism) and the Gymnasium ``VectorEnv``."""

from __future__ import annotations

import numpy as np
import pytest

from slung_env import EnvConfig, HoverTask
from slung_env.fields import global_state_dim as state_dim
from slung_env.fields import obs_dim
from slung_env.envs.vector import (
    INFO_KEYS,
    SB3CentralVecEnv,
    SB3SharedVecEnv,
    SlungGymVectorEnv,
    SlungVecEnv,
)

from .timing import seconds

N = 3
SHORT = {"episode_seconds": seconds(50)}   # 50 control steps: time limits inside a test


def _fresh_obs(cfg, seed, resets=1, field="obs"):
    """What a standalone single-system task shows after ``resets`` resets, the first seeded:
    the reference for "a fresh reset with the continued RNG stream"."""
    t = HoverTask(cfg, 1)
    t.reset(seeds=[seed])
    for _ in range(resets - 1):
        t.reset()
    return getattr(t, field)[0].copy()


def _cmp_agent_info(par: dict, vec: dict, b: int, i: int):
    """The ParallelEnv's info of agent i vs row b of the vector env's info arrays."""
    for key in INFO_KEYS:
        assert key in par, key
        if key == "reason":
            assert par[key] == vec[key][b], (b, par[key], vec[key][b])
        elif key == "reward_terms":          # a dict per agent, columns of an array per system
            np.testing.assert_allclose(list(par[key].values()), vec[key][b], rtol=0, atol=1e-12)
        else:
            np.testing.assert_allclose(par[key], vec[key][b], rtol=0, atol=1e-12, err_msg=key)
    # the ParallelEnv's per-agent extras
    if "tension" in par:
        assert abs(par["tension"] - vec["tensions"][b, i]) <= 1e-12
    if "thrust" in par:
        assert abs(par["thrust"] - vec["thrusts"][b, i]) <= 1e-12


# ----------------------------------------------------------------------------- ParallelEnv twin
def _actions(rng, B, T):
    """Seeded float32 actions (T, B, n, 4): systems 0 and 1 are driven to end early (one
    quad at full thrust, the others off: a slack link within a few steps; full roll and
    pitch moments: a quad tilts over), system 2 acts at random over the whole box, system 3
    holds one quad's roll moment out of the box (clipped), the others fly gently to the
    time limit."""
    A = (0.05 * rng.uniform(-1, 1, (T, B, N, 4))).astype(np.float32)
    A[:, 0, 0, 0] = 1.0
    A[:, 0, 1:, 0] = -1.0
    A[:, 1, :, 1:3] = 1.0
    A[:, 2] = rng.uniform(-1, 1, (T, N, 4)).astype(np.float32)
    A[:, 3, 0, 1] = 1.5                      # out of the box: clipped alike by both
    return A


def test_matches_parallel_env_system_by_system():
    pe = pytest.importorskip("slung_env.envs.parallel_env")
    B, T, seed = 6, 160, 2024
    vec = SlungVecEnv(B, **SHORT)
    pars = [pe.parallel_env(**SHORT) for _ in range(B)]
    agents = pars[0].possible_agents
    obs, info = vec.reset(seed=seed)
    for b, p in enumerate(pars):
        po, pi = p.reset(seed=seed + b)
        for i, a in enumerate(agents):
            np.testing.assert_array_equal(po[a], obs[b, i])
            _cmp_agent_info(pi[a], info, b, i)
        np.testing.assert_array_equal(p.state(), vec.state()[b])
    A = _actions(np.random.default_rng(7), B, T)
    ends = {"terminated": 0, "truncated": 0}
    episodes = np.ones(B, dtype=int)
    for t in range(T):
        obs, rew, term, trunc, info = vec.step(A[t])
        assert obs.dtype == np.float32 and rew.shape == (B,) and term.dtype == bool
        assert not (term & trunc).any()
        for b, p in enumerate(pars):
            po, pr, pt, ptr, pi = p.step({a: A[t, b, i] for i, a in enumerate(agents)})
            assert abs(pr[agents[0]] - rew[b]) <= 1e-12
            assert all(pt[a] == term[b] and ptr[a] == trunc[b] for a in agents)
            if term[b] or trunc[b]:
                ends["terminated" if term[b] else "truncated"] += 1
                assert info["_final_obs"][b] and info["_final_info"][b]
                for i, a in enumerate(agents):
                    np.testing.assert_array_equal(po[a], info["final_obs"][b, i])
                    _cmp_agent_info(pi[a], info["final_info"], b, i)
                np.testing.assert_array_equal(p.state(), info["final_state"][b])
                po, pi = p.reset()                   # no seed: the stream continues
                episodes[b] += 1
            elif "_final_obs" in info:
                assert not info["_final_obs"][b]
            for i, a in enumerate(agents):
                np.testing.assert_array_equal(po[a], obs[b, i])
                _cmp_agent_info(pi[a], info, b, i)
            np.testing.assert_array_equal(p.state(), vec.state()[b])
    # the scenario exercised what it should: early terminations, time limits, re-resets
    assert ends["terminated"] >= 6 and ends["truncated"] >= 6, ends
    assert episodes[0] >= 4 and episodes[1] >= 2 and episodes[3:].min() >= 3, episodes


def test_vec_env_spaces_seeding_and_errors():
    vec = SlungVecEnv(4)
    assert vec.single_observation_space.shape == (obs_dim(N),)
    assert vec.single_action_space.shape == (4,)
    with pytest.raises(RuntimeError):
        vec.step(np.zeros((4, N, 4)))
    o1, _ = vec.reset(seed=5)
    o2, _ = vec.reset(seed=5)
    o3, _ = vec.reset(seed=[5, None, 9, 8])
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(o1[[0, 3]], o3[[0, 3]])
    np.testing.assert_array_equal(o3[1], _fresh_obs(vec.config, 6, resets=2))  # continued
    np.testing.assert_array_equal(o3[2], _fresh_obs(vec.config, 9))
    for b in range(4):
        np.testing.assert_array_equal(o1[b], _fresh_obs(vec.config, 5 + b))
    with pytest.raises(ValueError):
        vec.step(np.zeros((4, N, 3)))
    with pytest.raises(ValueError):
        vec.step(np.full((4, N, 4), np.nan))
    with pytest.raises(ValueError):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError):
        vec.reset(options={"bogus": 1})
    # reset_mask: only the masked systems restart
    o, _ = vec.reset(seed=1)
    vec.step(np.zeros((4, N, 4)))
    before = vec.task.obs.copy()
    o, _ = vec.reset(seed=[None, 9, None, None],
                     options={"reset_mask": np.array([False, True, False, False])})
    np.testing.assert_array_equal(o[[0, 2, 3]], before[[0, 2, 3]])
    np.testing.assert_array_equal(o[1], _fresh_obs(vec.config, 9))


# ----------------------------------------------------------------------------- partial resets
def _craft_row(task, row, b, T):
    """Make system ``row`` of ``task`` end like system b of the crafted batch: 0 truncated
    (time limit), 1 terminated (position), 2 both at once (terminated wins), 3 non-finite
    state; 4 and 5 run on."""
    if b in (0, 2):
        task.t[row] = T - 1
    if b in (1, 2):
        task.S[row, 0] += 2.5
    if b == 3:
        task.S[row, 3] = np.nan


def _craft(task, T):
    for b in range(task.B):
        _craft_row(task, b, b, T)


EXPECT_DONE = np.array([1, 1, 1, 1, 0, 0], dtype=bool)
EXPECT_TL = np.array([1, 0, 0, 0, 0, 0], dtype=bool)
EXPECT_REASON = ["time_limit", "position_error", "position_error", "non_finite"]


@pytest.mark.parametrize("cls", [SB3SharedVecEnv, SB3CentralVecEnv])
def test_sb3_partial_resets(cls):
    B, seed = 6, 300
    cfg = EnvConfig(**SHORT)
    env = cls(B, cfg)
    k = env.per_system
    field = "obs" if k > 1 else "global_state"
    env.seed(seed)
    env.reset()
    for _ in range(3):
        env.step(np.zeros((env.num_envs, *env.action_space.shape), np.float32))
    # the twin: the same systems stepped one by one by single-system tasks
    twins = [HoverTask(cfg, 1) for _ in range(B)]
    for b, tw in enumerate(twins):
        tw.reset(seeds=[seed + b * k])
        for _ in range(3):
            tw.step(np.zeros((1, N, 4)))
    pre = getattr(env.task, field).copy()               # last finite obs (system 3)
    _craft(env.task, cfg.max_steps)
    for b, tw in enumerate(twins):
        _craft_row(tw, 0, b, cfg.max_steps)
    rng = np.random.default_rng(1)
    a = rng.uniform(-0.2, 0.2, (B, N, 4)).astype(np.float32)
    obs, rew, dones, infos = env.step(a.reshape(env.num_envs, -1))
    assert obs.dtype == np.float32 and rew.dtype == np.float32 and dones.dtype == bool
    assert len(infos) == env.num_envs
    np.testing.assert_array_equal(dones, EXPECT_DONE.repeat(k))
    for b, tw in enumerate(twins):
        tw.step(a[b][None].astype(np.float64))
        twin_obs = getattr(tw, field)[0].reshape(k, -1)
        for j in range(k):
            s = b * k + j
            assert rew[s] == np.float32(tw.reward[0])
            if EXPECT_DONE[b]:
                info = infos[s]
                assert info["TimeLimit.truncated"] == EXPECT_TL[b]
                assert info["reason"] == EXPECT_REASON[b]
                np.testing.assert_array_equal(info["terminal_observation"], twin_obs[j])
                if b == 3:        # blown up: the terminal observation is the last finite one
                    np.testing.assert_array_equal(info["terminal_observation"],
                                                  pre.reshape(env.num_envs, -1)[s])
                fresh = _fresh_obs(cfg, seed + b * k, resets=2, field=field).reshape(k, -1)
                np.testing.assert_array_equal(obs[s], fresh[j])
            else:
                assert "terminal_observation" not in infos[s]
                assert not infos[s].get("TimeLimit.truncated", False)
                np.testing.assert_array_equal(obs[s], twin_obs[j])


def test_slung_vec_env_partial_resets():
    B, seed = 6, 40
    cfg = EnvConfig(**SHORT)
    vec = SlungVecEnv(B, cfg)
    vec.reset(seed=seed)
    pre = vec.task.obs.copy()
    _craft(vec.task, cfg.max_steps)
    running = vec.task.S[4:].copy()
    obs, rew, term, trunc, info = vec.step(np.zeros((B, N, 4)))
    np.testing.assert_array_equal(term | trunc, EXPECT_DONE)
    np.testing.assert_array_equal(trunc, EXPECT_TL)
    np.testing.assert_array_equal(info["_final_obs"], EXPECT_DONE)
    assert list(info["final_info"]["reason"][:4]) == EXPECT_REASON
    assert list(info["reason"]) == [""] * B                    # rows: the new episodes
    np.testing.assert_array_equal(info["final_obs"][3], pre[3])
    assert np.all(np.isfinite(info["final_info"]["payload_position"][3]))
    for b in range(4):
        np.testing.assert_array_equal(obs[b], _fresh_obs(cfg, seed + b, resets=2))
    tw = HoverTask(cfg, 2)
    tw.S[:] = running
    tw.t[:] = 0
    tw.inputs[:] = vec.task.inputs[4:]
    tw.step(np.zeros((2, N, 4)))
    np.testing.assert_array_equal(obs[4:], tw.obs)
    np.testing.assert_array_equal(rew[4:], tw.reward)


# ----------------------------------------------------------------------------- SB3 API
@pytest.mark.parametrize("cls", [SB3SharedVecEnv, SB3CentralVecEnv])
def test_sb3_seeding_attrs_and_sanity(cls):
    from gymnasium import spaces

    B = 3
    env = cls(B)
    k = env.per_system
    assert env.num_envs == B * k
    assert isinstance(env.observation_space, spaces.Box) and env.observation_space.dtype == np.float32
    assert isinstance(env.action_space, spaces.Box) and env.action_space.dtype == np.float32
    assert env.observation_space.shape == ((obs_dim(N),) if k > 1 else (state_dim(N),))
    assert env.action_space.shape == ((4,) if k > 1 else (4 * N,))
    with pytest.raises(RuntimeError):
        env.step(np.zeros((env.num_envs, *env.action_space.shape), np.float32))
    assert env.seed(11) == [11 + j for j in range(env.num_envs)]
    o1 = env.reset()
    env.seed(11)
    o2 = env.reset()
    env.seed(12)
    o3 = env.reset()
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(o1, o3)
    field = "obs" if k > 1 else "global_state"
    for b in range(B):      # system b: the seed of sub-env b * k
        np.testing.assert_array_equal(o1[b * k:(b + 1) * k].ravel(),
                                      _fresh_obs(env.config, 11 + b * k, field=field).ravel())
    o4 = env.reset()        # seeds are used once: the streams continue
    assert not np.array_equal(o1, o4)
    # env_checker-style sanity
    assert o1.shape == (env.num_envs, *env.observation_space.shape) and o1.dtype == np.float32
    assert all(env.observation_space.contains(x) for x in o1)
    env.action_space.seed(0)
    for _ in range(5):
        acts = np.stack([env.action_space.sample() for _ in range(env.num_envs)])
        obs, rew, dones, infos = env.step(acts)
        assert obs.shape == o1.shape and obs.dtype == np.float32
        assert rew.shape == (env.num_envs,) and rew.dtype == np.float32
        assert dones.shape == (env.num_envs,) and dones.dtype == bool
        assert isinstance(infos, list) and len(infos) == env.num_envs
        assert all(isinstance(i, dict) for i in infos)
        assert all(env.observation_space.contains(x) for x in obs)
    with pytest.raises(ValueError):
        env.step(np.zeros((env.num_envs + 1, *env.action_space.shape), np.float32))
    # attributes and methods
    assert env.get_attr("n") == [N] * env.num_envs
    assert env.get_attr("config", indices=[0, 1]) == [env.config] * 2
    assert env.get_attr("render_mode", indices=0) == [None]
    assert env.has_attr("task") and not env.has_attr("no_such_attribute")
    with pytest.raises(AttributeError):
        env.get_attr("no_such_attribute")
    with pytest.raises(IndexError):
        env.get_attr("n", indices=[env.num_envs])
    env.set_attr("custom", 42)
    assert env.get_attr("custom") == [42] * env.num_envs
    if env.num_envs > 1:
        with pytest.raises(ValueError):
            env.set_attr("custom", 1, indices=[0])
    st = env.env_method("state_of", 1, indices=[0, 1])
    assert len(st) == 2 and np.array_equal(st[0].data, env.task.S[1])
    assert env.env_method("seed", 3)[0] == [3 + j for j in range(env.num_envs)]
    assert env.env_is_wrapped(object) == [False] * env.num_envs
    env.set_options({"perturb": False})
    o = env.reset()
    np.testing.assert_array_equal(o.reshape(B, -1)[0], o.reshape(B, -1)[1])  # exact hover
    with pytest.raises(ValueError):
        cls(2, render_mode="human")


def _ppo_run(make_env, seed, steps):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor, VecNormalize

    torch.set_num_threads(1)
    venv = VecCheckNan(VecNormalize(VecMonitor(make_env()), gamma=0.99), raise_exception=True)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=96, n_epochs=2, learning_rate=1e-3,
                policy_kwargs={"net_arch": [32, 32]}, seed=seed, device="cpu", verbose=0)
    model.learn(total_timesteps=steps)
    params = {k: v.detach().clone() for k, v in model.policy.state_dict().items()}
    norm = venv.venv
    return params, norm.obs_rms.mean.copy(), len(model.ep_info_buffer)


@pytest.mark.parametrize("cls", [SB3SharedVecEnv, SB3CentralVecEnv])
def test_ppo_smoke_is_deterministic(cls):
    B = 4 if cls is SB3SharedVecEnv else 12            # 12 sub-envs either way
    cfg = {"episode_seconds": seconds(25)}                     # episodes end (time limits) inside
    p1, m1, e1 = _ppo_run(lambda: cls(B, **cfg), 123, 2500)
    p2, m2, e2 = _ppo_run(lambda: cls(B, **cfg), 123, 2500)
    assert e1 > 0 and e1 == e2                           # VecMonitor saw episodes end
    np.testing.assert_array_equal(m1, m2)
    assert p1.keys() == p2.keys()
    for k in p1:
        assert np.array_equal(p1[k].numpy(), p2[k].numpy()), k
    if cls is SB3SharedVecEnv:                           # ... and the seed matters
        p3, m3, _ = _ppo_run(lambda: cls(B, **cfg), 124, 2500)
        assert not np.array_equal(m1, m3)
        assert any(not np.array_equal(p1[k].numpy(), p3[k].numpy()) for k in p1)


# ----------------------------------------------------------------------------- Gymnasium
def test_gym_vector_env_api_autoreset_and_seeding():
    from gymnasium.vector import AutoresetMode, VectorEnv

    B = 5
    env = SlungGymVectorEnv(B, episode_seconds=seconds(5))    # 5 control steps
    assert isinstance(env, VectorEnv) and env.num_envs == B
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert env.single_observation_space.shape == (state_dim(N),)
    assert env.single_observation_space.dtype == np.float32
    assert env.single_action_space.shape == (4 * N,)
    assert env.single_action_space.dtype == np.float32
    assert env.observation_space.shape == (B, state_dim(N))
    assert env.action_space.shape == (B, 4 * N)
    o1, i1 = env.reset(seed=3)
    o2, _ = env.reset(seed=3)
    o3, _ = env.reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(o1, o3)
    assert o1.dtype == np.float32 and env.observation_space.contains(o1)
    assert set(INFO_KEYS) <= set(i1) and i1["_reason"].all()
    for b in range(B):
        np.testing.assert_array_equal(o1[b], _fresh_obs(env.config, 3 + b, field="global_state"))
    # the single-agent gym env starts alike
    ge = pytest.importorskip("slung_env.envs.gym_env")
    g = ge.SlungGymEnv(episode_seconds=seconds(5))
    g.reset(seed=3 + 2)
    env.reset(seed=3)
    env.action_space.seed(0)
    for t in range(12):
        a = env.action_space.sample()
        obs, rew, term, trunc, info = env.step(a)
        assert obs.shape == (B, state_dim(N)) and obs.dtype == np.float32
        assert rew.shape == (B,) and term.shape == trunc.shape == (B,) and term.dtype == bool
        assert set(INFO_KEYS) <= set(info)
        gobs, grew, gterm, gtrunc, ginfo = g.step(a[2])
        assert grew == rew[2] and gterm == term[2] and gtrunc == trunc[2]
        if gterm or gtrunc:
            assert info["_final_obs"][2]
            np.testing.assert_array_equal(info["final_obs"][2], gobs)
            assert info["final_info"]["reason"][2] == ginfo["reason"]
            assert info["final_info"]["_reason"][2]
            gobs, _ = g.reset()
        np.testing.assert_array_equal(obs[2], gobs)
        if t == 4:      # the time limit: every system that survived is truncated and reset
            assert (term | trunc).all() and info["_final_obs"].all()
            assert set(info["final_info"]["reason"][trunc]) <= {"time_limit"}
            for b in range(B):
                np.testing.assert_array_equal(
                    obs[b], _fresh_obs(env.config, 3 + b, resets=2, field="global_state"))
    with pytest.raises(ValueError):
        env.step(np.zeros((B, 4 * N + 1)))
    env.close()


def test_gym_vector_env_next_step_and_wrappers():
    from gymnasium.vector import AutoresetMode
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    B = 3
    same = SlungGymVectorEnv(B, episode_seconds=seconds(3))
    nxt = SlungGymVectorEnv(B, episode_seconds=seconds(3), autoreset_mode="NextStep")
    assert nxt.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    so, _ = same.reset(seed=8)
    no, _ = nxt.reset(seed=8)
    z = np.zeros((B, 4 * N), np.float32)
    for _ in range(3):
        so, sr, _, str_, si = same.step(z)
        no, nr, nt, ntr, _ = nxt.step(z)
    assert ntr.all() and str_.all()
    np.testing.assert_array_equal(no, si["final_obs"])        # NEXT_STEP: terminal obs now
    np.testing.assert_array_equal(nr, sr)
    no, nr, nt, ntr, _ = nxt.step(z)                           # ... the reset one step later
    np.testing.assert_array_equal(no, so)
    assert (nr == 0).all() and not nt.any() and not ntr.any()
    # Gymnasium's wrappers: statistics on SAME_STEP, observation normalisation on NEXT_STEP
    w = RecordEpisodeStatistics(SlungGymVectorEnv(B, episode_seconds=seconds(3)))
    w.reset(seed=0)
    for _ in range(3):
        *_, info = w.step(z)
    assert info["_episode"].all() and (info["episode"]["l"] == 3).all()
    w2 = NormalizeObservation(SlungGymVectorEnv(B, autoreset_mode=AutoresetMode.NEXT_STEP))
    w2.reset(seed=0)
    assert w2.step(z)[0].shape == (B, state_dim(N))
    with pytest.raises(ValueError):
        SlungGymVectorEnv(2, autoreset_mode="sometimes")


def test_make_vec_vector_entry_point():
    import gymnasium as gym

    env_id = "SlungPayloadVectorTest-v0"
    if env_id not in gym.registry:
        gym.register(id=env_id, entry_point="slung_env.envs.gym_env:SlungGymEnv",
                     vector_entry_point="slung_env.envs.vector:SlungGymVectorEnv")
    env = gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point",
                       episode_seconds=2.0)
    assert isinstance(env.unwrapped, SlungGymVectorEnv) and env.num_envs == 4
    assert env.unwrapped.config.max_steps == 50
    o, _ = env.reset(seed=1)
    assert o.shape == (4, state_dim(N))
    env.close()


def test_make_vec_registered_id():
    """``gymnasium.make_vec("SlungPayload-v0", ...)`` (registered on ``import slung_env``
    with ``vector_entry_point``) gives the batched ``SlungGymVectorEnv``."""
    import gymnasium as gym

    import slung_env  # noqa: F401  (registers)

    assert gym.spec("SlungPayload-v0").vector_entry_point == "slung_env.envs.vector:SlungGymVectorEnv"
    env = gym.make_vec("SlungPayload-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(env.unwrapped, SlungGymVectorEnv) and env.num_envs == 3
    o, _ = env.reset(seed=0)
    assert o.shape == (3, state_dim(N))
    a = env.action_space.sample()
    assert env.step(a)[0].shape == (3, state_dim(N))
    env.close()


def test_pickled_copies_behave_alike():
    """Copies (pickle / deepcopy, as process-based vectorisers make) step identically: the
    adapters keep no cached array views that a copy would detach."""
    import copy
    import pickle

    task = HoverTask(EnvConfig(), 2)
    twin = pickle.loads(pickle.dumps(task))
    for t in (task, twin):
        t.reset(seeds=[1, 2])
        t.step(np.full((2, N, 4), 0.3))
    assert np.array_equal(task.obs, twin.obs) and np.array_equal(task.reward, twin.reward)
    from slung_env.envs.parallel_env import parallel_env

    pe = parallel_env(n=N)
    pe_twin = pickle.loads(pickle.dumps(pe))
    steps = []
    for e in (pe, pe_twin):
        e.reset(seed=3)
        steps.append(e.step({a: np.full(4, 0.3, np.float32) for a in e.possible_agents}))
    for agent in pe.possible_agents:
        assert np.array_equal(steps[0][0][agent], steps[1][0][agent])
        assert steps[0][1][agent] == steps[1][1][agent]
    for make in (lambda: SlungVecEnv(3, **SHORT), lambda: SB3SharedVecEnv(3, **SHORT),
                 lambda: SlungGymVectorEnv(3, **SHORT)):
        env = make()
        twins = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
        outs = []
        for e in (env, *twins):
            if isinstance(e, SB3SharedVecEnv):
                e.seed(4)
                first = e.reset()
            else:
                first = e.reset(seed=4)[0]
            shape = {SlungVecEnv: (3, N, 4), SlungGymVectorEnv: (3, 4 * N),
                     SB3SharedVecEnv: (3 * N, 4)}[type(e)]
            a = np.full(shape, 0.3, np.float32)
            for _ in range(3):
                res = e.step(a)
            outs.append((first, res[0], res[1]))
        for o in outs[1:]:
            for x, y in zip(outs[0], o):
                np.testing.assert_array_equal(x, y)


def test_sb3_info_dicts_are_empty_and_distinct_even_after_a_caller_fills_one():
    """The adapter reuses its empty info dicts from step to step: one that a caller wrote
    into comes back empty, and no two sub-envs share a dict."""
    env = SB3SharedVecEnv(2, n=3)
    env.reset()
    a = np.zeros((env.num_envs, *env.action_space.shape), np.float32)
    _, _, dones, infos = env.step(a)
    assert not dones.any() and infos == [{}] * env.num_envs
    assert len({id(d) for d in infos}) == env.num_envs
    infos[1]["mine"] = 1
    _, _, _, infos2 = env.step(a)
    assert infos2 == [{}] * env.num_envs and infos2 is not infos
    assert len({id(d) for d in infos2}) == env.num_envs
