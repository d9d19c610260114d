"""The hierarchical geometric controller (agents/geometric.py).

Allocation on its own (exact wrench, minimum norm, positivity, the infeasible cases), the
closed loop on the evaluation protocol (a seeded subset here; the 100-episode number is in
the slow test and docs/geometric.md), n in {2, 3, 4, 6}, 1 m setpoint steps, a slowly moving
trajectory, and the two action modes.
"""

from __future__ import annotations

import numpy as np
import pytest

from agents.geometric import (GeometricController, GeometricGains, allocate, allocation_gains,
                              allocation_matrix, hat)
from slung_env.config import EnvConfig
from slung_env.evaluation import EVAL_SEED, evaluate
from slung_env.tasks.hover import REASONS, HoverTask

G = 9.81


def random_rotation(rng, size=None):
    """Uniform random rotations from normalised quaternions."""
    q = rng.normal(size=(() if size is None else (size,)) + (4,))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    return R.reshape(q.shape[:-1] + (3, 3))


def wrench(rho, R0, mu):
    """(sum mu_i, sum hat(rho_i) R0^T mu_i) of link forces mu (..., n, 3)."""
    nu = np.einsum("...ji,...nj->...ni", R0, mu)
    return mu.sum(axis=-2), np.cross(rho, nu).sum(axis=-2)


# ----------------------------------------------------------------------------- allocation
@pytest.mark.parametrize("n", [3, 4, 5, 6, 8])
def test_allocation_reproduces_the_wrench_exactly(n):
    rng = np.random.default_rng(n)
    for rho in (EnvConfig(n=n).system_params.rho, rng.uniform(-0.5, 0.5, size=(n, 3))):
        assert np.linalg.matrix_rank(allocation_matrix(rho)) == 6
        B = 50
        R0 = random_rotation(rng, B)
        F = rng.normal(scale=10.0, size=(B, 3))
        M = rng.normal(scale=2.0, size=(B, 3))
        al = allocate(rho, R0, F, M)
        Fa, Ma = wrench(rho, R0, al.mu)
        assert np.max(np.abs(Fa - F)) < 1e-9
        assert np.max(np.abs(Ma - M)) < 1e-9
        # it is THE minimum-norm solution: P^+ w in the payload frame
        nu = np.einsum("...ji,...nj->...ni", R0, al.mu).reshape(B, -1)
        w = np.concatenate([np.einsum("bji,bj->bi", R0, F), M], axis=1)
        assert np.allclose(nu, w @ np.linalg.pinv(allocation_matrix(rho)).T, atol=1e-9)
        assert np.allclose(al.tensions, np.linalg.norm(al.mu, axis=-1))
        assert np.all(al.scale == 1.0)


def test_allocation_single_system_and_precomputed_gains():
    rho = EnvConfig(n=3).system_params.rho
    rng = np.random.default_rng(1)
    R0, F, M = random_rotation(rng), rng.normal(size=3), rng.normal(size=3)
    a = allocate(rho, R0, F, M)
    b = allocate(rho, R0, F, M, gains=allocation_gains(rho))
    assert a.mu.shape == (3, 3) and a.tensions.shape == (3,) and a.scale.shape == ()
    assert np.array_equal(a.mu, b.mu)
    Fa, Ma = wrench(rho, R0, a.mu)
    assert np.allclose(Fa, F, atol=1e-12) and np.allclose(Ma, M, atol=1e-12)


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_hover_allocation_is_vertical_and_positive(n):
    cfg = EnvConfig(n=n)
    p = cfg.system_params
    W = p.m0 * G
    al = allocate(p.rho, np.eye(3), np.array([0.0, 0.0, -W]), np.zeros(3))
    # symmetric layout: equal vertical shares, so q_d = e3 for every link
    assert np.allclose(al.mu, np.tile([0.0, 0.0, -W / n], (n, 1)), atol=1e-12)
    assert np.allclose(al.tensions, cfg.hover_thrusts - p.m * G)
    # hover-like commands: small tilts, horizontal forces and moments -> tensions positive
    rng = np.random.default_rng(7)
    B = 200
    tilt = random_rotation(rng, B)
    ang = np.arccos(np.clip(tilt[:, 2, 2], -1, 1))
    keep = ang < np.radians(20)
    R0 = tilt[keep]
    F = np.array([0.0, 0.0, -W]) + rng.uniform(-0.3, 0.3, size=(len(R0), 3)) * W
    M = rng.uniform(-0.2, 0.2, size=(len(R0), 3))
    al = allocate(p.rho, R0, F, M, min_lift=0.2 * W / n)
    assert np.all(al.lift > 0) and np.all(al.tensions > 0) and np.all(al.feasible)


