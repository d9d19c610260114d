"""The PettingZoo envs (``slung_env.envs.parallel_env``): API conformance, action checks, reset
options, infos, determinism, the hover baseline, every termination reason, fuzzing.

Conventions: e3 points DOWN; the hover configuration has the quads 1 m above their
attachment points (q_i = e3).
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test

from agents.constant_thrust import ConstantThrustPolicy
from slung_env.config import EnvConfig
from slung_env.physics.dynamics import cable_states, hover_state, hover_tensions, quad_positions
from slung_env.envs.parallel_env import SlungParallelEnv, env, parallel_env, raw_env
from slung_env.fields import global_state_dim as state_dim
from slung_env.fields import obs_dim
from slung_env.tasks.hover import REASONS, HoverTask
from .examples import examples

from .timing import seconds

ROOT = Path(__file__).resolve().parents[1]
UNKNOWN_OPTION = pytest.warns(UserWarning, match="unknown reset option")
#: The only warnings PettingZoo's checkers may raise: the made-up reset option they pass,
#: and the unbounded observation Box (the spec: Box(-inf, inf)).
ALLOWED = ("unknown reset option", "observation space value is -infinity",
           "observation space value is infinity")


def run_checked(fn, *args, **kwargs):
    """Run a PettingZoo checker; fail on any warning but the allowed ones."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    bad = [str(w.message) for w in rec if not any(a in str(w.message) for a in ALLOWED)]
    assert not bad, bad
    return [str(w.message) for w in rec]


def rot_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(a), -math.sin(a)],
                     [0.0, math.sin(a), math.cos(a)]])


def zero_actions(e) -> dict:
    return {a: np.zeros(4, dtype=np.float32) for a in e.agents}


def finite_obs(obs: dict) -> bool:
    return all(np.all(np.isfinite(o)) for o in obs.values())


# ============================================================================ API tests
def test_parallel_api_test():
    # PettingZoo resets with options={"options": 1}: an unknown key, ignored with a warning.
    e = parallel_env(n=3)
    msgs = run_checked(parallel_api_test, e, num_cycles=300)
    assert any("unknown reset option" in m for m in msgs)
    assert e.task.t[0] > 0


def test_parallel_seed_test():
    # NB: pettingzoo 1.27's check_environment_deterministic_parallel stops after the first
    # step (``any(terminations1)`` is True for any non-empty dict); the multi-step and
    # cross-process determinism checks are below.
    run_checked(parallel_seed_test, lambda: parallel_env(n=3), num_cycles=50)


def test_aec_api_test():
    e = env(n=2)
    msgs = run_checked(api_test, e, num_cycles=200)
    assert any("unknown reset option" in m for m in msgs)


def test_aec_seed_test():
    run_checked(seed_test, lambda: env(n=2), num_cycles=50)


def test_module_conventions():
    p = parallel_env(n=2)
    assert isinstance(p, SlungParallelEnv)
    assert p.metadata["name"] == "slung_payload_v0"
    assert p.metadata["is_parallelizable"] is True
    assert set(p.metadata["render_modes"]) == {"human", "rgb_array"}
    assert p.metadata["render_fps"] == 25 == SlungParallelEnv.metadata["render_fps"]
    assert parallel_env(n=2, control_hz=50, substeps=4,
                        episode_seconds=2.0).metadata["render_fps"] == 50
    r = raw_env(n=2)
    assert r.unwrapped.__class__ is SlungParallelEnv
    a = env(n=2)
    a.reset(seed=3)
    assert a.agents == ["quad_0", "quad_1"]
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="video")


def test_module_is_callable():
    """``slung_env.envs.parallel_env(**config)`` whether the name resolves to the module or to
    the function (lazy package exports)."""
    import slung_env.envs.parallel_env as mod

    e = mod(n=2, episode_seconds=1.0)
    assert isinstance(e, SlungParallelEnv) and e.config.n == 2
    assert mod.parallel_env is parallel_env and mod.env is env and mod.raw_env is raw_env


