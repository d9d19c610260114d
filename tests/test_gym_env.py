"""The single-agent (centralised) Gymnasium env ``SlungGymEnv`` / ``SlungPayload-v0``:
Gymnasium's and SB3's checkers, registration, spaces, actions, reset, the hover baseline,
termination/truncation, and agreement with the PettingZoo env (the same task)."""

from __future__ import annotations

import gc
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from agents.constant_thrust import ConstantThrustPolicy
from slung_env.physics.dynamics import hover_state
from slung_env.envs.gym_env import ENV_ID, SlungGymEnv, register_envs
from slung_env.envs.parallel_env import parallel_env
from slung_env.fields import global_state_dim as state_dim
from slung_env.tasks.hover import HoverTask
from .examples import examples

from .timing import seconds

ROOT = Path(__file__).resolve().parents[1]
#: Warnings the checkers may give: the spec's unbounded observation Box.
ALLOWED = ("observation space minimum value is -infinity",
           "observation space maximum value is infinity")


def checked(fn, *args, allowed=ALLOWED, **kwargs):
    gc.collect()        # earlier tests' garbage warns when collected: not inside the checker
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    bad = [str(w.message) for w in rec if not any(a in str(w.message) for a in allowed)]
    assert not bad, bad


# ============================================================================ checkers
def test_gymnasium_check_env_via_make():
    """Through the registry (so check_env also makes it in each render mode and closes it
    twice)."""
    register_envs()
    e = gymnasium.make(ENV_ID, n=3)
    checked(check_env, e.unwrapped)


def test_gymnasium_check_env_rgb_array_physical():
    # physical units are an asymmetric Box: the checker's advice to normalize is expected
    e = SlungGymEnv(render_mode="rgb_array", n=2, action_mode="physical")
    checked(check_env, e, allowed=ALLOWED + ("not having a spec", "symmetric and normalized"))


def test_sb3_check_env():
    checked(sb3_check_env, SlungGymEnv(n=3))


def test_registration():
    register_envs()
    register_envs()  # idempotent
    spec = gymnasium.spec(ENV_ID)
    assert spec.entry_point == "slung_env.envs.gym_env:SlungGymEnv"
    assert spec.vector_entry_point == "slung_env.envs.vector:SlungGymVectorEnv"
    assert spec.max_episode_steps is None
    e = gymnasium.make(ENV_ID, n=4, episode_seconds=seconds(5))
    assert isinstance(e.unwrapped, SlungGymEnv) and e.unwrapped.config.n == 4
    names = []
    w = e
    while w is not w.unwrapped:
        names.append(type(w).__name__)
        w = w.env
    assert "TimeLimit" not in names  # the task's time limit only
    e.reset(options={"perturb": False})
    for k in range(5):
        *_, term, trunc, info = e.step(np.zeros(16, dtype=np.float32))
    assert trunc and not term and info["reason"] == "time_limit"


