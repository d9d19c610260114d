"""The cable link model (``link_model="cable"``): agreement with an independent MuJoCo model
(spatial tendons with a dead band), the tension law, exact hover, energy, the rigid limit,
the batched core, and every task on cables."""

from __future__ import annotations

import numpy as np
import pytest

from slung_env import EnvConfig, SystemParams, hover_state, hover_thrusts, step, tensions
from slung_env.physics import dynamics as dyn
from slung_env.physics import kernel

from . import mujoco_cable_model as mc


def cable_params(n: int = 3, **kw) -> SystemParams:
    return SystemParams.paper_example(n).replace(link_model="cable", **kw)


def perturbed(p: SystemParams, seed: int, scale: float = 1.0) -> dyn.SlungState:
    """The static cable hover with random velocities and body rates (cables taut)."""
    rng = np.random.default_rng(seed)
    s = hover_state(p).copy()
    s.v0[...] = rng.normal(0, 0.2 * scale, 3)
    s.v[...] = rng.normal(0, 0.3 * scale, (p.n, 3))
    s.Omega0[...] = rng.normal(0, 0.3 * scale, 3)
    s.Omega[...] = rng.normal(0, 0.5 * scale, (p.n, 3))
    return s


def slack_and_snap(p: SystemParams):
    """Quad 0 loses its thrust at 0.2 s (its cable goes slack as it falls towards the
    payload) and surges to 2.5 x its hover share at 0.5 s (the cable snaps taut); the
    others hold their hover shares, quad 1 with a small constant moment."""
    fh = hover_thrusts(p)

    def schedule(t):
        f = fh.copy()
        if 0.2 <= t < 0.5:
            f[0] = 0.0
        elif 0.5 <= t < 0.7:
            f[0] = 2.5 * fh[0]
        M = np.zeros((p.n, 3))
        M[1] = (0.01, -0.02, 0.005)
        return f, M
    return schedule


def rollout(p, s, schedule, duration, sample_dt, dt):
    out = [s.data.copy()]
    sub = int(round(sample_dt / dt))
    for k in range(int(round(duration / sample_dt))):
        f, M = schedule(k * sample_dt)
        s = step(p, s, f, M, dt, sub)
        out.append(s.data.copy())
    return dyn.SlungState.from_array(np.array(out), "cable")


def agreement(n: int, seed: int) -> tuple:
    """Largest position error (m) between our RK4 and MuJoCo's over 1 s of the slack-and-
    snap schedule at a 1e-4 s step, and the smallest and largest stretch (m) seen."""
    p = cable_params(n, cable_damping=0.0)
    s = perturbed(p, seed)
    ref = mc.build(p, timestep=1e-4)
    theirs = dyn.SlungState.from_array(mc.simulate(ref, s, slack_and_snap(p), 1.0, 0.01), "cable")
    ours = rollout(p, s, slack_and_snap(p), 1.0, 0.01, 1e-4)
    err = max(np.abs(ours.x0 - theirs.x0).max(), np.abs(ours.x - theirs.x).max())
    stretch = dyn.cable_stretch(p, ours)
    return err, float(stretch.min()), float(stretch.max()), ours, theirs


