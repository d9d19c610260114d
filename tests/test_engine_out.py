"""The ``engine_out`` task: the failure modes, the LP verdict per mode, the
adjusted terminations, the health flags and the failure-aware geometric controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents import GeometricController
from slung_env import EnvConfig
from slung_env import fields as F
from slung_env.design.engine_out import engine_out, failure_verdict
from slung_env.physics.dynamics import advance, packed_params
from slung_env.evaluation import evaluate
from slung_env.params import SystemParams
from slung_env.envs.parallel_env import parallel_env
from slung_env.tasks import make_task
from .timing import seconds


def _task(**kw):
    kw = {"n": 4, "failure_window": (0.05, 0.05), "failure_quad": 1, **kw}
    t = make_task(task="engine_out", **kw)
    t.reset(seeds=[3])
    return t


def test_keyword_form_and_lp_verdict_in_info():
    e = parallel_env(task="engine_out", n=6, max_thrust=20.0, failure_mode="release")
    obs, infos = e.reset(seed=1)
    lp = infos["quad_0"]["lp"]
    assert set(lp) >= {"feasible", "required_thrust", "margin", "margin_fraction", "mode",
                       "failed", "failure_time"}
    assert lp["mode"] == "release" and 2.0 <= lp["failure_time"] <= 4.0
    ref = failure_verdict(e.task.params.rho, 1.5, 0.755, 20.0, lp["failed"], "release")
    assert lp["required_thrust"] == pytest.approx(ref.required_thrust)
    assert lp["margin"] == pytest.approx(20.0 - ref.required_thrust) and lp["feasible"]
    assert obs["quad_0"].shape == (e.task.observation_dim(6),)


def test_failure_draws_are_seeded_and_in_the_window():
    a = make_task(task="engine_out", n=5, num_envs=8, failure_window=(1.0, 2.0))
    b = make_task(task="engine_out", n=5, num_envs=8, failure_window=(1.0, 2.0))
    a.reset(seeds=range(8))
    b.reset(seeds=range(8))
    np.testing.assert_array_equal(a.failure_quad, b.failure_quad)
    np.testing.assert_array_equal(a.failure_step, b.failure_step)
    hz = a.config.control_hz
    assert np.all((a.failure_step >= 1.0 * hz) & (a.failure_step <= 2.0 * hz))
    assert len(set(a.failure_quad.tolist())) > 1


def test_dead_motor_gives_zero_thrust_and_moment_from_the_failure_step():
    t = _task(failure_mode="dead_weight")
    rng = np.random.default_rng(0)
    fs = int(t.failure_step[0])
    for s in range(fs + 30):
        t.step(rng.uniform(0.5, 1.0, (1, 4, 4)))      # big actions for every quad
        if t.code[0]:
            break
        if s >= fs:
            np.testing.assert_array_equal(t.inputs[0, 1], 0.0)
            assert t.health[0, 1] == 0.0
        else:
            assert t.inputs[0, 1, 0] > 0 and t.health[0, 1] == 1.0
    assert s >= fs + 5


def test_partial_failure_caps_at_the_fraction():
    t = _task(failure_mode="partial", partial_fraction=0.4)
    fs = int(t.failure_step[0])
    for s in range(fs + 3):
        t.step(np.ones((1, 4, 4)))
    fmax, mmax = t.config.thrust_limit, t.config.moment_limits
    assert t.inputs[0, 1, 0] == pytest.approx(0.4 * fmax)
    np.testing.assert_allclose(np.abs(t.inputs[0, 1, 1:]), 0.4 * mmax)
    assert t.inputs[0, 0, 0] == pytest.approx(fmax)
    assert t.health[0, 1] == pytest.approx(0.4)


def test_released_quad_leaves_the_payload_to_1e9():
    """After the release, the payload moves as the (n-1)-quad system started from the
    same post-failure state with the same inputs for the others."""
    n, k = 4, 1
    t = _task(failure_mode="release", n=n, failure_quad=k)
    fs = int(t.failure_step[0])
    hover = np.zeros((1, n, 4))
    for _ in range(fs + 1):
        t.step(hover)
    assert t.attached[0, k] == 0.0 and t.tensions[0, k] == 0.0
    p = t.params
    keep = [i for i in range(n) if i != k]
    p3 = SystemParams(p.m0, p.J0, p.rho[keep], p.m[keep], p.J[keep], p.l[keep], p.g)
    S = t.S[0]
    quads = S[F.PAYLOAD_DIM:].reshape(n, F.QUAD_DIM)[keep].ravel()
    S3 = np.concatenate([S[:F.PAYLOAD_DIM], quads])[None].copy()
    rng = np.random.default_rng(1)
    for _ in range(50):
        a = rng.uniform(-0.2, 0.2, (1, n, 4))
        t.step(a)
        assert t.tensions[0, k] == 0.0
        U3 = np.ascontiguousarray(t.inputs[:, keep])
        advance(S3, U3, packed_params(p3), t.config.physics_dt, t.config.timing.substeps)
    np.testing.assert_allclose(t.S[0, :F.PAYLOAD_DIM], S3[0, :F.PAYLOAD_DIM], rtol=0, atol=1e-9)
    others = t.S[0, F.PAYLOAD_DIM:].reshape(n, F.QUAD_DIM)[keep].ravel()
    np.testing.assert_allclose(others, S3[0, F.PAYLOAD_DIM:], rtol=0, atol=1e-9)


def test_health_flags_are_observed_in_order_or_hidden():
    t = _task(failure_mode="dead_weight")
    fs = int(t.failure_step[0])
    s = t.observation_structure(4)
    base = F.obs_dim(4)
    assert s["health"] == slice(base, base + 4) and s["own_health"] == slice(base, base + 1)
    for _ in range(fs + 1):
        t.step(np.zeros((1, 4, 4)))
    for i in range(4):
        flags = t.obs[0, i, s["health"]]
        expect = [0.0 if (i + j) % 4 == 1 else 1.0 for j in range(4)]
        np.testing.assert_array_equal(flags, expect)
    np.testing.assert_array_equal(t.global_state[0, t.global_state_structure(4)["health"]],
                                  [1, 0, 1, 1])
    h = _task(failure_mode="dead_weight", observe_failure=False)
    for _ in range(fs + 1):
        h.step(np.zeros((1, 4, 4)))
    assert h.health[0, 1] == 0.0 and np.all(h.obs[0, :, s["health"]] == 1.0)


def test_dead_quad_does_not_trigger_tilt_or_slack():
    """The dead link is in compression (tension < 0) while its quad sits above the payload,
    which hover's slack check would end; the engine_out checks skip the dead quad."""
    t = _task(failure_mode="dead_weight", n=6, max_thrust=25.0, failure_quad=0,
              reset=EnvConfig().reset.scaled(0.25))
    ctrl = GeometricController(t.config)
    ctrl.reset(t)
    fs = int(t.failure_step[0])
    low = np.inf
    for _ in range(fs + int(1.5 * t.config.control_hz)):      # 1.5 s after the failure
        t.step(ctrl.act_task(t))
        assert t.code[0] == 0, t.reason(0)
        low = min(low, t.tensions[0, 0])
    assert low < 0.0


