"""Every registered task through every checker: PettingZoo parallel/AEC API and seed tests,
Gymnasium and SB3 ``check_env``, the vector envs, seeded determinism, NaN fuzzing, bad
input and the reward terms. A new task gets all of these by being registered.

``hover_random_target`` (``tests/tasks/random_target.py``, registered in
``tests/conftest.py``) is the plug-in proof: one file plus one registration line."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from agents import GeometricController
from slung_env.actions import action_map_names
from slung_env import EnvConfig, task_names
from slung_env.evaluation import evaluate
from slung_env.envs.gym_env import ENV_ID
from slung_env.envs.parallel_env import env, parallel_env
from slung_env.tasks import make_task, register_task, task_class
from slung_env.tasks.base import Task
from slung_env.envs.vector import SB3SharedVecEnv, SlungGymVectorEnv, SlungVecEnv
from slung_env.registry import _REGISTRY
from .examples import examples

from .test_gym_env import ALLOWED, checked
from .test_parallel_env import run_checked

TASKS = task_names()


def test_registry_lists_the_tasks():
    assert "hover" in TASKS and "hover_random_target" in TASKS
    for name in TASKS:
        cls = task_class(name)
        assert issubclass(cls, Task) and cls.name == name
        cfg = cls.default_config()
        assert isinstance(cfg, EnvConfig) and cfg.task == name


def test_bad_task_names_are_refused():
    with pytest.raises(ValueError, match="EnvConfig.task"):
        parallel_env(task="no_such_task")
    with pytest.raises(ValueError, match="task name"):
        register_task("not an identifier", Task)
    with pytest.raises(ValueError, match="Task subclass"):
        register_task("not_a_task", dict)
    register_task("late_dict", "collections:OrderedDict")      # checked when first looked up
    try:
        with pytest.raises(ValueError, match="Task subclass"):
            task_class("late_dict")
        with pytest.raises(ValueError, match="Task subclass"):
            EnvConfig(task="late_dict")
    finally:
        _REGISTRY.pop("late_dict")


def test_bad_action_maps_are_refused_like_tasks():
    """``register_action_map`` type-checks as ``register_task`` does: an identifier name, an
    ``ActionMap`` subclass or a ``"module:Class"`` string (checked when first used)."""
    from slung_env.actions import _REGISTRY, action_map_class, register_action_map

    with pytest.raises(ValueError, match="identifier"):
        register_action_map("not an identifier", "x:Y")
    with pytest.raises(ValueError, match="ActionMap subclass"):
        register_action_map("not_a_map", dict)
    with pytest.raises(ValueError, match="'module:Class'"):
        register_action_map("no_class", "slung_env.actions.normalized")
    register_action_map("late_dict", "collections:OrderedDict")
    try:
        with pytest.raises(ValueError, match="ActionMap subclass"):
            action_map_class("late_dict")
    finally:
        _REGISTRY.pop("late_dict")


@pytest.mark.parametrize("task", TASKS)
def test_pettingzoo_api_and_seed_tests(task):
    run_checked(parallel_api_test, parallel_env(task=task, n=3), num_cycles=200)
    run_checked(parallel_seed_test, lambda: parallel_env(task=task, n=3), num_cycles=30)
    run_checked(api_test, env(task=task, n=2), num_cycles=100)
    run_checked(seed_test, lambda: env(task=task, n=2), num_cycles=30)


@pytest.mark.parametrize("task", TASKS)
def test_gymnasium_and_sb3_check_env(task):
    e = gymnasium.make(ENV_ID, task=task, n=3)
    assert e.unwrapped.task.name == task
    checked(check_env, e.unwrapped)
    checked(sb3_check_env, gymnasium.make(ENV_ID, task=task, n=2).unwrapped)


@pytest.mark.parametrize("mode", action_map_names())
def test_every_action_abstraction_passes_the_api_checkers(mode):
    """The PettingZoo parallel and seed tests and Gymnasium's check_env in every registered
    ``action_mode`` (the abstractions with onboard loops run the realism pipeline)."""
    run_checked(parallel_api_test, parallel_env(n=3, action_mode=mode), num_cycles=100)
    run_checked(parallel_seed_test, lambda: parallel_env(n=3, action_mode=mode), num_cycles=20)
    # ``physical`` is in N and N m by design: the checker's advice for [-1, 1] boxes is moot
    allowed = ALLOWED + (("symmetric and normalized space",) if mode == "physical" else ())
    checked(check_env, gymnasium.make(ENV_ID, n=2, action_mode=mode).unwrapped, allowed=allowed)


@pytest.mark.parametrize("task", TASKS)
def test_vector_envs_build_and_step(task):
    for venv in (SlungVecEnv(4, task=task, n=3), SlungGymVectorEnv(4, task=task, n=3)):
        assert venv.task.name == task
        obs, info = venv.reset(seed=3)
        assert np.isfinite(obs).all()
        for _ in range(5):
            obs, r, term, trunc, info = venv.step(np.zeros(venv.action_space.shape
                                                           if hasattr(venv, "action_space")
                                                           and isinstance(venv, SlungGymVectorEnv)
                                                           else (4, 3, 4)))
            assert np.isfinite(obs).all() and ((0 < r) & (r <= 1)).all()
    sb3 = SB3SharedVecEnv(2, task=task, n=3)
    sb3.seed(0)
    assert sb3.reset().shape == (6, sb3.task.obs_dim)


@pytest.mark.parametrize("task", TASKS)
def test_seeded_determinism_and_streams(task):
    """Same seed: bit-identical episodes; a vector env's system b = a ParallelEnv seeded s + b."""
    def run(e, seed):
        obs, _ = e.reset(seed=seed)
        rng = np.random.default_rng(7)
        out = [np.concatenate(list(obs.values()))]
        for _ in range(30):
            acts = {a: rng.uniform(-1, 1, 4) for a in e.agents}
            obs, rew, term, trunc, _ = e.step(acts)
            out.append(np.concatenate(list(obs.values())))
            if not e.agents:
                break
        return np.array(out), e.task.target[0].copy()
    a, ta = run(parallel_env(task=task, n=3), 11)
    b, tb = run(parallel_env(task=task, n=3), 11)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ta, tb)
    v = SlungVecEnv(3, task=task, n=3)
    obs, _ = v.reset(seed=20)
    for k in range(3):
        p, _ = parallel_env(task=task, n=3).reset(seed=20 + k)
        np.testing.assert_array_equal(obs[k], np.stack(list(p.values())))
        np.testing.assert_array_equal(v.task.target[k], make_target(task, 20 + k))


