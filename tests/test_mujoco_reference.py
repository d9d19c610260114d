"""Our kernel against an independent MuJoCo multibody model (tests/mujoco_model.py).

First the reference model itself is checked (state mapping and MuJoCo's velocity
conventions, energy conservation, free fall, hover), then trajectories from random,
far-from-hover states under random constant inputs are compared over 1 s.

Modelling difference: MuJoCo's links carry a tiny mass (``mujoco_model.LINK_MASS`` kg at
the attachment point, isotropic inertia ``LINK_INERTIA`` kg m^2). Its effect on these
trajectories is measured here (``test_link_mass_effect_is_negligible``): linear in the
link mass, about 1e-8 at the default 1e-10 kg, far below the 1e-4 required.
"""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from scipy.spatial.transform import Rotation  # noqa: E402

from slung_env.physics import dynamics as dyn
from slung_env.physics.dynamics import SlungState, rotation_angle, vector_angle  # noqa: E402
from slung_env.params import SystemParams, box_inertia  # noqa: E402
from tests import mujoco_model as mm  # noqa: E402  (tests/ helper)

E3 = np.array([0.0, 0.0, 1.0])
XBODY = mujoco.mjtObj.mjOBJ_XBODY   # the body frame (mjOBJ_BODY is the principal-axes frame)
DURATION = 1.0
SAMPLE = 0.01          # compare every 10 ms
TOL = 1e-4