@pytest.mark.parametrize("bad, match", [
    ({"failure_mode": "boom"}, "EnvConfig.failure_mode"),
    ({"failure_quad": -1}, "EnvConfig.failure_quad"),
    ({"failure_quad": 9, "n": 3}, r"EnvConfig.failure_quad .*\[0, 2\]"),
    ({"failure_window": (3.0, 1.0)}, "EnvConfig.failure_window"),
    ({"failure_window": (-1.0, 1.0)}, "EnvConfig.failure_window"),
    ({"partial_fraction": 1.5}, "EnvConfig.partial_fraction"),
    ({"partial_fraction": 0.0}, "EnvConfig.partial_fraction"),
    ({"observe_failure": 1}, "EnvConfig.observe_failure"),
    ({"dead_link_damping": -1.0}, "EnvConfig.dead_link_damping"),
    ({"dead_link_damping": 200.0},
     r"EnvConfig.dead_link_damping must be in \[0, 160\] \(1/s\) for a 5 ms hold, got 200.0"),
    ({"settle_tol": 0.0}, "EnvConfig.settle_tol"),
    ({"settle_tilt_deg": 0.0}, r"EnvConfig.settle_tilt_deg must be a number in \(0, 180\]"),
    ({"settle_tilt_deg": 200.0}, r"EnvConfig.settle_tilt_deg .*got 200.0"),
])
def test_bad_options_name_the_parameter(bad, match):
    with pytest.raises(ValueError, match=match):
        make_task(task="engine_out", **bad)