def test_make_after_import_slung_env():
    """``gymnasium.make("SlungPayload-v0", n=3)`` after a plain ``import slung_env``."""
    code = ("import gymnasium, slung_env\n"
            "import sys\n"
            "print('registered' if 'SlungPayload-v0' in gymnasium.registry else 'missing')\n"
            "e = gymnasium.make('SlungPayload-v0', n=3)\n"
            "print(e.observation_space.shape, e.action_space.shape)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["registered", f"({state_dim(3)},) (12,)"]


# ============================================================================ spaces / actions
@pytest.mark.parametrize("n", [1, 3])
def test_spaces(n):
    e = SlungGymEnv(n=n)
    assert e.observation_space.shape == (state_dim(n),)
    assert e.observation_space.dtype == np.float32
    assert e.action_space.shape == (4 * n,) and e.action_space.dtype == np.float32
    np.testing.assert_array_equal(e.action_space.low, -1.0)
    np.testing.assert_array_equal(e.action_space.high, 1.0)
    p = SlungGymEnv(n=n, action_mode="physical")
    cfg = p.config
    one = np.array([0.0, *-cfg.moment_limits])
    np.testing.assert_allclose(p.action_space.low, np.tile(one, n), rtol=1e-6)
    np.testing.assert_allclose(p.action_space.high,
                               np.tile([cfg.thrust_limit, *cfg.moment_limits], n), rtol=1e-6)
    assert e.metadata["render_fps"] == 25 and set(e.metadata["render_modes"]) == {
        "human", "rgb_array"}


def test_action_errors_and_clipping():
    e = SlungGymEnv(n=2)
    e.reset(seed=0)
    for bad in (np.zeros(7), np.zeros((2, 4)), 0.0):
        with pytest.raises(ValueError, match=r"shape \(8,\)"):
            e.step(bad)
    with pytest.raises(ValueError, match="finite"):
        e.step(np.r_[np.zeros(7), np.nan])
    with pytest.raises(ValueError, match="dtype"):
        e.step(np.array(["x"] * 8))
    assert e.task.t[0] == 0
    f = SlungGymEnv(n=2)
    f.reset(seed=0)
    o1, r1, *_ = e.step(np.full(8, 1e9))
    o2, r2, *_ = f.step(np.ones(8, dtype=np.float32))
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2


def test_step_before_reset_and_after_end():
    e = SlungGymEnv(n=2, episode_seconds=seconds(2))
    with pytest.raises(RuntimeError, match="reset"):
        e.step(np.zeros(8))
    e.reset(options={"perturb": False})
    e.step(np.zeros(8))
    *_, trunc, _ = e.step(np.zeros(8))
    assert trunc
    with pytest.raises(RuntimeError, match="reset"):
        e.step(np.zeros(8))


def test_reset_options():
    e = SlungGymEnv(n=3)
    cfg = e.config
    obs, info = e.reset(options={"perturb": False})
    np.testing.assert_array_equal(e.task.S[0], hover_state(cfg.system_params, cfg.target).data)
    assert info["reason"] == "" and obs in e.observation_space
    s = hover_state(cfg.system_params, (0.2, 0.0, -0.1))
    obs, _ = e.reset(options={"state": s})
    np.testing.assert_array_equal(e.task.S[0], s.data)
    with pytest.raises(ValueError, match="unknown reset option"):
        e.reset(options={"perturbed": False})
    with pytest.raises(ValueError, match="perturb"):
        e.reset(options={"perturb": 0})


def test_seeds_match_parallel_env_and_task():
    """One random stream: SlungGymEnv.reset(seed=s) == parallel_env().reset(seed=s) ==
    HoverTask.reset(seeds=[s]), also for the unseeded resets that follow."""
    g, p = SlungGymEnv(n=3), parallel_env(n=3)
    t = HoverTask(g.config, 1)
    og, _ = g.reset(seed=123)
    p.reset(seed=123)
    t.reset(seeds=[123])
    np.testing.assert_array_equal(og, p.state())
    np.testing.assert_array_equal(og, t.global_state[0])
    og2, _ = g.reset()
    p.reset()
    t.reset()
    np.testing.assert_array_equal(og2, p.state())
    np.testing.assert_array_equal(og2, t.global_state[0])
    assert not np.array_equal(og, og2)


# ============================================================================ infos
def test_info_content_and_copies():
    e = SlungGymEnv(n=3)
    obs0, _ = e.reset(seed=4)
    obs, r, term, trunc, info = e.step(np.full(12, 0.1, dtype=np.float32))
    t = e.task
    assert set(info) == {"reason", "tensions", "thrusts", "moments", "quad_positions",
                         "reward_terms",
                         "payload_position"}
    np.testing.assert_array_equal(info["tensions"], t.tensions[0])
    np.testing.assert_array_equal(info["thrusts"], t.inputs[0, :, 0])
    np.testing.assert_array_equal(info["moments"], t.inputs[0, :, 1:])
    np.testing.assert_array_equal(info["quad_positions"], t.quad_pos[0])
    np.testing.assert_array_equal(info["payload_position"], t.S[0, 0:3])
    assert isinstance(r, float) and type(term) is bool and type(trunc) is bool
    assert not np.shares_memory(obs, t.global_state)
    assert not np.shares_memory(obs0, obs)


# ============================================================================ baseline
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_constant_thrust_hover_earns_max_reward(n):
    e = SlungGymEnv(n=n)
    policy = ConstantThrustPolicy()
    e.reset(seed=0, options={"perturb": False})
    policy.reset(e.task)
    steps = 0
    while True:
        obs, r, term, trunc, info = e.step(policy.act_gym(e))
        steps += 1
        assert r == 1.0, steps
        assert not term
        if trunc:
            break
    assert steps == e.config.max_steps
    assert info["reason"] == "time_limit"
    assert np.all(np.isfinite(obs))


def test_physical_hover_through_make_wrappers():
    """Physical mode through gymnasium.make's wrappers: the exact hover thrusts (float64),
    given by hand or by ``Policy.act_gym``, keep the reward at exactly 1.0 (a float32 cast
    would round the thrusts by ~1e-6 N and lose that)."""
    register_envs()
    e = gymnasium.make(ENV_ID, n=2, action_mode="physical", episode_seconds=1.0)
    f = e.unwrapped.config.hover_thrusts
    exact = np.array([f[0], 0, 0, 0, f[1], 0, 0, 0], dtype=np.float64)
    policy = ConstantThrustPolicy()
    for act, tol in ((lambda: exact, 0.0), (lambda: policy.act_gym(e), 0.0)):
        e.reset(seed=0, options={"perturb": False})
        rewards = []
        while True:
            _, r, term, trunc, info = e.step(act())
            rewards.append(r)
            if term or trunc:
                break
        assert len(rewards) == e.unwrapped.config.max_steps == 25 and info["reason"] == "time_limit"
        assert min(rewards) >= 1.0 - tol


# ============================================================================ terminations
def test_termination_and_last_finite_observation():
    # the non-finite blow-up of the parallel-env test, in the centralised env
    e = SlungGymEnv(n=2, action_mode="physical", quad_inertia=(1e-10, 1e-10, 1e-10),
                    max_moment=(1e300, 1e300, 1e300))
    f = e.config.hover_thrusts
    obs0, _ = e.reset(options={"perturb": False})
    obs, r, term, trunc, info = e.step(np.array([f[0], 1e300, 0, 0, f[1], 0, 0, 0]))
    assert term and not trunc and info["reason"] == "non_finite"
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(info["payload_position"]))
    # the payload block of the state is the last finite one
    np.testing.assert_array_equal(obs[:18], obs0[:18])