# ----------------------------------------------------------------------------- helpers
def far_state(p: SystemParams, rng, rate: float = 1.0) -> SlungState:
    """Random attitudes, random link directions (quads also below the payload), rates."""
    n = p.n
    q = rng.normal(size=(n, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    om = rate * rng.normal(size=(n, 3))
    om -= np.sum(om * q, axis=1, keepdims=True) * q
    return SlungState(rng.normal(size=3), rng.normal(size=3), Rotation.random(random_state=rng).as_matrix(),
                      rate * rng.normal(size=3), q, om, Rotation.random(n, random_state=rng).as_matrix(),
                      rate * rng.normal(size=(n, 3)))


def random_inputs(p: SystemParams, rng):
    f = rng.uniform(0.0, 2.0, p.n) * p.total_mass * p.g / p.n
    M = rng.uniform(-0.05, 0.05, (p.n, 3))
    return f, M


def unequal_params(rng, n: int) -> SystemParams:
    """Unequal masses and lengths, an arbitrary layout, full (rotated box) inertias."""
    def rotated_box(m, lo, hi):
        Q = Rotation.random(random_state=rng).as_matrix()
        return Q @ box_inertia(m, rng.uniform(lo, hi, 3)) @ Q.T
    m = rng.uniform(0.5, 1.0, n)
    # inertias of the paper's scale (payload ~0.1, quads ~0.08 kg m^2)
    return SystemParams(1.5, rotated_box(1.5, 0.5, 1.2), rng.uniform(-0.5, 0.5, (n, 3)), m,
                        np.stack([rotated_box(mi, 0.7, 1.3) for mi in m]), rng.uniform(0.7, 1.3, n))


def ours(p, s: SlungState, f, M, dt, duration=DURATION, sample=SAMPLE):
    S = s.data[None].copy()
    U = np.zeros((1, p.n, 4))
    U[0, :, 0] = f
    U[0, :, 1:] = M
    K = int(round(duration / sample))
    sub = int(round(sample / dt))
    assert abs(sub * dt - sample) < 1e-12
    out = np.empty((K + 1, p.state_dim))
    out[0] = S[0]
    for k in range(K):
        dyn.step_packed(p, S, U, dt, sub)
        out[k + 1] = S[0]
    return out


CONFIG = ("x0", "R0", "q", "R")
RATES = ("v0", "Omega0", "omega", "Omega")


def errors(A, B) -> dict:
    """Max over time (and quads) of the difference of two packed trajectories:
    positions m, attitudes / link directions rad, velocities m/s and rad/s."""
    a, b = SlungState.from_array(A), SlungState.from_array(B)
    return {
        "x0": float(np.max(np.linalg.norm(a.x0 - b.x0, axis=-1))),
        "R0": float(np.max(rotation_angle(a.R0, b.R0))),
        "q": float(np.max(vector_angle(a.q, b.q))),
        "R": float(np.max(rotation_angle(a.R, b.R))),
        "v0": float(np.max(np.linalg.norm(a.v0 - b.v0, axis=-1))),
        "Omega0": float(np.max(np.linalg.norm(a.Omega0 - b.Omega0, axis=-1))),
        "omega": float(np.max(np.linalg.norm(a.omega - b.omega, axis=-1))),
        "Omega": float(np.max(np.linalg.norm(a.Omega - b.Omega, axis=-1))),
    }


def _fmt(e: dict) -> str:
    return " ".join(f"{k}={v:.1e}" for k, v in e.items())


# ----------------------------------------------------------------------------- the model
@pytest.mark.parametrize("n", [1, 3, 5])
def test_state_mapping_and_mujoco_conventions(n):
    """set_state / get_state round trip, and MuJoCo's own body kinematics (positions and
    velocities of every body, from mj_forward / mj_objectVelocity) match ours."""
    rng = np.random.default_rng(n)
    p = unequal_params(rng, n)
    ref = mm.build(p)
    for _ in range(3):
        s = far_state(p, rng, rate=2.0)
        mm.set_state(ref, s)
        back, spin = mm.get_state(ref)
        np.testing.assert_allclose(back.data, s.data, rtol=0, atol=1e-13)
        assert np.max(np.abs(spin)) < 1e-13
        d = ref.data
        vel = np.zeros(6)
        # payload: origin at x0, frame R0; body-frame angular velocity is Omega0
        np.testing.assert_allclose(d.xpos[ref.payload], s.x0, atol=1e-14)
        np.testing.assert_allclose(d.xmat[ref.payload].reshape(3, 3), s.R0, atol=1e-14)
        mujoco.mj_objectVelocity(ref.model, d, XBODY, ref.payload, vel, 1)
        np.testing.assert_allclose(vel[:3], s.Omega0, atol=1e-13)
        mujoco.mj_objectVelocity(ref.model, d, XBODY, ref.payload, vel, 0)
        np.testing.assert_allclose(vel[3:], s.v0, atol=1e-13)
        # quads: positions and velocities against dynamics.quad_positions_velocities
        X, V = dyn.quad_positions_velocities(p, s)
        for i in range(n):
            np.testing.assert_allclose(d.xpos[ref.quads[i]], X[i], atol=1e-13)
            np.testing.assert_allclose(d.xpos[ref.links[i]], s.x0 + s.R0 @ p.rho[i], atol=1e-13)
            np.testing.assert_allclose(d.xmat[ref.quads[i]].reshape(3, 3), s.R[i], atol=1e-13)
            mujoco.mj_objectVelocity(ref.model, d, XBODY, ref.quads[i], vel, 0)
            np.testing.assert_allclose(vel[3:], V[i], atol=1e-12)
            mujoco.mj_objectVelocity(ref.model, d, XBODY, ref.quads[i], vel, 1)
            np.testing.assert_allclose(vel[:3], s.Omega[i], atol=1e-12)
            mujoco.mj_objectVelocity(ref.model, d, XBODY, ref.links[i], vel, 0)
            np.testing.assert_allclose(vel[:3], s.omega[i], atol=1e-12)   # link rate, no spin
            # q points from the quad to its attachment point
            np.testing.assert_allclose(d.xpos[ref.links[i]] - d.xpos[ref.quads[i]], p.l[i] * s.q[i],
                                       atol=1e-13)
        # masses and inertias as specified
        np.testing.assert_allclose(ref.model.body_subtreemass[ref.payload],
                                   p.total_mass + n * mm.LINK_MASS, rtol=1e-14)
        # energies agree up to the link mass (MuJoCo's potential is -m g.x too)
        E_mj = mm.energy(ref)
        E = dyn.energy(p, s)
        assert abs(E_mj - E) < 1e-8 * (1 + abs(E))


def test_mujoco_energy_conserved_unforced():
    rng = np.random.default_rng(11)
    p = unequal_params(rng, 3)
    ref = mm.build(p)
    s = far_state(p, rng, rate=2.0)
    mm.set_state(ref, s)
    mm.set_inputs(ref, np.zeros(3), np.zeros((3, 3)))
    E0 = mm.energy(ref)
    worst = 0.0
    for _ in range(20):
        mujoco.mj_step(ref.model, ref.data, nstep=500)
        worst = max(worst, abs(mm.energy(ref) - E0))
    assert worst < 1e-9 * max(1.0, abs(E0)), worst


def test_mujoco_free_fall_and_hover():
    rng = np.random.default_rng(12)
    p = unequal_params(rng, 3)
    ref = mm.build(p)
    # free fall from rest in a random configuration: every body falls with g
    s = far_state(p, rng, rate=0.0)
    t = 0.5
    out, _ = mm.simulate(ref, s, np.zeros(3), np.zeros((3, 3)), t, t)
    e = SlungState.from_array(out[-1])
    np.testing.assert_allclose(e.x0, s.x0 + s.v0 * t + 0.5 * p.g * t * t * E3, atol=1e-10)
    for k in ("R0", "q", "R", "Omega0", "omega", "Omega"):
        np.testing.assert_allclose(getattr(e, k), getattr(s, k), atol=1e-10)
    # hover (asymmetric layout, unequal masses): the static allocation holds MuJoCo still
    rho = np.array([[0.3, 0.1, -0.1], [-0.25, 0.3, -0.1], [-0.1, -0.35, -0.1]])
    ph = p.replace(rho=rho)
    ref = mm.build(ph)
    h = dyn.hover_state(ph)
    out, _ = mm.simulate(ref, h, dyn.hover_thrusts(ph), np.zeros((3, 3)), 1.0, 0.1)
    assert np.max(np.abs(out - h.data)) < 1e-9
    # ... and equal thrusts do not
    out, _ = mm.simulate(ref, h, np.full(3, ph.total_mass * ph.g / 3), np.zeros((3, 3)), 1.0, 0.1)
    assert np.max(np.abs(out - h.data)) > 1e-3


# ----------------------------------------------------------------------------- agreement
def _compare(p, seed):
    rng = np.random.default_rng(seed)
    s = far_state(p, rng)
    f, M = random_inputs(p, rng)
    ref = mm.build(p)
    mj, spin = mm.simulate(ref, s, f, M, DURATION, SAMPLE)
    return s, f, M, mj, spin


CASES = [(1, 0), (2, 0), (3, 0), (5, 0), (3, 1)]


@pytest.mark.parametrize("n, seed", CASES)
def test_trajectories_agree_with_mujoco(n, seed):
    p = SystemParams.paper_example(n) if seed == 0 else unequal_params(np.random.default_rng(99), n)
    s, f, M, mj, spin = _compare(p, 1000 * n + seed)
    # The links' spin about their own axes is a free DOF of MuJoCo's model (inertia
    # LINK_INERTIA, no torque): rounding excites it slightly; it carries no momentum.
    assert np.max(np.abs(spin)) < 1e-3
    e_fine = errors(ours(p, s, f, M, 1e-3), mj)
    e_default = errors(ours(p, s, f, M, dyn.DEFAULT_DT), mj)
    e_half = errors(ours(p, s, f, M, dyn.DEFAULT_DT / 2), mj)
    print(f"\n  n={n} seed={seed} dt=1e-3 : {_fmt(e_fine)}"        # shown with -s
          f"\n  n={n} seed={seed} dt=5e-3 : {_fmt(e_default)}")
    # the motion is far from hover and violent (not a trivial agreement)
    st = SlungState.from_array(mj)
    assert np.max(np.abs(st.omega)) > 2.0 and np.max(vector_angle(st.q, s.q[None])) > 0.5
    # dt = 1e-3: everything within 1e-4
    assert all(v < TOL for v in e_fine.values()), _fmt(e_fine)
    # default dt = 5e-3: configuration within 1e-4; velocities within 1e-3 (RK4 truncation
    # error of the large step in this violent motion), and it is truncation error: halving
    # the step shrinks it by close to 2^4.
    assert all(e_default[k] < TOL for k in CONFIG), _fmt(e_default)
    assert all(e_default[k] < 10 * TOL for k in RATES), _fmt(e_default)
    big = [k for k in e_default if e_default[k] > 100 * e_fine[k]]
    for k in big:
        assert e_half[k] < e_default[k] / 8, (k, e_default[k], e_half[k])


def test_link_mass_effect_is_negligible():
    """MuJoCo with 10x the link mass and inertia moves the reference by ~10x its link
    effect: measure that effect and bound it far below the tolerance."""
    p = SystemParams.paper_example(3)
    rng = np.random.default_rng(3000)
    s = far_state(p, rng)
    f, M = random_inputs(p, rng)
    a, _ = mm.simulate(mm.build(p), s, f, M, DURATION, SAMPLE)
    b, _ = mm.simulate(mm.build(p, 10 * mm.LINK_MASS, 10 * mm.LINK_INERTIA), s, f, M, DURATION, SAMPLE)
    e = errors(a, b)
    # the default model's own link effect is about e / 9
    assert max(e.values()) / 9 < 1e-6, _fmt(e)
    # our fine-step trajectory is closer to the lighter-link model
    e_ours = errors(ours(p, s, f, M, 1e-4), a)
    assert max(e_ours.values()) < max(e.values()), (_fmt(e_ours), _fmt(e))


def test_comparison_detects_a_wrong_parameter():
    """Negative control: a 1 % error in the payload mass is visible (>> 1e-4)."""
    p = SystemParams.paper_example(3)
    s, f, M, mj, _ = _compare(p, 3000)
    e = errors(ours(p.replace(m0=1.01 * p.m0), s, f, M, 1e-3), mj)
    assert max(e.values()) > 1e-3, _fmt(e)


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 8])
def test_trajectories_agree_with_mujoco_extended(n):
    """More layouts and seeds (unequal masses, lengths, full inertias): slow, run by
    benchmarks/bench_physics.py."""
    for seed in range(3):
        p = unequal_params(np.random.default_rng(500 + 10 * n + seed), n)
        s, f, M, mj, spin = _compare(p, 7000 + 10 * n + seed)
        assert np.max(np.abs(spin)) < 1e-3
        e = errors(ours(p, s, f, M, 1e-3), mj)
        print(f"\n  extended n={n} seed={seed} dt=1e-3 : {_fmt(e)}")
        assert all(v < TOL for v in e.values()), _fmt(e)