def test_allocation_rank_deficient_n2_force_exact_moment_least_squares():
    """n = 2: P has rank 5. The force is always exact; the moment is the least-squares best
    within the force's null space (here the payload-x moment is tied to the y force:
    M_x = -rho_z F_y in the payload frame, so it cannot be set freely)."""
    rho = EnvConfig(n=2).system_params.rho
    assert np.linalg.matrix_rank(allocation_matrix(rho)) == 5
    rng = np.random.default_rng(3)
    R0 = random_rotation(rng, 30)
    F = rng.normal(scale=10.0, size=(30, 3))
    M = rng.normal(size=(30, 3))
    al = allocate(rho, R0, F, M)
    Fa, Ma = wrench(rho, R0, al.mu)
    assert np.max(np.abs(Fa - F)) < 1e-9
    # the moment residual is orthogonal to every moment reachable with that force
    GF, GM = allocation_gains(rho)
    P = allocation_matrix(rho)
    PM = P[3:]
    N = np.eye(6) - np.linalg.pinv(P[:3]) @ P[:3]
    reach = PM @ N                                 # moments reachable at zero net force
    resid = Ma - M
    assert np.max(np.abs(resid @ reach)) < 1e-9
    # reachable components are exact: y and z moments
    assert np.max(np.abs(resid[:, 1:])) < 1e-9
    # a reachable wrench is reproduced exactly
    Fb = np.einsum("bji,bj->bi", R0, F)
    M_ok = M.copy()
    M_ok[:, 0] = -rho[0, 2] * Fb[:, 1]
    Fa, Ma = wrench(rho, R0, allocate(rho, R0, F, M_ok).mu)
    assert np.max(np.abs(Ma - M_ok)) < 1e-9 and np.max(np.abs(Fa - F)) < 1e-9
    # plain P^+ (no force priority) trades force for moment instead
    GF2, GM2 = allocation_gains(rho, force_priority=False)
    al2 = allocate(rho, R0, F, M, gains=(GF2, GM2))
    assert np.max(np.abs(wrench(rho, R0, al2.mu)[0] - F)) > 1e-3


def test_allocation_infeasible_moment_is_scaled_force_kept():
    cfg = EnvConfig(n=3)
    p = cfg.system_params
    W = p.m0 * G
    F = np.array([[0.0, 0.0, -W], [0.0, 0.0, -W], [1.0, -2.0, -W]])
    M = np.array([[0.1, 0.0, 0.0], [20.0, -15.0, 1.0], [-30.0, 5.0, 0.0]])   # 2 too large
    min_lift = 0.2 * W / 3
    al = allocate(p.rho, np.eye(3)[None].repeat(3, 0), F, M, min_lift=min_lift)
    assert al.scale[0] == 1.0 and 0.0 < al.scale[1] < 1.0 and 0.0 < al.scale[2] < 1.0
    assert np.all(al.feasible) and np.all(al.lift >= min_lift - 1e-9)
    # the binding link sits exactly at the floor
    assert np.allclose(al.lift[1:].min(axis=1), min_lift)
    Fa, Ma = wrench(p.rho, np.eye(3), al.mu)
    assert np.allclose(Fa, F, atol=1e-9)
    assert np.allclose(Ma, al.scale[:, None] * M, atol=1e-9)       # same direction, scaled
    # without min_lift the raw min-norm solution asks some link to push down
    raw = allocate(p.rho, np.eye(3)[None].repeat(3, 0), F, M)
    assert not raw.feasible[1] and np.min(raw.lift[1]) < 0
    # a force that does not hold the payload up cannot be made feasible
    down = allocate(p.rho, np.eye(3), np.array([0.0, 0.0, 2.0]), np.array([0.1, 0.0, 0.0]),
                    min_lift=1.0)
    assert not down.feasible and down.scale == 0.0
    assert np.allclose(down.mu.sum(axis=0), [0.0, 0.0, 2.0])      # the force is still exact


def test_hat_is_the_cross_product():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 5, 3))
    assert np.allclose(np.einsum("bij,bj->bi", hat(a), b), np.cross(a, b))


# ----------------------------------------------------------------------------- controller basics
def test_gains_validation_and_name():
    assert GeometricController.name == "geometric"
    with pytest.raises(ValueError):
        GeometricGains(kx=-1.0)
    with pytest.raises(ValueError):
        GeometricGains(kv=float("nan"))
    with pytest.raises(ValueError):
        GeometricGains(max_down_accel=10.0)
    with pytest.raises(TypeError):
        GeometricController(EnvConfig(), gains={"kx": 1.0})
    with pytest.raises(ValueError):
        GeometricController(EnvConfig(), setpoint=(1.0, 2.0))
    g = GeometricGains()
    with pytest.raises(Exception):
        g.kx = 3.0                                     # frozen
    with pytest.raises(ValueError, match="control_hz must be a finite number > 0"):
        g.for_rate(0.0)