def make_target(task, seed):
    t = make_task(task=task, n=3)
    t.reset(seeds=[seed])
    return t.target[0]


_component = st.one_of(st.floats(-2.0, 2.0), st.floats(-1e6, 1e6),
                       st.sampled_from([-1e300, 1e300, 0.0, 1.0, -1.0]))


@pytest.mark.parametrize("task", TASKS)
@settings(max_examples=examples(15), deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 4),
       actions=st.lists(st.lists(_component, min_size=4, max_size=4), min_size=1, max_size=30))
def test_fuzz_never_nan(task, seed, n, actions):
    e = parallel_env(task=task, n=n)
    obs, _ = e.reset(seed=seed)
    for a in actions:
        if not e.agents:
            obs, _ = e.reset()
        obs, rew, term, trunc, infos = e.step({g: np.roll(np.asarray(a), i)
                                               for i, g in enumerate(e.agents)})
        assert all(np.isfinite(o).all() for o in obs.values()) and np.isfinite(e.state()).all()
        assert 0.0 <= rew[e.possible_agents[0]] <= 1.0
        assert infos[e.possible_agents[0]]["reason"] in e.task.REASONS + ("time_limit",)


@pytest.mark.parametrize("task", TASKS)
def test_bad_input_raises_named_errors(task):
    with pytest.raises(ValueError, match="EnvConfig.payload_mass"):
        parallel_env(task=task, payload_mass=-1.0)
    with pytest.raises(ValueError, match="unknown EnvConfig field"):
        parallel_env(task=task, no_such_field=1)
    e = parallel_env(task=task, n=2)
    e.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        e.step({a: np.array([np.nan, 0, 0, 0]) for a in e.agents})
    with pytest.raises(ValueError, match="shape"):
        e.step({a: np.zeros(3) for a in e.agents})


def _reward_of(reward, terms: dict) -> float:
    """The hover family's reward from its named terms (``info["reward_terms"]``) and its
    ``RewardConfig``: ``(exp(-sum of the costs) + precision) / (1 + w_precision +
    w_precision_tilt)``."""
    cost = sum(v for k, v in terms.items() if k != "precision")
    return (math.exp(-cost) + terms["precision"]) / (1.0 + reward.w_precision
                                                     + reward.w_precision_tilt)


@pytest.mark.parametrize("task", TASKS)
def test_reward_terms_are_named_and_sum_to_the_cost(task):
    e = parallel_env(task=task, n=3)
    e.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(20):
        _, rew, _, _, infos = e.step({a: rng.uniform(-0.3, 0.3, 4) for a in e.agents})
        terms = infos["quad_0"]["reward_terms"]
        assert tuple(terms) == e.task.REWARD_TERMS and all(v >= 0 for v in terms.values())
        assert math.isclose(rew["quad_0"], _reward_of(e.task.config.reward, terms), rel_tol=1e-12)
        assert 0.0 < rew["quad_0"] <= 1.0