def test_termination_position_error():
    e = SlungGymEnv(n=3)
    s = hover_state(e.config.system_params, (0.0, 0.0, -(e.config.max_position_error + 0.1)))
    e.reset(options={"state": s})
    obs, r, term, trunc, info = e.step(np.zeros(12))
    assert term and not trunc and info["reason"] == "position_error"


# ============================================================================ agreement
@settings(max_examples=examples(20), deadline=None)
@given(n=st.integers(1, 6), seed=st.integers(0, 10**6),
       actions=st.lists(st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4), min_size=1,
                        max_size=25))
def test_gym_env_equals_parallel_env(n, seed, actions):
    """Same seed and actions: the centralised env's observation is the parallel env's
    global state, bit for bit; rewards and ends agree."""
    g, p = SlungGymEnv(n=n), parallel_env(n=n)
    og, _ = g.reset(seed=seed)
    p.reset(seed=seed)
    np.testing.assert_array_equal(og, p.state())
    for a in actions:
        A = np.stack([np.roll(a, i) for i in range(n)])
        og, rg, tg, trg, ig = g.step(A.ravel())
        _, rp, tp, trp, ip = p.step({agent: A[i] for i, agent in enumerate(p.possible_agents)})
        np.testing.assert_array_equal(og, p.state())
        assert rg == rp["quad_0"] and tg == tp["quad_0"] and trg == trp["quad_0"]
        assert ig["reason"] == ip["quad_0"]["reason"]
        if tg or trg:
            break