def test_the_damping_bound_follows_the_hold():
    """The damping force is held over a physics step (0.8 per hold at most): 25 1/s is
    fine at 5 ms, refused where the realism pipeline holds it over a 40 ms control period,
    and modes without a dead link do not check it."""
    t = make_task(task="engine_out", dead_link_damping=25.0)
    assert t.config.options.dead_link_damping == 25.0
    with pytest.raises(ValueError, match=r"dead_link_damping must be in \[0, 20\] .*40 ms hold"):
        make_task(task="engine_out", dead_link_damping=25.0, noise_position=0.001)
    make_task(task="engine_out", dead_link_damping=25.0, noise_position=0.001,
              failure_mode="release")


def test_dead_link_damping_does_not_depend_on_the_control_rate():
    """The joint friction is physics: re-evaluated every 5 ms substep, so a dead quad's fall
    with the motors of the others held the same is the same at 25 Hz x 8 and 50 Hz x 4
    (both 5 ms steps; the zero action held over 8 substeps = two 4-substep holds)."""
    a = make_task(task="engine_out", n=4, failure_mode="dead_weight", failure_quad=1,
                  failure_window=(0.0, 0.0), control_hz=25.0, substeps=8)
    b = make_task(task="engine_out", n=4, failure_mode="dead_weight", failure_quad=1,
                  failure_window=(0.0, 0.0), control_hz=50.0, substeps=4)
    for t in (a, b):
        t.reset(seeds=[5])
    np.testing.assert_array_equal(a.S, b.S)
    for _ in range(10):
        a.step(np.zeros((1, 4, 4)))
        b.step(np.zeros((1, 4, 4)))
        b.step(np.zeros((1, 4, 4)))
    assert a.failed[0] and b.failed[0]
    np.testing.assert_allclose(a.S, b.S, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------- the LP per mode
def test_failure_verdict_dead_weight_is_engine_out():
    for n in (3, 4, 6, 8):
        p = EnvConfig.make(n=n).system_params
        r = engine_out(p.rho, p.m0, p.m, 20.0)
        for k in range(n):
            v = failure_verdict(p.rho, p.m0, p.m, 20.0, k)
            assert v.required_thrust == r.cases[k].required_thrust
            assert v.feasible == (r.cases[k].margin >= 0)
            if v.tensions is not None:
                assert v.tensions[k] == pytest.approx(-p.m[k] * p.g)


def test_failure_verdict_release_and_partial():
    p = EnvConfig.make(n=6).system_params
    wg, m0g = p.m[0] * p.g, p.m0 * p.g
    rel = failure_verdict(p.rho, p.m0, p.m, 20.0, 0, "release")
    dead = failure_verdict(p.rho, p.m0, p.m, 20.0, 0, "dead_weight")
    assert rel.required_thrust < dead.required_thrust
    assert rel.tensions[0] == 0.0 and rel.tensions.sum() == pytest.approx(m0g)
    # hexagon minus one vertex: the opposite quad carries nothing, the neighbours of the
    # missing one carry m0 g / 4 ... the LP optimum keeps the moment balance
    T = rel.tensions
    np.testing.assert_allclose((T[:, None] * p.rho[:, :2]).sum(axis=0), 0.0, atol=1e-9)
    assert rel.required_thrust == pytest.approx(np.max(T + wg), rel=1e-9)
    part = failure_verdict(p.rho, p.m0, p.m, 20.0, 0, "partial", fraction=0.5)
    assert part.required_thrust >= wg / 0.5 - 1e-9      # quad 0 must still carry itself
    assert part.margin == pytest.approx(20.0 - part.required_thrust)
    assert part.margin_fraction == pytest.approx(part.margin / 20.0)
    three = failure_verdict(EnvConfig.make(n=3).system_params.rho, 1.5, 0.755, 50.0, 0, "release")
    assert not three.feasible and math.isinf(three.required_thrust)
    with pytest.raises(ValueError, match="mode"):
        failure_verdict(p.rho, p.m0, p.m, 20.0, 0, "nope")
    with pytest.raises(ValueError, match="failed"):
        failure_verdict(p.rho, p.m0, p.m, 20.0, 6)
    with pytest.raises(ValueError, match="fraction"):
        failure_verdict(p.rho, p.m0, p.m, 20.0, 0, "partial", fraction=2.0)


def test_engine_out_default_results_unchanged():
    """``engine_out`` at the default layout: the regular hexagon's threshold."""
    p = EnvConfig.make(n=6).system_params
    r = engine_out(p.rho, p.m0, p.m, 20.0)
    assert r.min_thrust == pytest.approx(16.6402125, rel=1e-9) and r.survives


# ---------------------------------------------------------------------------- the controller
def test_failure_aware_controller_no_failure_path_is_identical():
    """Before the failure the controller's inputs are those of a hover task's, bit for bit."""
    cfg_h = EnvConfig.make(task="hover", n=4)
    t_e = _task(n=4, failure_window=(5.0, 5.0))
    t_h = make_task(cfg_h, 1)
    t_h.reset(seeds=[3])
    t_e.S[:] = t_h.S                     # the failure draws come first in engine_out's stream
    t_e.update()
    c_e, c_h = GeometricController(t_e.config), GeometricController(cfg_h)
    for _ in range(50):
        a, b = c_e.physical_inputs(t_e), c_h.physical_inputs(t_h)
        np.testing.assert_array_equal(a, b)
        t_e.step(c_e.act_task(t_e))
        t_h.step(c_h.act_task(t_h))


@pytest.mark.parametrize("mode", ["release", "dead_weight", "partial"])
def test_geometric_controller_survives_a_feasible_failure(mode):
    cfg = EnvConfig.make(task="engine_out", n=6, max_thrust=24.0, failure_mode=mode,
                         episode_seconds=6.0, failure_window=(1.0, 2.0),
                         reset=EnvConfig().reset.scaled(0.25))
    m = evaluate(GeometricController(cfg), cfg, episodes=4)
    assert m["lp_feasible_rate"] == 1.0
    assert m["survival_rate"] == 1.0 and m["success_rate"] == 1.0, m


def test_success_needs_the_level_hover_the_lp_certifies():
    """The success test bounds the payload's tilt over the window as well as its position
    (the LP solves the statics of a level payload): the same episode passes at 8 degrees and
    fails at 12 (default ``settle_tilt_deg`` 10), and passes at 12 with a 15 degree bound.
    A NaN (ended) entry never passes."""
    def success(tilt, **kw):
        t = make_task(task="engine_out", episode_seconds=3.0, **kw)
        T, last = t.config.max_steps, int(round(2.0 * t.config.control_hz))
        err = np.full((T, 1), 0.05)
        tl = np.zeros((T, 1))
        tl[-last:] = tilt
        ok, m = t.evaluation_metrics(success=np.ones(1, bool), reason=np.zeros(1, np.int64),
                                     position_error=err, payload_tilt_deg=tl,
                                     alive_steps=np.full(1, T))
        return bool(ok[0]), m

    assert success(8.0)[0] and not success(12.0)[0]
    assert success(12.0, settle_tilt_deg=15.0)[0]
    assert not success(np.nan)[0]
    ok, m = success(12.0)
    assert m["held_rate"] == 1.0 and m["max_settled_tilt_deg"] == pytest.approx(12.0)


def test_an_infeasible_dead_weight_held_off_level_is_not_a_success():
    """The engine-out map's n = 5 dead weight at twice the hover share: the LP has no hover
    for it, and the controller holds the payload within 0.3 m in some episodes only by
    tilting it far off level; the tilt bound counts none of them."""
    hover = float(np.max(EnvConfig.make(n=5).hover_thrusts))
    cfg = EnvConfig.make(task="engine_out", n=5, failure_mode="dead_weight",
                         max_thrust=2.0 * hover, episode_seconds=6.0,
                         failure_window=(1.0, 2.5), reset=EnvConfig().reset.scaled(0.25))
    p = cfg.system_params
    assert not any(failure_verdict(p.rho, p.m0, p.m, 100.0, k, "dead_weight", g=p.g).feasible
                   for k in range(5))                       # no thrust gives a level hover
    m = evaluate(GeometricController(cfg), cfg, episodes=3, seed=25_000)   # the map's seeds
    assert m["lp_feasible_rate"] == 0.0 and m["success_rate"] == 0.0, m
    assert m["held_rate"] > 0.0 and m["max_settled_tilt_deg"] > 15.0, m


def test_infeasible_release_is_not_survived():
    cfg = EnvConfig.make(task="engine_out", n=3, failure_mode="release", episode_seconds=5.0,
                         failure_window=(1.0, 2.0))
    m = evaluate(GeometricController(cfg), cfg, episodes=3)
    assert m["lp_feasible_rate"] == 0.0 and m["success_rate"] == 0.0


def test_training_gate_checks_the_hover_without_the_failure():
    """train.py's equilibrium gate runs the task's hover; engine_out's failure is off there
    (``disable_disturbances``), and on again in a fresh task."""
    from agents.training.gate import equilibrium_gate

    cfg = EnvConfig.make(task="engine_out", n=6, max_thrust=22.0, failure_mode="release",
                         episode_seconds=5.0, failure_window=(0.5, 1.0))
    equilibrium_gate(cfg, verbose=False)
    t = make_task(cfg, 1)
    t.reset(seeds=[0])
    assert 0.5 * cfg.control_hz <= t.failure_step[0] <= 1.0 * cfg.control_hz
    t.disable_disturbances()
    t.reset(seeds=[0])
    assert t.failure_step[0] == -1


@pytest.mark.parametrize("mode", ["dead_weight", "release", "partial"])
def test_api_checks_hold_after_the_failure(mode):
    """The generic checkers (tests/test_all_tasks.py) run short episodes, mostly before the
    default failure window: here the failure happens early, n = 1..3."""
    from pettingzoo.test import parallel_api_test

    from .test_parallel_env import run_checked

    for n in (1, 2, 3):
        e = parallel_env(task="engine_out", n=n, failure_mode=mode, failure_window=(0.05, 0.2))
        run_checked(parallel_api_test, e, num_cycles=100)
        obs, _ = e.reset(seed=n)
        rng = np.random.default_rng(n)
        for _ in range(60):
            if not e.agents:
                obs, _ = e.reset()
            obs, rew, term, trunc, infos = e.step({a: rng.uniform(-1, 1, 4) for a in e.agents})
            assert all(np.isfinite(o).all() for o in obs.values()) and np.isfinite(e.state()).all()
            assert "lp" in infos[e.possible_agents[0]]


def test_evaluate_switches_a_hover_config_to_the_task():
    cfg = EnvConfig.make(n=6, max_thrust=24.0, episode_seconds=4.0,
                         reset=EnvConfig().reset.scaled(0.25))
    m = evaluate(GeometricController(cfg), cfg, episodes=2, task="engine_out")
    assert m["task"] == "engine_out" and "survival_rate" in m and "lp_feasible_rate" in m
    m = evaluate(GeometricController(cfg), cfg, episodes=2, task="track")
    assert m["task"] == "track" and "rms_position_error" in m


def test_vector_envs_carry_the_lp_verdict_per_system():
    from slung_env.envs.vector import SlungGymVectorEnv, SlungVecEnv

    for venv in (SlungVecEnv(3, task="engine_out", n=6, max_thrust=20.0, failure_mode="release",
                             failure_window=(0.02, 0.03)),
                 SlungGymVectorEnv(3, task="engine_out", n=6, max_thrust=20.0,
                                   failure_mode="release", failure_window=(0.02, 0.03))):
        obs, info = venv.reset(seed=0)
        assert info["lp_feasible"].shape == (3,) and info["lp_feasible"].all()
        np.testing.assert_array_equal(info["failure_quad"], venv.task.failure_quad)
        ref = venv.task.verdict(1)
        assert info["lp_required_thrust"][1] == pytest.approx(ref.required_thrust)
        for _ in range(5):
            obs, r, term, trunc, info = venv.step(np.zeros((3, 6, 4)))
        assert np.all(venv.task.health.min(axis=1) == 0.0)


def test_sb3_vec_env_carries_the_lp_verdict_of_the_ended_episode():
    """The SB3 parameter-sharing VecEnv puts the ended episode's verdict ("lp", as in the
    PettingZoo info) into every one of its quads' terminal infos, before the reset draws a
    new failure; running sub-envs keep empty infos."""
    from slung_env.envs.vector import SB3SharedVecEnv

    venv = SB3SharedVecEnv(2, EnvConfig(task="engine_out", n=6, max_thrust=20.0,
                                        failure_mode="release",
                                        failure_window=(seconds(2), seconds(3)),
                                        episode_seconds=seconds(5)))
    venv.seed(3)
    venv.reset()
    want = [venv.task.episode_info(b)["lp"] for b in range(2)]
    steps = venv.task.config.max_steps                # 5
    for t in range(steps):
        venv.step_async(np.zeros((12, 4)))
        _, _, dones, infos = venv.step_wait()
        if t < steps - 1:
            assert not dones.any() and not any(infos)
    assert dones.all()
    for s, info in enumerate(infos):
        assert info["TimeLimit.truncated"] and info["lp"] == want[s // 6]
        assert info["lp"]["feasible"] in (True, False) and "required_thrust" in info["lp"]


@pytest.mark.parametrize("n, mode, thrust", [(6, "release", 20.0), (6, "dead_weight", 20.0),
                                             (5, "release", 16.0), (6, "partial", 20.0)])
def test_tension_margin_is_the_edge_of_the_thrust_lp(n, mode, thrust):
    """The tension margin t* (the largest minimum working-link tension at the capability)
    checked through the OTHER LP: with every working link pre-loaded by t (its tension
    T_i = t + T'_i, T'_i >= 0), the least capability ``_min_max_thrust`` needs is within
    the capability at t*, and beyond it just above t*."""
    from slung_env.design.engine_out import _min_max_thrust

    p = EnvConfig.make(n=n).system_params
    k = 0
    v = failure_verdict(p.rho, p.m0, p.m, thrust, k, mode, fraction=0.5)
    assert v.feasible and v.tension_margin > 0.0 and not v.degenerate
    wg, rxy = p.m * p.g, p.rho[:, :2]
    if mode == "partial":
        work, cap = np.arange(n), np.where(np.arange(n) == k, 0.5, 1.0)
        load, mom = p.m0 * p.g, np.zeros(2)
    else:
        work, cap = np.flatnonzero(np.arange(n) != k), np.ones(n - 1)
        load = p.m0 * p.g + (wg[k] if mode == "dead_weight" else 0.0)
        mom = wg[k] * rxy[k] if mode == "dead_weight" else np.zeros(2)

    def need(t):
        s, _ = _min_max_thrust(rxy[work], wg[work] + t, load - t * work.size,
                               mom - t * rxy[work].sum(axis=0), cap)
        return s

    t = v.tension_margin
    assert need(t) <= thrust * (1 + 1e-9)
    assert need(t * 1.01 + 1e-6) > thrust


def test_square_losing_a_corner_is_degenerate():
    """n = 4 release: thrust-feasible with a wide margin, but the load sits on the diagonal
    of the lost quad's neighbours, so the opposite link carries nothing in EVERY static
    hover: tension margin 0, ``degenerate``; with the info keys."""
    p = EnvConfig.make(n=4).system_params
    v = failure_verdict(p.rho, p.m0, p.m, 19.2, 1, "release")
    assert v.feasible and v.margin_fraction > 0.2
    assert v.tension_margin == 0.0 and v.degenerate
    d = v.as_dict()
    assert d["tension_margin"] == 0.0 and d["degenerate"] is True
    never = failure_verdict(EnvConfig.make(n=3).system_params.rho, 1.5, 0.755, 50.0, 0, "release")
    assert never.tension_margin == -math.inf and not never.degenerate
    t = _task(failure_mode="release", max_thrust=19.2)
    arr = t.episode_info_arrays()
    assert arr["lp_degenerate"].all() and (arr["lp_tension_margin"] == 0.0).all()


def test_either_draws_dead_weight_or_release_per_episode_and_keeps_the_other_draws():
    kw = dict(task="engine_out", n=6, max_thrust=20.0, num_envs=32, link_model="cable",
              failure_window=(0.05, 0.1))
    e = make_task(failure_mode="either", **kw)
    r = make_task(failure_mode="release", **kw)
    e.reset(seeds=range(32))
    r.reset(seeds=range(32))
    np.testing.assert_array_equal(e.failure_quad, r.failure_quad)   # same k and t_f draws
    np.testing.assert_array_equal(e.failure_step, r.failure_step)
    modes = e.failure_modes.astype(str)
    assert set(modes) == {"dead_weight", "release"}
    assert set(r.failure_modes.astype(str)) == {"release"}
    ctrl = GeometricController(e.config)
    for _ in range(int(e.failure_step.max()) + 2):
        e.step(ctrl.act_task(e))
    assert np.all(e.failed)
    rows = np.arange(32)
    k = e.failure_quad
    np.testing.assert_array_equal(e.health[rows, k], 0.0)
    # released quads leave the system; dead ones stay on their cables
    np.testing.assert_array_equal(~e.attached[rows, k].astype(bool), modes == "release")
    lp = [e.episode_info(b)["lp"]["mode"] for b in range(32)]
    assert lp == modes.tolist()