def test_aec_env_matches_parallel_env():
    """The AEC env steps the physics once all agents have acted, with the same result."""
    p, a = parallel_env(n=3), env(n=3)
    p.reset(seed=5)
    a.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(5):
        acts = {g: rng.uniform(-3, 3, 4).astype(np.float32) for g in p.agents}
        obs, rew, *_ = p.step(acts)
        for g in a.agents:
            a.step(acts[g])
        for g in p.possible_agents:
            np.testing.assert_array_equal(a.observe(g), obs[g])
            assert a.rewards[g] == rew[g]


# ============================================================================ spaces
@pytest.mark.parametrize("n", [1, 3, 6])
def test_spaces(n):
    e = parallel_env(n=n)
    assert e.possible_agents == [f"quad_{i}" for i in range(n)]
    for a in e.possible_agents:
        assert e.observation_space(a) is e.observation_space(a)
        assert e.action_space(a) is e.action_space(a)
        assert e.observation_space(a).shape == (obs_dim(n),)
        assert e.observation_space(a).dtype == np.float32
        assert e.action_space(a) == e.action_space(e.possible_agents[0])
        np.testing.assert_array_equal(e.action_space(a).low, -1.0)
        np.testing.assert_array_equal(e.action_space(a).high, 1.0)
    assert e.state_space.shape == (state_dim(n),)
    obs, infos = e.reset(seed=0)
    for a in e.agents:
        assert obs[a] in e.observation_space(a)
    s = e.state()
    assert s in e.state_space
    np.testing.assert_array_equal(s, e.task.global_state[0])
    assert not np.shares_memory(s, e.task.global_state)


def test_physical_action_space():
    e = parallel_env(n=3, action_mode="physical")
    cfg = e.config
    sp = e.action_space("quad_1")
    np.testing.assert_allclose(sp.low, [0.0, *-cfg.moment_limits], rtol=1e-6)
    np.testing.assert_allclose(sp.high, [cfg.thrust_limit, *cfg.moment_limits], rtol=1e-6)
    # the exact hover thrusts (float64, N) keep the exact hover for the whole episode
    e.reset(options={"perturb": False})
    acts = {a: np.array([cfg.hover_thrusts[i], 0.0, 0.0, 0.0])
            for i, a in enumerate(e.possible_agents)}
    while e.agents:
        o, r, term, trunc, infos = e.step(acts)
        assert r["quad_0"] == 1.0
    assert infos["quad_0"]["reason"] == "time_limit"


# ============================================================================ actions
def test_action_dict_errors():
    e = parallel_env(n=3)
    e.reset(seed=0)
    good = zero_actions(e)
    with pytest.raises(ValueError, match=r"missing agent\(s\) \['quad_2'\]"):
        e.step({k: v for k, v in good.items() if k != "quad_2"})
    with pytest.raises(ValueError, match=r"unknown agent\(s\) \['quad_9'\]"):
        e.step({**good, "quad_9": np.zeros(4)})
    for bad in (np.zeros(3), np.zeros((1, 4)), 0.0, np.zeros(5)):
        with pytest.raises(ValueError, match=r"action of quad_1 must be .*shape \(4,\)"):
            e.step({**good, "quad_1": bad})
    with pytest.raises(ValueError, match="quad_0"):
        e.step({**good, "quad_0": np.array(["a", "b", "c", "d"])})
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match="finite"):
            e.step({**good, "quad_0": np.array([0.0, bad, 0.0, 0.0])})
    with pytest.raises(ValueError, match="dict"):
        e.step(np.zeros((3, 4)))
    # none of the rejected calls stepped the env
    assert e.task.t[0] == 0
    e.step({k: list(v) for k, v in good.items()})  # sequences are fine
    assert e.task.t[0] == 1


def test_one_agent_actions():
    """With one agent its action alone is read (the same checks as for a team), and a
    pickled copy steps alike."""
    import pickle

    e = parallel_env(n=1)
    e.reset(seed=0)
    for bad in (np.zeros((1, 4)), np.zeros(3), 0.0):
        with pytest.raises(ValueError, match=r"action of quad_0 must be .*shape \(4,\)"):
            e.step({"quad_0": bad})
    assert e.task.t[0] == 0
    twin = pickle.loads(pickle.dumps(e))
    a = np.array([0.2, -0.1, 0.05, 0.3], np.float32)
    outs = [x.step({"quad_0": act}) for x, act in ((e, a), (twin, a.tolist()))]
    np.testing.assert_array_equal(e.task.last_action[0, 0], a.astype(np.float64))
    np.testing.assert_array_equal(outs[0][0]["quad_0"], outs[1][0]["quad_0"])
    assert outs[0][1] == outs[1][1] and outs[0][4]["quad_0"]["thrust"] > 0.0