def _yawed_hover(task, psi_deg, quad=0):
    """The task's exact hover with quad ``quad`` turned by ``psi_deg`` about e3."""
    from slung_env.physics.dynamics import SlungState

    t = make_task(task=task, n=3)
    t.reset(seeds=[0], perturb=False)
    st = SlungState.from_array(t.S[0].copy())
    c, s = math.cos(math.radians(psi_deg)), math.sin(math.radians(psi_deg))
    st.R[quad] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ st.R[quad]
    return t, st


@pytest.mark.parametrize("psi", [0.0, 30.0, 90.0, 180.0])
def test_heading_cost_and_yaw_metric_follow_the_quads_yaw(psi):
    """The heading term is w_heading (1 - cos psi) / n for one quad yawed by psi at the
    exact hover (every other term 0, the bonus at its maximum), and the evaluation's yaw
    metric reads psi / n."""
    from slung_env.evaluation import quad_yaw_deviation_deg

    e = parallel_env(task="hover", n=3)
    _, st = _yawed_hover("hover", psi)
    e.reset(seed=0, options={"state": st})
    _, rew, _, _, infos = e.step({a: np.zeros(4) for a in e.agents})
    terms = infos["quad_0"]["reward_terms"]
    w = e.task.config.reward
    assert math.isclose(terms["heading"], w.w_heading * (1 - math.cos(math.radians(psi))) / 3,
                        rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(terms["precision"], w.w_precision + w.w_precision_tilt, rel_tol=1e-12)
    assert (rew["quad_0"] == 1.0) == (psi == 0.0) and 0.0 < rew["quad_0"] <= 1.0
    assert np.allclose(quad_yaw_deviation_deg(st.R[None], np.zeros(1)), psi / 3, atol=1e-9)
    # against a target heading psi, the yawed quad is on it and the other two psi away
    assert np.allclose(quad_yaw_deviation_deg(st.R[None], np.radians([psi])), 2 * psi / 3,
                       atol=1e-9)


def test_tilt_bonus_pays_inside_its_band_and_keeps_the_reward_bounded():
    """With ``w_precision_tilt`` on, the bonus at the exact hover is w_precision +
    w_precision_tilt (reward 1), and a payload tilted by precision_tilt_deg gets 1/e of
    the tilt half."""
    from slung_env.physics.dynamics import SlungState

    e = parallel_env(task="hover", n=3, w_precision_tilt=0.5)
    e.reset(seed=0, options={"perturb": False})
    _, rew, _, _, infos = e.step({a: np.zeros(4) for a in e.agents})
    w = e.task.config.reward
    assert math.isclose(infos["quad_0"]["reward_terms"]["precision"], 1.0, rel_tol=1e-6)
    assert 0.99 < rew["quad_0"] <= 1.0
    t = make_task(task="hover", n=3)
    t.reset(seeds=[0], perturb=False)
    st = SlungState.from_array(t.S[0].copy())
    th = math.radians(w.precision_tilt_deg)
    st.R0[...] = np.array([[1, 0, 0], [0, math.cos(th), -math.sin(th)], [0, math.sin(th), math.cos(th)]])
    e.reset(seed=0, options={"state": st})
    terms = e.task.reward_terms[0]
    assert math.isclose(terms[e.task.REWARD_TERMS.index("precision")],
                        w.w_precision + w.w_precision_tilt / math.e, rel_tol=1e-9)


def test_reward_config_rejects_bad_weights_by_name():
    with pytest.raises(ValueError, match="w_heading"):
        EnvConfig(w_heading=-1.0)
    with pytest.raises(ValueError, match="precision_sigma"):
        EnvConfig(precision_sigma=0.0)


# ---------------------------------------------------------------------------- the plug-in
def test_random_target_is_drawn_per_system_and_observed():
    t = make_task(task="hover_random_target", n=3, target_range=0.5, target=(0, 0, -1))
    t2 = make_task(task="hover_random_target", n=3, target_range=0.5, target=(0, 0, -1))
    t.reset(seeds=[1])
    t2.reset(seeds=[2])
    assert not np.array_equal(t.target[0], t2.target[0])
    for task in (t, t2):
        assert np.all(np.abs(task.target[0] - [0, 0, -1]) <= 0.5)
        # the observation's position error is relative to the system's own target
        x0 = task.state(0).x0
        np.testing.assert_allclose(task.obs[0, 0, 0:3], x0 - task.target[0], atol=1e-6)
    with pytest.raises(ValueError, match="EnvConfig.target_range"):
        make_task(task="hover_random_target", target_range=-1.0)
    with pytest.raises(ValueError, match="unknown EnvConfig field"):
        make_task(task="hover", target_range=0.5)      # a hover_random_target option only


def test_geometric_controller_follows_the_drawn_targets():
    cfg = EnvConfig.make(task="hover_random_target", n=3, target_range=0.4, episode_seconds=6.0)
    m = evaluate(GeometricController(cfg), cfg, episodes=8)
    assert m["task"] == "hover_random_target"
    assert m["success_rate"] == 1.0, m