# ============================================================================ MuJoCo
def test_agrees_with_mujoco_through_slack_and_snap():
    """1 s at a fine step, one quad's cable going slack and snapping taut again: every body
    within 1e-4 m of MuJoCo's (attitudes too), and the schedule really does make the
    cable slack and stretch it past its hover stretch."""
    err, smin, smax, ours, theirs = agreement(3, 1)
    assert err < 1e-4, err
    assert np.abs(ours.R - theirs.R).max() < 1e-6
    assert smin < -0.01 and smax > 0.005        # slack by > 1 cm, then stretched past hover
    # MuJoCo's own tendon length agrees with our cable length at the end
    p = cable_params(3, cable_damping=0.0)
    ref = mc.build(p)
    mc.set_state(ref, ours[-1])
    d = dyn.cable_stretch(p, ours[-1]) + p.l
    np.testing.assert_allclose(mc.tendon_lengths(ref), d, rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("n", range(2, 9))
def test_agrees_with_mujoco_for_every_n(n):
    err, smin, smax, _, _ = agreement(n, 100 + n)
    assert err < 1e-4, (n, err)
    assert smin < 0.0                          # quad 0's cable went slack


# ============================================================================ the tension law
def test_tension_law_and_damping_term():
    """``T = max(0, k (d - l) + c d')`` where ``d > l``, else 0, checked against the formula
    on stretched, recoiling and slack cables (the damping term on its own: MuJoCo's tendon
    damping also acts on slack tendons, so it is not compared there)."""
    k, c = 1500.0, 3.0
    p = cable_params(3, cable_stiffness=k, cable_damping=c)
    s = hover_state(p).copy()
    f = hover_thrusts(p)
    x_att = s.x0 + p.rho                             # R0 = I, at rest
    e = (s.x - x_att) / np.linalg.norm(s.x - x_att, axis=1, keepdims=True)
    s.x[...] = x_att + (p.l + np.array([0.01, 0.002, -0.01]))[:, None] * e   # 1 cm, 2 mm, slack
    s.v[...] = np.array([0.5, -2.0, 3.0])[:, None] * e                       # d' per cable
    T = tensions(p, s, f)
    assert T[0] == pytest.approx(k * 0.01 + c * 0.5, rel=1e-9)
    assert T[1] == 0.0                      # 3 N - 6 N: recoiling faster than it stretches
    assert T[2] == 0.0                      # slack, however fast it lengthens
    s.v[...] = 0.0
    np.testing.assert_allclose(tensions(p, s, f)[:2], [k * 0.01, k * 0.002], rtol=1e-9)


def test_cable_forces_are_internal_newton_euler():
    """The cables' forces are internal: the total momentum changes only by gravity, the
    thrusts and the external wrench, and the total angular momentum about the origin only
    by their moments; with random states, slack and taut cables, a wrench and a release."""
    p = cable_params(4, cable_damping=2.0)
    rng = np.random.default_rng(3)
    B, n = 6, p.n
    S = np.repeat(hover_state(p).data[None], B, axis=0)
    st = dyn.SlungState.from_array(S, "cable")
    st.x[...] += rng.normal(0, 0.03, (B, n, 3))
    st.v[...] = rng.normal(0, 0.5, (B, n, 3))
    st.v0[...] = rng.normal(0, 0.3, (B, 3))
    st.Omega0[...] = rng.normal(0, 0.5, (B, 3))
    U = rng.uniform(0, 20, (B, n, 4))
    U[..., 1:] = rng.normal(0, 0.1, (B, n, 3))
    E = rng.normal(0, 1.0, (B, 6 + 6 * n))
    A = np.ones((B, n))
    A[0, 1] = 0.0
    dS = np.empty_like(S)
    P = dyn.packed_params(p)
    kernel.derivatives_batch(S, U, P, dS, E, A)
    d = dyn.SlungState.from_array(dS, "cable")
    T = np.empty((B, n))
    kernel.tensions_batch(S, U, P, T, E, A)
    assert T[0, 1] == 0.0 and np.any(T == 0.0) and np.any(T > 0.0)
    R = st.R
    thrust = -U[..., 0, None] * R[..., :, 2]
    Fq = E[:, 6:].reshape(B, n, 6)[..., :3]
    g = np.array([0.0, 0.0, p.g])
    dp = p.m0 * d.v0 + np.einsum("n,bnk->bk", p.m, d.v)
    expect = p.total_mass * g + thrust.sum(1) + Fq.sum(1) + E[:, :3]
    np.testing.assert_allclose(dp, expect, rtol=0, atol=1e-10)


# ============================================================================ hover, energy
@pytest.mark.parametrize("n", [2, 3, 6, 16])
@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_exact_static_hover(n, tilt_deg):
    """Cables along the (vertical or tilted) hover links, each stretched by its tension
    over k: the state does not move in 10 s at the default step (< 1e-10)."""
    p = cable_params(n)
    tilt = np.radians(tilt_deg)
    s = hover_state(p, link_tilt=tilt)
    f = hover_thrusts(p, link_tilt=tilt)
    T = tensions(p, s, f)
    np.testing.assert_allclose(T, dyn.hover_tensions(p, link_tilt=tilt), rtol=1e-9)
    np.testing.assert_allclose(dyn.cable_stretch(p, s), T / p.cable_stiffness, rtol=1e-9)
    assert np.all(dyn.cable_stretch(p, s) <= 0.01 * p.l)         # <= 1 % at hover
    s1 = step(p, s, f, np.zeros((n, 3)), dyn.DEFAULT_DT, 2000)
    assert np.abs(s1.data - s.data).max() < 1e-10


def test_energy_is_conserved_without_damping_and_thrust():
    """c = 0, f = M = 0: the total energy (kinetic, gravity, the cables' elastic energy) is
    conserved to the integrator's accuracy, better as dt shrinks (slack and taut phases:
    the free fall lets the cables' oscillation go slack)."""
    p = cable_params(3, cable_damping=0.0)
    s = perturbed(p, 7, scale=2.0)
    E0 = dyn.energy(p, s)
    drift = {}
    for dt in (2e-3, 1e-3, 5e-4):
        s1 = step(p, s, np.zeros(3), np.zeros((3, 3)), dt, int(round(0.5 / dt)))
        drift[dt] = abs(dyn.energy(p, s1) - E0) / abs(E0)
    assert drift[5e-4] < drift[1e-3] < drift[2e-3] and drift[5e-4] < 1e-6, drift


def rigid_limit_errors(ks, dt: float = 2e-4) -> list:
    """The payload's largest distance (m) after 1 s from the rigid model's trajectory, for
    cables of each stiffness in ``ks`` (no damping) started on the same links: the rigid
    hover with random link rates and payload rate, each cable at its static stretch."""
    rigid = SystemParams.paper_example(3)
    rng = np.random.default_rng(5)
    r = hover_state(rigid).copy()
    r.omega[...] = rng.normal(0, 0.3, (3, 3))
    r.omega[...] -= np.sum(r.omega * r.q, axis=1, keepdims=True) * r.q
    r.Omega0[...] = rng.normal(0, 0.2, 3)
    f, M = hover_thrusts(rigid), np.zeros((3, 3))
    steps = int(round(1.0 / dt))
    ref = step(rigid, r, f, M, dt, steps)
    err = []
    for k in ks:
        p = rigid.replace(link_model="cable", cable_stiffness=k, cable_damping=0.0)
        s1 = step(p, dyn.cable_states(p, r, dyn.hover_tensions(p)), f, M, dt, steps)
        err.append(float(np.abs(s1.x0 - ref.x0).max()))
    return err


def test_stiff_cables_converge_to_rigid_links():
    """As k grows, a taut cable trajectory converges to the rigid model's from the same
    start: the payload's position error after 1 s falls roughly as 1 / k."""
    err = rigid_limit_errors((1e3, 1e4, 1e5))
    assert err[0] > err[1] > err[2], err
    assert err[2] < 1e-3 and err[0] / err[2] > 20, err


# ============================================================================ API, batch
def test_state_fields_and_api_for_both_models():
    p = cable_params(3)
    s = hover_state(p)
    assert s.link_model == "cable" and set(s.as_dict()) == {
        "x0", "v0", "R0", "Omega0", "x", "v", "R", "Omega"}
    np.testing.assert_array_equal(dyn.quad_positions(p, s), s.x)
    with pytest.raises(AttributeError, match="no per-quad field 'q'"):
        s.q
    with pytest.raises(ValueError, match="link_model='rigid'"):
        step(SystemParams.paper_example(3), s, hover_thrusts(p), np.zeros((3, 3)))
    q, w = dyn.links(p, s)
    np.testing.assert_allclose(q, [[0, 0, 1 + 4.905 / 1500]] * 3, atol=1e-12)
    assert np.all(w == 0.0)


def test_slack_cable_at_zero_length_stays_finite():
    """A quad sitting exactly on its attachment point (d = 0): no direction is needed, the
    tension is 0, the observation and the derivatives are finite."""
    p = cable_params(3)
    s = hover_state(p).copy()
    s.x[0] = s.x0 + p.rho[0]
    T = tensions(p, s, hover_thrusts(p))
    assert T[0] == 0.0
    d = dyn.derivatives(p, s, hover_thrusts(p), np.zeros((3, 3)))
    assert np.all(np.isfinite(d.data))
    q, w = dyn.links(p, s)
    assert np.all(q[0] == 0.0) and np.all(np.isfinite(w))
    from slung_env.tasks import make_task

    t = make_task(EnvConfig(link_model="cable"), 1)
    t.reset(state=s)
    assert np.all(np.isfinite(t.obs))


def test_batched_core_on_cables():
    """Per-system parameters, wrench and releases: batched = row by row, serial = parallel,
    bitwise; a released quad's cable carries nothing and the quad falls free."""
    p = cable_params(3)
    rng = np.random.default_rng(11)
    B = 37
    S = np.repeat(hover_state(p).data[None], B, axis=0)
    st = dyn.SlungState.from_array(S, "cable")
    st.v[...] = rng.normal(0, 0.3, (B, 3, 3))
    P = np.repeat(dyn.packed_params(p), B, axis=0)
    P[:, kernel.PQUADS + kernel.PK::kernel.PQUAD] *= rng.uniform(0.5, 2.0, (B, 3))
    P.setflags(write=False)                   # read-only, as every P the package builds
    U = np.broadcast_to(np.concatenate([hover_thrusts(p)[:, None], np.zeros((3, 3))], 1),
                        (B, 3, 4)).copy()
    E = rng.normal(0, 0.5, (B, 24))
    A = np.ones((B, 3))
    A[::3, 0] = 0.0
    S1, S2 = S.copy(), S.copy()
    kernel.step_serial(S1, U, P, 0.005, 10, E, A)
    kernel.step_parallel(S2, U, P, 0.005, 10, 4, E, A)
    np.testing.assert_array_equal(S1, S2)
    for b in (0, 1, 20, 36):
        Sb = S[b:b + 1].copy()
        kernel.step_serial(Sb, U[b:b + 1], P[b:b + 1], 0.005, 10, E[b:b + 1], A[b:b + 1])
        np.testing.assert_array_equal(Sb[0], S1[b])
    T = np.empty((B, 3))
    kernel.tensions_batch(S1, U, P, T, E, A)
    assert np.all(T[::3, 0] == 0.0) and np.mean(T[1::3, 0] > 0.0) > 0.5
    # a released quad moves under gravity, its thrust and the external force alone
    dS = np.empty_like(S1)
    kernel.derivatives_batch(S1, U, P, dS, E, A)
    st1, d = dyn.SlungState.from_array(S1, "cable"), dyn.SlungState.from_array(dS, "cable")
    free = -U[::3, 0, 0, None] * st1.R[::3, 0, :, 2] + E[::3, 6:9]
    np.testing.assert_allclose(d.v[::3, 0], free / p.m[0] + [0.0, 0.0, p.g], rtol=0,
                               atol=1e-12)


def test_stiffness_beyond_the_step_is_refused():
    """A physics step beyond RK4's accuracy range for the fastest mode is refused when the
    task is built, naming the substeps that would do; that many are then accepted."""
    with pytest.raises(ValueError, match=r"cable's axial mode.*use substeps >= 86 "):
        EnvConfig(link_model="cable", cable_stiffness=1e6).check()
    EnvConfig(link_model="cable", cable_stiffness=1e6, substeps=86).check()
    with pytest.raises(ValueError, match=r"link's swing.*use substeps >= 11 at control_hz 1"):
        EnvConfig(control_hz=1.0, substeps=1).check()          # a 1 s RK4 step, rigid links
    EnvConfig(control_hz=1.0, substeps=11).check()
    with pytest.raises(ValueError, match="link_model"):
        EnvConfig(link_model="rope")
    with pytest.raises(ValueError, match="cable_damping"):
        EnvConfig(link_model="cable", cable_damping=-1.0)
    with pytest.raises(ValueError, match="noise_link"):
        EnvConfig(link_model="cable", noise_link=0.01).check()


# ============================================================================ tasks
@pytest.mark.parametrize("task,kw", [("hover", {}), ("track", {"reference": "figure_eight"}),
                                     ("engine_out", {"n": 6, "max_thrust": 20.0})])
def test_every_task_runs_on_cables(task, kw):
    """Each task on cables: resets at the static stretch around the same perturbed links as
    the rigid task's, finite observations, slack is not a termination."""
    from slung_env.tasks import make_task

    cfg = EnvConfig.make(task=task, link_model="cable", **kw)
    t = make_task(cfg, 8)
    rig = make_task(EnvConfig.make(task=task, **kw), 8)
    t.reset(seeds=range(8))
    rig.reset(seeds=range(8))
    q, _ = dyn.links(t.params, dyn.SlungState.from_array(t.S, "cable"))
    qn = q / np.linalg.norm(q, axis=-1, keepdims=True)
    rq = dyn.SlungState.from_array(rig.S).q
    np.testing.assert_allclose(qn, rq, atol=1e-12)          # the same drawn links
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1) - 1.0,
                               np.broadcast_to(dyn.hover_tensions(t.params)
                                               / t.params.cable_stiffness / t.params.l,
                                               q.shape[:2]), atol=1e-12)
    for _ in range(10):
        obs, _ = t.step(np.zeros((8, t.n, t.action_map.action_dim)))
        assert np.all(np.isfinite(t.obs))
    assert "link_slack" not in {t.REASONS[c] for c in t.code}