def test_returned_dicts_are_fresh():
    """Every step returns new dicts: a caller's edits of one step's terminations,
    truncations, rewards or infos do not reach the next step's."""
    e = parallel_env(n=3)
    e.reset(seed=0)
    first = e.step(zero_actions(e))
    for d in first[1:]:
        d["quad_0"] = "edited"
    first[4]["quad_1"]["reason"] = "edited"
    second = e.step(zero_actions(e))
    for d, old in zip(second[1:], first[1:]):
        assert d is not old and d["quad_0"] != "edited"
    assert second[2] == second[3] == dict.fromkeys(e.possible_agents, False)
    assert second[4]["quad_1"]["reason"] == ""


def test_out_of_range_actions_are_clipped():
    e1, e2 = parallel_env(n=3), parallel_env(n=3)
    e1.reset(seed=1)
    e2.reset(seed=1)
    big = {a: np.array([7.0, -1e30, 3.0, 1e300]) for a in e1.agents}
    clipped = {a: np.array([1.0, -1.0, 1.0, 1.0]) for a in e1.agents}
    o1, r1, *_ = e1.step(big)
    o2, r2, *_ = e2.step(clipped)
    for a in e1.possible_agents:
        np.testing.assert_array_equal(o1[a], o2[a])
        np.testing.assert_array_equal(o1[a][39:43], [1.0, -1.0, 1.0, 1.0])  # own last action
    assert r1 == r2


def test_step_after_end_and_before_reset():
    e = parallel_env(n=2, episode_seconds=seconds(3))
    with pytest.raises(RuntimeError, match="reset"):
        e.step({})
    e.reset(options={"perturb": False})
    for _ in range(3):
        assert e.agents == e.possible_agents
        *_, trunc, info = e.step(zero_actions(e))
    assert all(trunc.values()) and e.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        e.step({a: np.zeros(4) for a in e.possible_agents})
    e.reset()
    assert e.agents == e.possible_agents


# ============================================================================ reset
def test_reset_options():
    e = parallel_env(n=3)
    cfg = e.config
    # exact hover
    obs, infos = e.reset(options={"perturb": False})
    np.testing.assert_array_equal(e.task.S[0], hover_state(cfg.system_params, cfg.target).data)
    assert set(infos) == set(e.possible_agents) and infos["quad_0"]["reason"] == ""
    # exact state
    s = hover_state(cfg.system_params, (0.1, -0.2, 0.3))
    s.R0[...] = rot_x(10.0)
    e.reset(options={"state": s})
    np.testing.assert_array_equal(e.task.S[0], s.data)
    t = HoverTask(cfg, 1)
    t.reset(state=s)
    np.testing.assert_array_equal(e.task.obs, t.obs)
    # seeded: reproducible and equal to HoverTask.reset(seeds=[seed])
    o1, _ = e.reset(seed=42)
    o2, _ = e.reset(seed=42)
    t.reset(seeds=[42])
    for i, a in enumerate(e.possible_agents):
        np.testing.assert_array_equal(o1[a], o2[a])
        np.testing.assert_array_equal(o1[a], t.obs[0, i])
    o3, _ = e.reset(seed=43)
    assert not np.array_equal(o3["quad_0"], o1["quad_0"])
    # a reset without a seed continues the stream
    o4, _ = e.reset()
    assert not np.array_equal(o4["quad_0"], o3["quad_0"])
    # errors
    with pytest.raises(ValueError, match="perturb"):
        e.reset(options={"perturb": "no"})
    with pytest.raises(ValueError, match="SlungState"):
        e.reset(options={"state": hover_state(EnvConfig.make(n=2).system_params)})
    with pytest.raises(ValueError, match="options"):
        e.reset(options=[1])
    with UNKNOWN_OPTION:
        e.reset(options={"perturbed": False})