def test_gains_are_sized_from_the_control_rate():
    """``None`` link and attitude gains follow the rate (zeta 0.9; 3.5 and 12.5 rad/s at
    25 Hz, 5 and 20 rad/s from 40 Hz on, linear in between); a number given is kept at any
    rate; the controller sizes them from its task's rate."""
    hi = GeometricGains().for_rate(100.0)
    assert (hi.kq, hi.kw, hi.kR, hi.kW) == (25.0, 9.0, 400.0, 36.0)    # bitwise
    assert GeometricGains().for_rate(40.0) == hi
    lo = GeometricGains().for_rate(25.0)
    assert (lo.kq, lo.kw, lo.kR, lo.kW) == pytest.approx((12.25, 6.3, 156.25, 22.5))
    mid = GeometricGains().for_rate(32.5)
    assert (mid.kq, mid.kR) == pytest.approx((4.25 ** 2, 16.25 ** 2))
    mine = GeometricGains(kR=200.0).for_rate(25.0)
    assert mine.kR == 200.0 and mine.kW == pytest.approx(22.5)
    assert GeometricController(EnvConfig()).gains == lo
    assert GeometricController(EnvConfig(control_hz=100.0, substeps=2)).gains == hi


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_exact_hover_is_a_fixed_point(n):
    cfg = EnvConfig(n=n, action_mode="physical")
    task = HoverTask(cfg, 2)
    task.reset(perturb=False)
    pol = GeometricController(cfg)
    a = pol.act_task(task)
    assert np.allclose(a[..., 0], cfg.hover_thrusts, rtol=0, atol=1e-9)
    assert np.max(np.abs(a[..., 1:])) < 1e-12
    for _ in range(100):
        task.step(pol.act_task(task))
    assert np.max(np.abs(task.S[:, :3])) < 1e-12


def test_action_modes_give_the_same_physical_inputs():
    seeds = [EVAL_SEED + k for k in range(4)]
    runs = {}
    for mode in ("normalized", "physical"):
        cfg = EnvConfig(n=3, action_mode=mode)
        task = HoverTask(cfg, 4)
        task.reset(seeds=seeds)
        pol = GeometricController(cfg)
        pol.reset(task)
        inputs, states = [], []
        for _ in range(30):
            a = pol.act_task(task)
            if mode == "normalized":
                assert np.all(np.abs(a) <= 1.0)
            task.step(a)
            inputs.append(task.inputs.copy())
            states.append(task.S.copy())
        runs[mode] = np.array(inputs), np.array(states)
    assert np.max(np.abs(runs["normalized"][0] - runs["physical"][0])) < 1e-9
    assert np.max(np.abs(runs["normalized"][1] - runs["physical"][1])) < 1e-9


def test_inputs_respect_the_limits_and_nonfinite_rows_get_hover():
    cfg = EnvConfig(n=3, action_mode="physical")
    task = HoverTask(cfg, 3)
    task.reset(seeds=[1, 2, 3])
    # a wild state: large offsets and rates, so everything saturates
    task.S[0, 0:3] += [1.5, -1.0, 0.8]
    task.S[0, 18 + 15:18 + 18] = [20.0, -20.0, 10.0]
    task.S[2, 5] = np.nan
    pol = GeometricController(cfg)
    a = pol.physical_inputs(task)
    assert np.all(np.isfinite(a))
    assert np.all(a[..., 0] >= 0) and np.all(a[..., 0] <= cfg.thrust_limit)
    assert np.all(np.abs(a[..., 1:]) <= cfg.moment_limits + 1e-12)
    assert np.allclose(a[2, :, 0], cfg.hover_thrusts) and np.all(a[2, :, 1:] == 0)
    # normalized mode too (physical_to_normalized raises on non-finite input)
    ncfg = cfg.replace(action_mode="normalized")
    ntask = HoverTask(ncfg, 3)
    ntask.S[...] = task.S
    assert np.all(np.isfinite(GeometricController(ncfg).act_task(ntask)))


def test_calling_twice_in_one_step_is_harmless():
    cfg = EnvConfig(n=3, action_mode="physical")
    task = HoverTask(cfg, 2)
    task.reset(seeds=[5, 6])
    pol = GeometricController(cfg)
    for _ in range(5):
        a = pol.act_task(task)
        assert np.array_equal(a, pol.act_task(task))
        task.step(a)


# ----------------------------------------------------------------------------- closed loop
def test_evaluation_protocol_subset_n3():
    """20 of the protocol's 100 episodes (the full 100 are in the slow test and the docs)."""
    cfg = EnvConfig()
    r = evaluate(GeometricController(cfg), cfg, episodes=20)
    assert r["success_rate"] == 1.0, r["terminations"]
    assert r["terminations"] == {"time_limit": 20}
    assert r["mean_final_position_error"] < 1e-3