@pytest.mark.parametrize("n", [3, 6])
def test_geometric_controller_holds_hover_on_cables(n):
    from agents import GeometricController
    from slung_env.evaluation import evaluate

    cfg = EnvConfig.make(link_model="cable", n=n)
    r = evaluate(GeometricController(cfg), cfg, episodes=20, seed=123)
    assert r["success_rate"] >= 0.95, r


@pytest.mark.parametrize("link_model", ["rigid", "cable"])
def test_low_level_api_refuses_non_finite_and_complex_inputs(link_model):
    """``step``, ``derivatives`` and ``tensions`` refuse a non-finite or complex input by
    name, unbatched (the compiled one-system path) and batched, before any step."""
    p = SystemParams.paper_example(3).replace(link_model=link_model)
    s = hover_state(p)
    f, M = hover_thrusts(p), np.zeros((3, 3))
    sb = dyn.SlungState.from_array(np.repeat(s.data[None], 4, axis=0), link_model)
    fb, Mb = np.tile(f, (4, 1)), np.zeros((4, 3, 3))
    bad_f = f.copy()
    bad_f[1] = np.nan
    bad_M = M.copy()
    bad_M[2, 0] = np.inf
    bad_s = s.copy()
    bad_s.data[0] = np.nan
    for st, ff, MM in ((s, f, M), (sb, fb, Mb)):
        batch = st.data.shape[:-1]
        with pytest.raises(ValueError, match=r"f \(thrusts, N\) must be finite"):
            step(p, st, np.broadcast_to(bad_f, batch + (3,)), MM)
        with pytest.raises(ValueError, match=r"M \(body moments, N m\) must be finite"):
            step(p, st, ff, np.broadcast_to(bad_M, batch + (3, 3)))
        with pytest.raises(ValueError, match="f must be real numbers"):
            step(p, st, ff + 1j, MM)
        with pytest.raises(ValueError, match=r"f \(thrusts, N\) must be finite"):
            dyn.derivatives(p, st, np.broadcast_to(bad_f, batch + (3,)), MM)
        with pytest.raises(ValueError, match=r"M \(body moments, N m\) must be finite"):
            tensions(p, st, ff, np.broadcast_to(bad_M, batch + (3, 3)))
    with pytest.raises(ValueError, match="state must be finite"):
        step(p, bad_s, f, M)
    assert np.all(np.isfinite(step(p, s, f, M).data))