def test_returned_data_are_copies():
    e = parallel_env(n=3)
    obs, infos = e.reset(seed=0)
    # the adapter reads the task's buffers through views: they must stay the live buffers
    row, t = e._row, e.task
    for view, buf in ((row.obs, t.obs), (row.state, t.global_state), (row.tensions, t.tensions),
                      (row.inputs, t.inputs), (row.quad_pos, t.quad_pos), (row.x0, t.S)):
        assert np.shares_memory(view, buf)
    snapshot = {a: o.copy() for a, o in obs.items()}
    obs2, _, _, _, infos2 = e.step(zero_actions(e))
    for a in e.possible_agents:
        np.testing.assert_array_equal(obs[a], snapshot[a])  # not overwritten by step
        assert not np.shares_memory(obs2[a], e.task.obs)
        for k in ("tensions", "thrusts", "moments", "quad_positions", "payload_position"):
            assert not np.shares_memory(infos2[a][k], e.task.tensions)
            assert not np.shares_memory(infos2[a][k], e.task.inputs)
            assert not np.shares_memory(infos2[a][k], e.task.quad_pos)
            assert not np.shares_memory(infos2[a][k], e.task.S)


# ============================================================================ infos
def test_infos_content():
    e = parallel_env(n=3)
    e.reset(seed=7)
    rng = np.random.default_rng(7)
    acts = {a: rng.uniform(-0.5, 0.5, 4) for a in e.agents}
    obs, rew, term, trunc, infos = e.step(acts)
    t = e.task
    assert len(set(rew.values())) == 1 and 0.0 < rew["quad_0"] <= 1.0
    for i, a in enumerate(e.possible_agents):
        inf = infos[a]
        assert set(inf) == {"reason", "tensions", "thrusts", "moments", "quad_positions",
                            "reward_terms",
                            "payload_position", "tension", "thrust"}
        assert inf["reason"] == ""
        np.testing.assert_array_equal(inf["tensions"], t.tensions[0])
        np.testing.assert_array_equal(inf["thrusts"], t.inputs[0, :, 0])
        np.testing.assert_array_equal(inf["moments"], t.inputs[0, :, 1:])
        np.testing.assert_array_equal(inf["quad_positions"], t.quad_pos[0])
        np.testing.assert_array_equal(inf["payload_position"], t.S[0, 0:3])
        assert inf["tension"] == t.tensions[0, i] and inf["thrust"] == t.inputs[0, i, 0]
        terms = inf["reward_terms"]
        assert list(terms) == list(t.REWARD_TERMS) and terms == t.reward_info(0)
        assert all(type(x) is float for x in terms.values())
        assert isinstance(inf["tension"], float) and isinstance(inf["thrust"], float)
        assert inf["tensions"].shape == (3,) and inf["moments"].shape == (3, 3)
        assert inf["quad_positions"].shape == (3, 3) and inf["payload_position"].shape == (3,)
    # applied physical inputs: thrust map of the normalized action, moments scaled
    cfg = e.config
    a0 = np.clip(acts["quad_0"], -1, 1)
    fh = cfg.hover_thrusts[0]
    f = (a0[0] + 1) * fh if a0[0] <= 0 else fh + a0[0] * (cfg.thrust_limit - fh)
    assert math.isclose(infos["quad_0"]["thrust"], f, rel_tol=1e-12)
    np.testing.assert_allclose(infos["quad_0"]["moments"][0], a0[1:] * cfg.moment_limits,
                               rtol=1e-12)


# ============================================================================ baseline
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_constant_thrust_hover_earns_max_reward(n):
    e = parallel_env(n=n)
    policy = ConstantThrustPolicy()
    e.reset(seed=0, options={"perturb": False})
    policy.reset(e.task)
    steps = 0
    while e.agents:
        obs, rew, term, trunc, infos = e.step(policy.act_parallel(e))
        steps += 1
        assert all(r == 1.0 for r in rew.values()), (steps, rew)
        assert not any(term.values())
    assert steps == e.config.max_steps
    assert all(trunc.values())
    assert all(infos[a]["reason"] == "time_limit" for a in e.possible_agents)
    assert finite_obs(obs)