@pytest.mark.parametrize("n", [2, 4, 6])
def test_stabilises_other_team_sizes(n):
    """The paper's example with n quads, from the protocol's perturbation distribution:
    a few seeded episodes (the first of the protocol's seeds), all succeed."""
    cfg = EnvConfig(n=n)
    r = evaluate(GeometricController(cfg), cfg, episodes=4)
    assert r["success_rate"] == 1.0, r["terminations"]


def _step_response(setpoints, seconds=8.0):
    """From the exact hover at the origin, move the setpoint at t = 0; error traces (B, T)."""
    cfg = EnvConfig(n=3, action_mode="physical", episode_seconds=seconds)
    B = len(setpoints)
    task = HoverTask(cfg, B)
    task.reset(perturb=False)
    pol = GeometricController(cfg)
    pol.set_setpoint(np.array(setpoints, dtype=float))
    sp = np.array(setpoints, dtype=float)
    err, Tmin = [], np.inf
    for _ in range(cfg.max_steps):
        terminated, _ = task.step(pol.act_task(task))
        assert not np.any(terminated), [REASONS[c] for c in task.code]
        err.append(np.linalg.norm(task.S[:, :3] - sp, axis=1))
        Tmin = min(Tmin, task.tensions.min())
    return np.array(err).T, Tmin, cfg.control_hz


def test_one_metre_setpoint_steps_settle_within_6_s():
    """Horizontal (x and y) and vertical (1 m up: z = -1, e3 down) steps, n = 3: within
    0.05 m in under 6 s, without terminating (the env measures from config.target, the
    origin here; a 1 m error stays inside max_position_error = 2 m)."""
    err, Tmin, hz = _step_response([(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)])
    for e in err:
        above = np.flatnonzero(e > 0.05)
        settle = (above[-1] + 1) / hz
        assert settle < 6.0
        assert e[-1] < 0.005
        assert e.max() < 1.0 + 1e-6                # no overshoot beyond the start error
    assert Tmin > 0


def test_tracks_a_slowly_moving_trajectory():
    """A 0.5 m circle in 10 s while climbing at 0.1 m/s, from hover at its start point."""
    r, w = 0.5, 2 * np.pi / 10.0

    def traj(t):
        return (np.array([r * np.cos(w * t) - r, r * np.sin(w * t), -0.1 * t]),
                np.array([-r * w * np.sin(w * t), r * w * np.cos(w * t), -0.1]),
                np.array([-r * w * w * np.cos(w * t), -r * w * w * np.sin(w * t), 0.0]))

    cfg = EnvConfig(n=3, episode_seconds=8.0)
    task = HoverTask(cfg, 1)
    task.reset(perturb=False)
    pol = GeometricController(cfg, trajectory=traj)
    err = []
    for _ in range(cfg.max_steps):
        terminated, _ = task.step(pol.act_task(task))
        assert not terminated[0]
        err.append(np.linalg.norm(task.S[0, :3] - traj(task.t[0] / cfg.control_hz)[0]))
    err = np.array(err)
    hz = int(cfg.control_hz)
    assert err[4 * hz:].max() < 0.03                  # after 4 s
    assert err[-hz:].max() < 0.005                    # over the last second


@pytest.mark.slow
def test_evaluation_protocol_100_episodes():
    cfg = EnvConfig()
    r = evaluate(GeometricController(cfg), cfg, episodes=100)
    assert r["success_rate"] >= 0.95, r["terminations"]


@pytest.mark.parametrize("mode", ["normalized", "physical"])
def test_acts_through_the_pettingzoo_and_gymnasium_envs(mode):
    """``act_parallel`` / ``act_gym`` (agents.base) drive the two envs; 3 s from a seeded
    perturbed start, both recover (the same start as the protocol's first episode)."""
    from slung_env.envs.gym_env import SlungGymEnv
    from slung_env.envs.parallel_env import parallel_env

    cfg = EnvConfig(action_mode=mode)
    pol = GeometricController(cfg)
    penv = parallel_env(config=cfg)
    penv.reset(seed=EVAL_SEED)
    pol.reset(penv.task)
    genv = SlungGymEnv(config=cfg)
    genv.reset(seed=EVAL_SEED)
    pol_g = GeometricController(cfg)
    pol_g.reset(genv.task)
    for _ in range(int(3 * cfg.control_hz)):
        _, _, term, trunc, _ = penv.step(pol.act_parallel(penv))
        assert not any(term.values()) and not any(trunc.values())
        _, _, gterm, gtrunc, _ = genv.step(pol_g.act_gym(genv))
        assert not gterm and not gtrunc
    for task in (penv.task, genv.task):
        assert np.linalg.norm(task.S[0, :3] - np.asarray(cfg.target)) < 0.1
    penv.close()
    genv.close()