# ============================================================================ determinism
_TRAJ = textwrap.dedent("""
    import hashlib, numpy as np
    from slung_env.envs.parallel_env import parallel_env
    def traj(seed=11, steps=150, n=3):
        e = parallel_env(n=n)
        obs, _ = e.reset(seed=seed)
        rng = np.random.default_rng(seed)
        h = hashlib.sha256()
        for _ in range(steps):
            if not e.agents:
                obs, _ = e.reset()
            acts = {a: rng.uniform(-1.2, 1.2, 4).astype(np.float32) for a in e.agents}
            obs, rew, term, trunc, _ = e.step(acts)
            for a in e.possible_agents:
                h.update(obs[a].tobytes())
            h.update(np.float64(rew["quad_0"]).tobytes())
            h.update(bytes([term["quad_0"], trunc["quad_0"]]))
        return h.hexdigest()
    def gym_traj(seed=5, steps=100, n=2):
        from slung_env.envs.gym_env import SlungGymEnv
        e = SlungGymEnv(n=n)
        e.reset(seed=seed)
        rng = np.random.default_rng(seed)
        h = hashlib.sha256()
        for _ in range(steps):
            o, r, te, tr, _ = e.step(rng.uniform(-1, 1, 4 * n).astype(np.float32))
            h.update(o.tobytes())
            h.update(np.float64(r).tobytes())
            if te or tr:
                e.reset()
        return h.hexdigest()
""")


def _traj_hash() -> str:
    ns: dict = {}
    exec(_TRAJ, ns)
    return ns["traj"]()


def test_determinism_in_process():
    assert _traj_hash() == _traj_hash()


def test_determinism_across_processes():
    """The seeded trajectories of both single-system adapters (the PettingZoo env and the
    Gymnasium env) hash the same in a fresh process (one subprocess for both)."""
    ns: dict = {}
    exec(_TRAJ, ns)
    here = [ns["traj"](), ns["gym_traj"]()]
    out = subprocess.run([sys.executable, "-c", _TRAJ + "\nprint(traj()); print(gym_traj())"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-2:] == here


# ============================================================================ terminations
def _end_with(e, state, actions=None):
    obs0, _ = e.reset(options={"state": state})
    acts = zero_actions(e) if actions is None else actions
    obs, rew, term, trunc, infos = e.step(acts)
    return obs0, obs, rew, term, trunc, infos


def _assert_terminated(e, reason, obs, term, trunc, infos):
    assert all(term.values()) and not any(trunc.values())
    assert all(infos[a]["reason"] == reason for a in e.possible_agents)
    assert e.agents == []
    assert finite_obs(obs)


def test_termination_position_error():
    e = parallel_env(n=3)
    cfg = e.config
    s = hover_state(cfg.system_params, np.asarray(cfg.target) + [cfg.max_position_error + 0.05, 0, 0])
    *_, obs, rew, term, trunc, infos = _end_with(e, s)
    _assert_terminated(e, "position_error", obs, term, trunc, infos)


def test_termination_payload_tilt():
    e = parallel_env(n=3)
    s = hover_state(e.config.system_params)
    s.R0[...] = rot_x(e.config.max_payload_tilt_deg + 5.0)
    *_, obs, rew, term, trunc, infos = _end_with(e, s)
    _assert_terminated(e, "payload_tilt", obs, term, trunc, infos)


def test_termination_quad_tilt():
    e = parallel_env(n=3)
    s = hover_state(e.config.system_params)
    s.R[1] = rot_x(e.config.max_quad_tilt_deg + 3.0)
    *_, obs, rew, term, trunc, infos = _end_with(e, s)
    _assert_terminated(e, "quad_tilt", obs, term, trunc, infos)


def test_termination_quad_collision():
    # n = 2: attachment points at x = +-0.4 m; links tilted 25 deg towards each other
    # put the quads 0.8 - 2 sin(25 deg) = 0.155 m apart (< 0.25 m)
    e = parallel_env(n=2)
    s = hover_state(e.config.system_params)
    a = math.radians(25.0)
    s.q[0] = (math.sin(a), 0.0, math.cos(a))
    s.q[1] = (-math.sin(a), 0.0, math.cos(a))
    *_, obs, rew, term, trunc, infos = _end_with(e, s)
    _assert_terminated(e, "quad_collision", obs, term, trunc, infos)
    d = np.linalg.norm(np.subtract(*infos["quad_0"]["quad_positions"]))
    assert d < e.config.collision_distance


def test_termination_link_slack():
    # quad 0 upside down (quad-tilt termination disabled): its thrust pushes it down
    # towards the payload, so link 0 would have to push: a negative tension
    e = parallel_env(n=3, max_quad_tilt_deg=180.0)
    s = hover_state(e.config.system_params)
    s.R[0] = rot_x(180.0)
    *_, obs, rew, term, trunc, infos = _end_with(e, s)
    _assert_terminated(e, "link_slack", obs, term, trunc, infos)
    assert infos["quad_0"]["tension"] < 0.0


def test_termination_non_finite():
    # physical actions: a 1e300 N m roll moment on a quad of inertia 1e-10 kg m^2 overflows
    e = parallel_env(n=2, action_mode="physical", quad_inertia=(1e-10, 1e-10, 1e-10),
                     max_moment=(1e300, 1e300, 1e300))
    f = e.config.hover_thrusts
    s = hover_state(e.config.system_params)
    acts = {a: np.array([f[i], 1e300, 0.0, 0.0]) for i, a in enumerate(e.possible_agents)}
    obs0, obs, rew, term, trunc, infos = _end_with(e, s, acts)
    _assert_terminated(e, "non_finite", obs, term, trunc, infos)
    assert rew["quad_0"] == 0.0  # the task's reward on a blown-up step
    assert not np.all(np.isfinite(e.task.S))
    for a in e.possible_agents:  # the last finite observation
        np.testing.assert_array_equal(obs[a][:39], obs0[a][:39])
        assert np.all(np.isfinite(infos[a]["payload_position"]))


def test_truncation_is_not_termination():
    e = parallel_env(n=3, episode_seconds=seconds(5))
    e.reset(seed=0, options={"perturb": False})
    for k in range(5):
        obs, rew, term, trunc, infos = e.step(zero_actions(e))
        assert not any(term.values())
        assert all(trunc.values()) == (k == 4)
    assert infos["quad_0"]["reason"] == "time_limit" and e.agents == []


@pytest.mark.parametrize("link_model", ["rigid", "cable"])
def test_termination_quad_payload_contact(link_model):
    """A quad whose sphere (quad_radius) reaches the payload's box ends the episode, for
    both link models: the link of the quad at the +x vertex swung inward to the level of
    the top face puts it 0.04 m off the box's -x face."""
    e = parallel_env(n=3, link_model=link_model)
    p = e.config.system_params
    i = int(np.argmax(p.rho[:, 0]))                      # rho_i = (0.4619, 0, -0.1)
    rigid = hover_state(p.replace(link_model="rigid"))
    rigid.q[i] = (1.0, 0.0, 0.0)                         # quad i at x0 + rho_i - l e1
    s = rigid if link_model == "rigid" else cable_states(p, rigid, hover_tensions(p))
    x = quad_positions(p, s)[i]
    assert abs(x[0]) - 0.5 < e.config.termination.quad_radius and abs(x[2]) <= 0.1
    *_, obs, rew, term, trunc, infos = _end_with(e, s)
    _assert_terminated(e, "quad_payload_contact", obs, term, trunc, infos)


def test_every_reason_is_covered():
    covered = {"position_error", "payload_tilt", "quad_tilt", "quad_collision", "link_slack",
               "quad_payload_contact", "non_finite"}
    assert covered == set(REASONS) - {""}


# ============================================================================ fuzzing
@st.composite
def configs(draw):
    hz = draw(st.sampled_from([25.0, 50.0, 100.0, 200.0]))
    return EnvConfig.make(
        n=draw(st.integers(1, 6)),
        payload_mass=draw(st.floats(0.2, 5.0)),
        quad_mass=draw(st.floats(0.3, 2.0)),
        control_hz=hz,
        substeps=draw(st.integers(1, 4)),
        episode_seconds=draw(st.integers(3, 40)) / hz,
        payload_offset=draw(st.floats(0.0, 0.5)),
        payload_velocity=draw(st.floats(0.0, 0.5)),
        payload_tilt_deg=draw(st.floats(0.0, 20.0)),
        payload_rate=draw(st.floats(0.0, 0.5)),
        link_tilt_deg=draw(st.floats(0.0, 15.0)),
        link_rate=draw(st.floats(0.0, 0.5)),
        quad_tilt_deg=draw(st.floats(0.0, 15.0)),
        quad_rate=draw(st.floats(0.0, 0.5)),
        action_mode=draw(st.sampled_from(["normalized", "physical"])),
    )


_component = st.one_of(st.floats(-2.0, 2.0), st.floats(-1e6, 1e6),
                       st.sampled_from([-1e300, 1e300, 0.0, 1.0, -1.0]))


@settings(max_examples=examples(50), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cfg=configs(), seed=st.integers(0, 2**31 - 1),
       actions=st.lists(st.lists(_component, min_size=4, max_size=4), min_size=1, max_size=40))
def test_fuzz_never_nan(cfg, seed, actions):
    try:
        e = parallel_env(config=cfg)
    except ValueError as exc:       # a physics step beyond RK4's range: a named refusal
        assert "EnvConfig.substeps" in str(exc) and "accuracy range" in str(exc), exc
        return
    obs, _ = e.reset(seed=seed)
    assert finite_obs(obs)
    for k, a in enumerate(actions):
        if not e.agents:
            obs, _ = e.reset()
        acts = {g: np.roll(np.asarray(a, dtype=np.float64), i) for i, g in enumerate(e.agents)}
        obs, rew, term, trunc, infos = e.step(acts)
        assert finite_obs(obs)
        assert np.isfinite(e.state()).all()
        r = rew[e.possible_agents[0]]
        assert 0.0 <= r <= 1.0
        reason = infos[e.possible_agents[0]]["reason"]
        assert reason in REASONS + ("time_limit",)
        assert bool(reason) == (term[e.possible_agents[0]] or trunc[e.possible_agents[0]])


BAD_CONFIGS = [
    ("n", 0), ("n", 1.5), ("n", True), ("payload_mass", -1.0), ("quad_mass", float("nan")),
    ("control_hz", 0.0), ("substeps", 0), ("substeps", 2.5), ("episode_seconds", 0.0033),
    ("link_tilt_deg", 95.0), ("max_payload_tilt_deg", 200.0), ("action_mode", "torque"),
    ("thrust_ratio", 0.5), ("max_moment", (1.0, 2.0)), ("min_quad_distance", 5.0),
    ("dims", (1.0, 0.0, 1.0)), ("target", (0.0, 0.0)), ("quad_inertia", (0.1, -0.1, 0.1)),
    ("max_thrust", 1.0), ("w_position", -1.0), ("payload_offset", float("inf")),
    ("min_tension", float("nan")), ("layout", "ring"),
]


@pytest.mark.parametrize("field,value", BAD_CONFIGS)
def test_bad_config_names_the_field(field, value):
    name = "EnvConfig" if field == "layout" else f"EnvConfig.{field}"
    with pytest.raises(ValueError, match=name):
        parallel_env(**{field: value})


@settings(max_examples=examples(20), deadline=None)
@given(field=st.sampled_from(["payload_mass", "quad_mass", "link_length", "control_hz",
                              "max_position_error", "quad_radius", "arm_length"]),
       value=st.one_of(st.floats(max_value=0.0), st.just(float("nan")), st.just(float("inf"))))
def test_bad_positive_fields_fuzz(field, value):
    with pytest.raises(ValueError, match=f"EnvConfig.{field}"):
        parallel_env(**{field: value})


def test_unknown_config_field():
    with pytest.raises(ValueError, match="unknown EnvConfig field"):
        parallel_env(num_quads=3)
    with pytest.raises(ValueError, match="config"):
        parallel_env(config=3)
