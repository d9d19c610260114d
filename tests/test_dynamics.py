"""Physics acceptance tests of the kernel (shared/spec/physics.md).

Every check here compares the kernel with something computed independently of it (the
static balance solved with numpy/scipy, Newton-Euler equations written out in numpy, a
numpy energy function, finite differences, a second run with a different g, ...). No
expected value is a recorded output of our own code.

Conventions: e3 points DOWN, gravity is +g e3, q_i points from quad i to its attachment
point, u_i = -f_i R_i e3.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from agents.constant_thrust import hover_check
from slung_env.physics import dynamics as dyn
from slung_env.physics import kernel
from slung_env.physics.dynamics import SlungState
from slung_env.params import SystemParams, box_inertia

E3 = np.array([0.0, 0.0, 1.0])


# ============================================================================ helpers
def hat(a):
    a = np.asarray(a)
    H = np.zeros(a.shape[:-1] + (3, 3))
    H[..., 0, 1], H[..., 0, 2] = -a[..., 2], a[..., 1]
    H[..., 1, 0], H[..., 1, 2] = a[..., 2], -a[..., 0]
    H[..., 2, 0], H[..., 2, 1] = -a[..., 1], a[..., 0]
    return H


def random_state(params: SystemParams, rng, batch: int | None = None, rate: float = 1.0,
                 speed: float = 1.0) -> SlungState:
    """A random state far from hover: random attitudes (uniform on SO(3)), random unit q,
    omega perpendicular to q, rates ~ N(0, rate^2) rad/s, v0 ~ N(0, speed^2) m/s."""
    n = params.n
    B = 1 if batch is None else batch
    q = rng.normal(size=(B, n, 3))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    om = rate * rng.normal(size=(B, n, 3))
    om -= np.sum(om * q, axis=-1, keepdims=True) * q
    R0 = Rotation.random(B, random_state=rng).as_matrix()
    R = Rotation.random(B * n, random_state=rng).as_matrix().reshape(B, n, 3, 3)
    st = SlungState(rng.normal(size=(B, 3)), speed * rng.normal(size=(B, 3)), R0,
                    rate * rng.normal(size=(B, 3)), q, om, R, rate * rng.normal(size=(B, n, 3)))
    return st if batch is not None else st[0]


def physical(J: np.ndarray) -> np.ndarray:
    """The nearest inertia (same principal axes) a rigid body can have: the largest
    principal moment lowered to the sum of the other two where it exceeds it."""
    lam, Q = np.linalg.eigh(J)
    lam[..., 2] = np.minimum(lam[..., 2], lam[..., 0] + lam[..., 1])
    return np.einsum("...ij,...j,...kj->...ik", Q, lam, Q)


def random_params(rng, n: int) -> SystemParams:
    """Unequal masses, lengths, full (non-diagonal) physical inertias, an arbitrary
    layout."""
    A0 = rng.normal(size=(3, 3))
    J0 = physical(box_inertia(rng.uniform(0.5, 3.0), rng.uniform(0.2, 1.5, 3)) + 0.01 * A0 @ A0.T)
    A = rng.normal(size=(n, 3, 3))
    J = physical(0.02 * np.eye(3) + 0.02 * np.einsum("nij,nkj->nik", A, A))
    return SystemParams(float(rng.uniform(0.5, 3.0)), J0, rng.uniform(-0.6, 0.6, (n, 3)),
                        rng.uniform(0.3, 1.5, n), J, rng.uniform(0.5, 2.0, n), g=9.81)


def random_inputs(params: SystemParams, rng, batch: int | None = None, fmax: float = 2.0,
                  Mmax: float = 0.1):
    B = () if batch is None else (batch,)
    f = rng.uniform(0.0, fmax, B + (params.n,)) * params.total_mass * params.g / params.n
    M = rng.uniform(-Mmax, Mmax, B + (params.n, 3))
    return f, M


def packed_inputs(f, M) -> np.ndarray:
    f = np.atleast_2d(f)
    M = np.asarray(M).reshape(f.shape + (3,))
    return np.ascontiguousarray(np.concatenate([f[..., None], M], axis=-1))


def numpy_energy(p: SystemParams, st: SlungState) -> np.ndarray:
    """Total energy written out from the spec (independent of the kernel)."""
    R0, Om0, q, om = st.R0, st.Omega0, st.q, st.omega
    xi = st.x0[..., None, :] + np.einsum("...ij,nj->...ni", R0, p.rho) - p.l[:, None] * q
    vi = (st.v0[..., None, :] + np.einsum("...ij,...nj->...ni", R0, np.cross(Om0[..., None, :], p.rho))
          - p.l[:, None] * np.cross(om, q))
    E = 0.5 * p.m0 * np.sum(st.v0 ** 2, -1) + 0.5 * np.einsum("...i,ij,...j->...", Om0, p.J0, Om0)
    E = E + np.sum(0.5 * p.m * np.sum(vi ** 2, -1)
                   + 0.5 * np.einsum("...ni,nij,...nj->...n", st.Omega, p.J, st.Omega), -1)
    return E - p.g * (p.m0 * st.x0[..., 2] + np.sum(p.m * xi[..., 2], -1))


def kinetic(p: SystemParams, st: SlungState) -> np.ndarray:
    return numpy_energy(p, st) - numpy_energy(p, _with_zero_rates(st))


def _with_zero_rates(st: SlungState) -> SlungState:
    s = st.copy()
    for k in ("v0", "Omega0", "omega", "Omega"):
        getattr(s, k)[...] = 0.0
    return s


# ============================================================================ 1. equilibrium
@pytest.mark.parametrize("n", range(1, 17))
def test_hover_equilibrium_paper_layout(n):
    p = SystemParams.paper_example(n)
    res = hover_check(p)                                   # 10 s at dt = 0.005
    assert res.duration == 10.0 and res.dt == 0.005 == dyn.DEFAULT_DT
    assert res.states.shape == (2001, p.state_dim)
    assert res.passed, res.report()
    for k in ("payload_position", "payload_attitude", "link_direction", "quad_attitude"):
        assert res.max_drift[k] < 1e-10, res.report()
    # symmetric layout, equal masses: the thrusts are the equal share of the total weight
    np.testing.assert_allclose(dyn.hover_thrusts(p), p.total_mass * p.g / n, rtol=1e-13)
    # and every derivative is zero there (up to rounding of the layout's trigonometry)
    d = dyn.derivatives(p, dyn.hover_state(p), dyn.hover_thrusts(p), np.zeros((n, 3)))
    assert np.max(np.abs(d.data)) < 1e-13


def _asymmetric(n, shift=(0.05, -0.03)):
    p = SystemParams.paper_example(n)
    rho = np.array(p.rho)
    rho[0, :2] += shift                                   # one attachment point moved
    return p.replace(rho=rho)


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_hover_check_can_fail_asymmetric_layout_equal_thrusts(n):
    p = _asymmetric(n, shift=(0.05, 0.0) if n == 2 else (0.05, -0.03))
    f_equal = np.full(n, p.total_mass * p.g / n)
    bad = hover_check(p, f=f_equal)
    assert not bad.passed, bad.report()
    # not a marginal failure: the payload tips visibly within 10 s
    assert bad.max_drift["payload_attitude"] > 1e-3, bad.report()
    # a real allocation for the same layout holds it
    f = dyn.hover_thrusts(p)
    assert not np.allclose(f, f_equal)
    good = hover_check(p)
    assert good.passed, good.report()


def test_hover_check_is_sensitive():
    # a thrust error of 1e-8 relative must already be visible over 10 s
    p = SystemParams.paper_example(3)
    res = hover_check(p, f=dyn.hover_thrusts(p) * (1 + 1e-8))
    assert not res.passed
    # a = 1e-8 f_tot / M ~ 1e-7 m/s^2 -> 1/2 a t^2 ~ 5e-6 m over 10 s
    assert 1e-6 < res.max_drift["payload_position"] < 1e-5


def _balance(p: SystemParams, f: np.ndarray):
    T = f - p.m * p.g
    W = p.m0 * p.g
    return T, abs(T.sum() - W) / W, np.abs(T @ p.rho[:, :2]).max() / (W * np.abs(p.rho).max())


def _hull_layout(rng, n):
    """n random points around the origin with angular gaps < pi (origin inside the hull)."""
    while True:
        th = np.sort(rng.uniform(0, 2 * np.pi, n))
        gaps = np.diff(np.concatenate([th, th[:1] + 2 * np.pi]))
        if gaps.max() < 0.9 * np.pi:
            break
    r = rng.uniform(0.1, 0.7, n)
    return np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(-0.3, 0.1, n)], axis=1)


def _min_norm_by_enumeration(A, b):
    """Exact argmin |x| s.t. A x = b, x >= 0 by enumerating supports (small n only).

    KKT: on the optimum's support S, x_S is the least-norm solution of A_S x_S = b; every
    feasible candidate of this form is a feasible point, so the smallest is the optimum.
    """
    k, n = A.shape
    best = None
    for size in range(1, n + 1):
        for S in itertools.combinations(range(n), size):
            S = list(S)
            xs = np.linalg.lstsq(A[:, S], b, rcond=None)[0]
            if np.abs(A[:, S] @ xs - b).max() > 1e-10 * np.abs(b).max() or xs.min() < -1e-12:
                continue
            x = np.zeros(n)
            x[S] = np.maximum(xs, 0)
            if best is None or x @ x < best @ best - 1e-15:
                best = x
    return best


def _min_norm_by_slsqp(A, b, x0):
    res = minimize(lambda x: x @ x, x0, jac=lambda x: 2 * x, method="SLSQP",
                   bounds=[(0, None)] * A.shape[1],
                   constraints=[{"type": "eq", "fun": lambda x: A @ x - b, "jac": lambda x: A}],
                   options={"ftol": 1e-15, "maxiter": 500})
    assert res.success, res.message
    return res.x


@pytest.mark.parametrize("seed", range(8))
def test_hover_thrusts_static_balance_unequal_masses(seed):
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(3, 8))
    p = SystemParams(float(rng.uniform(0.5, 3.0)), box_inertia(1.0, (1, 0.8, 0.2)),
                     _hull_layout(rng, n), rng.uniform(0.3, 1.5, n), np.diag([0.08, 0.085, 0.14]),
                     rng.uniform(0.5, 2.0, n))
    f = dyn.hover_thrusts(p)
    T, err_sum, err_moment = _balance(p, f)
    assert err_sum < 1e-12 and err_moment < 1e-12
    assert T.min() >= 0.0
    np.testing.assert_allclose(dyn.hover_tensions(p), T, rtol=0, atol=1e-12 * p.m0 * p.g)
    # minimum norm, against two independent solvers
    A = np.vstack([np.ones(n), p.rho[:, 0], p.rho[:, 1]])
    b = np.array([p.m0 * p.g, 0.0, 0.0])
    T_enum = _min_norm_by_enumeration(A, b)
    np.testing.assert_allclose(T, T_enum, rtol=0, atol=1e-9 * p.m0 * p.g)
    T_slsqp = _min_norm_by_slsqp(A, b, np.full(n, p.m0 * p.g / n))
    np.testing.assert_allclose(T, T_slsqp, rtol=0, atol=1e-6 * p.m0 * p.g)
    # and it IS an equilibrium of the dynamics (unequal masses, lengths, layout)
    res = hover_check(p, duration=2.0)
    assert res.passed, res.report()


def test_hover_thrusts_min_norm_when_pinv_goes_negative():
    xy = np.array([[0.13, 0.43], [-0.06, 0.45], [0.0, -0.07], [0.12, 0.5], [0.45, -0.04]])
    p = SystemParams.paper_example(5)
    p = p.replace(rho=np.column_stack([xy, np.full(5, -0.1)]), m=[0.5, 0.6, 0.7, 0.8, 0.9])
    A = np.vstack([np.ones(5), xy.T])
    b = np.array([p.m0 * p.g, 0.0, 0.0])
    T_pinv = np.linalg.pinv(A) @ b
    assert T_pinv.min() < -0.1                             # precondition of this case
    T = dyn.hover_tensions(p)
    assert T.min() >= 0.0
    assert np.any(T == 0.0)                                # an active bound
    assert abs(T.sum() - p.m0 * p.g) < 1e-12 * p.m0 * p.g
    assert np.abs(A[1:] @ T).max() < 1e-12 * p.m0 * p.g
    np.testing.assert_allclose(T, _min_norm_by_enumeration(A, b), rtol=0, atol=1e-9)
    np.testing.assert_allclose(T, _min_norm_by_slsqp(A, b, np.full(5, b[0] / 5)), rtol=0, atol=1e-5)
    assert T @ T > T_pinv @ T_pinv                         # the bound costs norm
    np.testing.assert_allclose(dyn.hover_thrusts(p), p.m * p.g + T, rtol=1e-15)
    assert hover_check(p, duration=2.0).passed


def test_hover_thrusts_min_norm_when_pinv_is_nonneg():
    p = _asymmetric(4, shift=(0.03, 0.02)).replace(m=[0.7, 0.8, 0.75, 0.9])
    A = np.vstack([np.ones(4), p.rho[:, 0], p.rho[:, 1]])
    b = np.array([p.m0 * p.g, 0.0, 0.0])
    T_pinv = np.linalg.pinv(A) @ b
    assert T_pinv.min() > 0.1                              # precondition
    T = dyn.hover_tensions(p)
    np.testing.assert_allclose(T, T_pinv, rtol=1e-12)
    np.testing.assert_allclose(T, _min_norm_by_slsqp(A, b, np.full(4, b[0] / 4)), rtol=1e-6)


@pytest.mark.parametrize("rho_xy", [
    [[0.2, 0.3], [0.3, -0.2], [0.5, 0.0]],                # all x > 0.1
    [[0.15, 0.0], [0.4, 0.4], [0.4, -0.4], [0.9, 0.1]],
    [[0.1, 0.0]],                                        # n = 1 off the centre of mass
])
def test_hover_thrusts_raise_outside_hull(rho_xy):
    rho_xy = np.asarray(rho_xy, dtype=float)
    n = len(rho_xy)
    p = SystemParams.paper_example(n).replace(rho=np.column_stack([rho_xy, np.full(n, -0.1)]))
    with pytest.raises(ValueError, match="convex hull"):
        dyn.hover_thrusts(p)
    with pytest.raises(ValueError, match="convex hull"):
        dyn.hover_tensions(p)


def test_hover_thrusts_on_hull_boundary():
    # the centre of mass on the segment (-0.3, 0)-(0.3, 0): feasible, third link slack
    rho_xy = np.array([[-0.3, 0.0], [0.3, 0.0], [0.0, 0.2]])
    p = SystemParams.paper_example(3).replace(rho=np.column_stack([rho_xy, np.full(3, -0.1)]))
    T = dyn.hover_tensions(p)
    W = p.m0 * p.g
    np.testing.assert_allclose(T, [W / 2, W / 2, 0.0], rtol=0, atol=1e-9 * W)


# ============================================================================ 2. energy
@pytest.mark.parametrize("n", [1, 2, 3, 5])
@pytest.mark.parametrize("kind", ["paper", "random"])
def test_energy_conserved_unforced(n, kind):
    rng = np.random.default_rng(10 * n + (kind == "random"))
    p = SystemParams.paper_example(n) if kind == "paper" else random_params(rng, n)
    B = 6
    st = random_state(p, rng, batch=B, rate=1.5)
    E0 = numpy_energy(p, st)
    np.testing.assert_allclose(dyn.energy(p, st), E0, rtol=1e-13, atol=1e-13)   # kernel == spec
    scale = np.maximum(np.abs(E0), kinetic(p, st))
    S = st.data.copy()
    U = np.zeros((B, n, 4))
    worst = 0.0
    for _ in range(10):                                   # 1 s at dt = 1e-3
        dyn.step_packed(p, S, U, 1e-3, substeps=100)
        E = numpy_energy(p, SlungState.from_array(S))
        worst = max(worst, float(np.max(np.abs(E - E0) / scale)))
    assert np.all(np.isfinite(S))
    assert worst < 1e-9, worst
    # the motion is not trivial: kinetic energy changed hands
    assert np.max(np.abs(kinetic(p, SlungState.from_array(S)) - kinetic(p, st))) > 1e-3


def test_energy_not_conserved_with_thrust():
    # negative control of the energy check: thrust does work
    rng = np.random.default_rng(3)
    p = SystemParams.paper_example(3)
    st = random_state(p, rng)
    f, M = random_inputs(p, rng)
    s1 = dyn.step(p, st, f, M, dt=1e-3, substeps=100)
    assert abs(dyn.energy(p, s1) - dyn.energy(p, st)) > 1e-2


# ============================================================================ 3. manifolds
def _assert_on_manifold(st: SlungState, tol=1e-12):
    err = dyn.constraint_errors(st)
    assert all(v < tol for v in err.values()), err
    assert np.all(np.isfinite(st.data))


@pytest.mark.parametrize("mode", ["changed_each_step", "held"])
def test_constraints_hold_after_1e4_steps(mode):
    rng = np.random.default_rng(7 if mode == "held" else 8)
    systems = [SystemParams.paper_example(3), random_params(rng, 3)]
    B = 8
    for p in systems:
        st = random_state(p, rng, batch=B, rate=1.0)
        S = st.data.copy()
        worst = {}
        if mode == "changed_each_step":
            for k in range(10_000):
                f, M = random_inputs(p, rng, batch=B, Mmax=0.05)
                dyn.step_packed(p, S, packed_inputs(f, M), dyn.DEFAULT_DT)
                if k % 1000 == 999:
                    for key, v in dyn.constraint_errors(SlungState.from_array(S)).items():
                        worst[key] = max(worst.get(key, 0.0), v)
        else:                                              # held for 0.5 s, 100 times
            for _ in range(100):
                f, M = random_inputs(p, rng, batch=B, Mmax=0.005)
                dyn.step_packed(p, S, packed_inputs(f, M), dyn.DEFAULT_DT, substeps=100)
                for key, v in dyn.constraint_errors(SlungState.from_array(S)).items():
                    worst[key] = max(worst.get(key, 0.0), v)
        assert all(v < 1e-12 for v in worst.values()), worst
        _assert_on_manifold(SlungState.from_array(S))
        # it really moved far from the start
        assert np.max(np.abs(S - st.data)) > 1.0


def test_step_projects_off_manifold_input():
    # a state slightly off the manifold comes back onto it after one step
    rng = np.random.default_rng(9)
    p = SystemParams.paper_example(4)
    st = random_state(p, rng, batch=4)
    st.R0[...] += 1e-6 * rng.normal(size=st.R0.shape)
    st.R[...] += 1e-6 * rng.normal(size=st.R.shape)
    st.q[...] *= 1 + 1e-6
    st.omega[...] += 1e-6 * st.q
    assert dyn.constraint_errors(st)["R0_orthogonality"] > 1e-7
    _assert_on_manifold(dyn.step(p, st, *random_inputs(p, rng, batch=4)))


# ============================================================================ 4. Newton
def _newton_residuals(p: SystemParams, st: SlungState, f, M):
    """Residuals of Newton-Euler on each body, with T from ``tensions`` and the
    accelerations from ``derivatives`` (xdd_i by rigid-body kinematics, written here)."""
    d = dyn.derivatives(p, st, f, M)
    T = dyn.tensions(p, st, f, M)
    g = p.g
    R0, Om0, q, om, R, Om = st.R0, st.Omega0, st.q, st.omega, st.R, st.Omega
    xdd0, dOm0, dom, dOm = d.v0, d.Omega0, d.omega, d.Omega
    rho, l, m = p.rho, p.l[:, None], p.m[:, None]
    K = hat(dOm0) + hat(Om0) @ hat(Om0)
    xdd = (xdd0[..., None, :] + np.einsum("...ij,...jk,nk->...ni", R0, K, rho)
           - l * (np.cross(dom, q) + np.cross(om, np.cross(om, q))))
    u = -f[..., None] * R[..., :, 2]                      # -f R e3
    res = {}
    scale_q = m * g + np.abs(f[..., None]) + np.abs(T[..., None])
    res["quad_translation"] = (m * xdd - (m * g * E3 + u + T[..., None] * q)) / scale_q
    W = p.m0 * g + np.sum(np.abs(T), -1)
    res["payload_translation"] = (p.m0 * xdd0 - p.m0 * g * E3 + np.sum(T[..., None] * q, -2)) / W[..., None]
    torque = np.sum(np.cross(rho, np.einsum("...ji,...nj->...ni", R0, -T[..., None] * q)), -2)
    lhs = np.einsum("ij,...j->...i", p.J0, dOm0) + np.cross(Om0, np.einsum("ij,...j->...i", p.J0, Om0))
    res["payload_rotation"] = (lhs - torque) / (W[..., None] * np.abs(rho).max())
    lhs_i = np.einsum("nij,...nj->...ni", p.J, dOm) + np.cross(Om, np.einsum("nij,...nj->...ni", p.J, Om))
    res["quad_rotation"] = (lhs_i - M) / (np.abs(M).max() + np.abs(lhs_i).max() + 1e-300)
    # kinematics and the link constraint
    res["dx0"] = d.x0 - st.v0
    res["dR0"] = d.R0 - R0 @ hat(Om0)
    res["dq"] = d.q - np.cross(om, q)
    res["dR"] = d.R - R @ hat(Om)
    res["q_dot_domega"] = np.sum(q * dom, -1)
    return res, d, T, xdd


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_newton_euler_on_every_body(n):
    rng = np.random.default_rng(40 + n)
    for p in (SystemParams.paper_example(n), random_params(rng, n)):
        B = 16
        st = random_state(p, rng, batch=B, rate=2.0)
        f, M = random_inputs(p, rng, batch=B, Mmax=0.5)
        res, d, T, _ = _newton_residuals(p, st, f, M)
        worst = {k: float(np.max(np.abs(v))) for k, v in res.items()}
        assert all(v < 1e-12 for v in worst.values()), worst
        # the tensions do not depend on M (it only turns the quads)
        np.testing.assert_array_equal(dyn.tensions(p, st, f), T)
        # the test is not vacuous: large accelerations and tensions of both signs occur
        assert np.max(np.abs(d.omega)) > 1.0 and np.max(np.abs(T)) > 1.0


def test_newton_residuals_detect_a_wrong_tension():
    # negative control: perturbing T by 1e-6 relative must show in the residuals
    rng = np.random.default_rng(5)
    p = random_params(rng, 3)
    st = random_state(p, rng, batch=4)
    f, M = random_inputs(p, rng, batch=4)
    res, d, T, xdd = _newton_residuals(p, st, f, M)
    T2 = T * (1 + 1e-6)
    r = p.m[:, None] * xdd - (p.m[:, None] * p.g * E3 - f[..., None] * st.R[..., :, 2] + T2[..., None] * st.q)
    assert np.max(np.abs(r)) > 1e-7


@pytest.mark.parametrize("n", [1, 3, 5])
def test_quad_acceleration_by_finite_difference(n):
    """Central difference of the quad velocities over two tiny RK4 steps (independent of
    the derivatives) against Newton's law at the middle state."""
    rng = np.random.default_rng(60 + n)
    p = random_params(rng, n)
    B = 8
    h = 1e-4
    s0 = random_state(p, rng, batch=B, rate=2.0)
    f, M = random_inputs(p, rng, batch=B, Mmax=0.5)
    s1 = dyn.step(p, s0, f, M, dt=h)
    s2 = dyn.step(p, s1, f, M, dt=h)
    _, v0q = dyn.quad_positions_velocities(p, s0)
    x1q, _ = dyn.quad_positions_velocities(p, s1)
    _, v2q = dyn.quad_positions_velocities(p, s2)
    acc_fd = (v2q - v0q) / (2 * h)
    T = dyn.tensions(p, s1, f, M)
    acc_newton = p.g * E3 + (-f[..., None] * s1.R[..., :, 2] + T[..., None] * s1.q) / p.m[:, None]
    scale = np.max(np.abs(acc_newton), axis=-1, keepdims=True) + p.g
    assert np.max(np.abs(acc_fd - acc_newton) / scale) < 1e-6
    # payload, likewise
    acc0_fd = (s2.v0 - s0.v0) / (2 * h)
    acc0 = p.g * E3 - np.sum(T[..., None] * s1.q, -2) / p.m0
    assert np.max(np.abs(acc0_fd - acc0)) / (np.max(np.abs(acc0)) + p.g) < 1e-6
    # quad positions are x0 + R0 rho - l q (written out here)
    x1 = s1.x0[:, None, :] + np.einsum("bij,nj->bni", s1.R0, p.rho) - p.l[:, None] * s1.q
    np.testing.assert_allclose(x1q, x1, rtol=0, atol=1e-14)
    # and the quad velocities are the time derivative of the positions
    xq0, _ = dyn.quad_positions_velocities(p, s0)
    xq2, _ = dyn.quad_positions_velocities(p, s2)
    _, v1q = dyn.quad_positions_velocities(p, s1)
    np.testing.assert_allclose((xq2 - xq0) / (2 * h), v1q, rtol=0, atol=1e-6)


# ============================================================================ 5. free fall
@pytest.mark.parametrize("n", [1, 3, 5])
def test_free_fall_no_relative_motion(n):
    rng = np.random.default_rng(70 + n)
    p = random_params(rng, n)
    B = 8
    st = random_state(p, rng, batch=B)
    st.Omega0[...] = 0.0
    st.omega[...] = 0.0
    st.Omega[...] = 0.0                                   # v0 arbitrary: uniform translation
    f = np.zeros((B, n))
    M = np.zeros((B, n, 3))
    d = dyn.derivatives(p, st, f, M)
    np.testing.assert_allclose(d.v0, np.broadcast_to(p.g * E3, (B, 3)), rtol=0, atol=1e-13)
    for k in ("R0", "Omega0", "q", "omega", "R", "Omega"):
        assert np.max(np.abs(getattr(d, k))) < 1e-13, k
    np.testing.assert_array_equal(d.x0, st.v0)
    assert np.max(np.abs(dyn.tensions(p, st, f, M))) < 1e-12
    # the quads fall with g too (finite difference of their velocities)
    s1 = dyn.step(p, st, f, M, dt=0.01)
    _, v0q = dyn.quad_positions_velocities(p, st)
    _, v1q = dyn.quad_positions_velocities(p, s1)
    np.testing.assert_allclose((v1q - v0q) / 0.01, np.broadcast_to(p.g * E3, (B, n, 3)), atol=1e-9)
    # spinning quads (Omega_i != 0) do not load the links
    st.Omega[...] = rng.normal(size=st.Omega.shape)
    assert np.max(np.abs(dyn.tensions(p, st, f, M))) < 1e-12


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_relative_motion_independent_of_gravity(n):
    rng = np.random.default_rng(80 + n)
    p = random_params(rng, n)
    B = 4
    st = random_state(p, rng, batch=B, rate=2.0)
    f = np.zeros((B, n))
    M = np.zeros((B, n, 3))
    t = 1.0
    out = {}
    for g in (9.81, 1.0, 25.0):
        pg = p.replace(g=g)
        S = st.data.copy()
        dyn.step_packed(pg, S, np.zeros((B, n, 4)), 1e-3, substeps=1000)
        s = SlungState.from_array(S)
        s.x0[...] -= 0.5 * g * t * t * E3                 # remove the free fall
        s.v0[...] -= g * t * E3
        out[g] = (S, dyn.tensions(pg, s, f, M))
    ref, Tref = out[9.81]
    for g in (1.0, 25.0):
        S, T = out[g]
        np.testing.assert_allclose(S, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))
        np.testing.assert_allclose(T, Tref, rtol=0, atol=1e-9 * (1 + np.abs(Tref).max()))
    # non-trivial relative motion happened
    assert np.max(np.abs(SlungState.from_array(ref).q - st.q)) > 0.1


# ============================================================================ 6. batching
def _rows_equal(batched, rows):
    return all(np.array_equal(batched[b], rows[b]) for b in range(len(rows)))


@pytest.mark.parametrize("n", [1, 3, 5])
def test_batched_equals_unbatched_bitwise(n):
    rng = np.random.default_rng(90 + n)
    p = random_params(rng, n)
    B = 7
    st = random_state(p, rng, batch=B, rate=2.0)
    f, M = random_inputs(p, rng, batch=B)
    one = [st[b].copy() for b in range(B)]
    # step (with substeps)
    sb = dyn.step(p, st, f, M, dt=0.005, substeps=3)
    assert _rows_equal(sb.data, [dyn.step(p, one[b], f[b], M[b], 0.005, 3).data for b in range(B)])
    # derivatives
    db = dyn.derivatives(p, st, f, M)
    assert _rows_equal(db.data, [dyn.derivatives(p, one[b], f[b], M[b]).data for b in range(B)])
    # tensions
    Tb = dyn.tensions(p, st, f, M)
    assert Tb.shape == (B, n)
    assert _rows_equal(Tb, [dyn.tensions(p, one[b], f[b], M[b]) for b in range(B)])
    # energy
    Eb = dyn.energy(p, st)
    assert Eb.shape == (B,)
    assert all(Eb[b] == dyn.energy(p, one[b]) for b in range(B))
    # quad positions / velocities
    Xb, Vb = dyn.quad_positions_velocities(p, st)
    for b in range(B):
        X, V = dyn.quad_positions_velocities(p, one[b])
        assert np.array_equal(Xb[b], X) and np.array_equal(Vb[b], V)
    np.testing.assert_array_equal(dyn.quad_positions(p, st), Xb)
    # the input state was not modified
    assert _rows_equal(st.data, [o.data for o in one])


@pytest.mark.parametrize("which", ["serial", "parallel"])
def test_step_packed_serial_and_parallel_paths_bitwise(which, monkeypatch):
    rng = np.random.default_rng(95)
    p = random_params(rng, 3)
    PMB = dyn.PARALLEL_MIN_BATCH
    B = PMB - 1 if which == "serial" else PMB + 37
    st = random_state(p, rng, batch=B, rate=2.0)
    f, M = random_inputs(p, rng, batch=B)
    U = packed_inputs(f, M)
    calls = {"serial": 0, "parallel": 0}

    def spy(name, path):
        real = getattr(kernel, name)

        def counted(*a):
            calls[path] += 1
            return real(*a)
        monkeypatch.setattr(kernel, name, counted)

    spy("step_serial", "serial")
    spy("step_serial_rows", "serial")                      # B <= ROW_TAIL: rows only
    spy("step_parallel", "parallel")
    S = st.data.copy()
    dyn.step_packed(p, S, U, 0.005, substeps=4)
    assert calls[which] == 1 and calls["serial" if which == "parallel" else "parallel"] == 0
    calls["serial"] = 0
    for b in range(B):                                     # one row at a time (serial path)
        s = st.data[b:b + 1].copy()
        dyn.step_packed(p, s, U[b:b + 1].copy(), 0.005, substeps=4)
        assert np.array_equal(s[0], S[b]), b
    assert calls["serial"] == B
    # and the high-level API agrees with the packed one
    assert np.array_equal(dyn.step(p, st, f, M, 0.005, substeps=4).data, S)


def test_parallel_kernel_equals_serial_kernel_large_batch():
    rng = np.random.default_rng(96)
    p = SystemParams.paper_example(3)
    B = 3001                                               # not a multiple of the chunks
    st = random_state(p, rng, batch=B, rate=2.0)
    U = packed_inputs(*random_inputs(p, rng, batch=B))
    P = kernel.pack_params(p)[None]
    cab = kernel.link_arg_of(P)                            # as dynamics.advance picks it
    S1 = st.data.copy()
    S2 = st.data.copy()
    kernel.step_serial(S1, U, P, 0.005, 2, cab=cab)
    for nchunks in (1, 7, 64):
        S2[...] = st.data
        kernel.step_parallel(S2, U, P, 0.005, 2, nchunks, cab=cab)
        assert np.array_equal(S1, S2), nchunks


def test_unbatched_step_is_the_batched_step_bitwise():
    """``step`` of an unbatched state takes its own one-call path; it must give the batch
    path's numbers exactly, return a new state, and name a wrong input."""
    rng = np.random.default_rng(97)
    for n in (1, 3, 6):
        p = random_params(rng, n)
        st = random_state(p, rng, rate=2.0)
        f, M = random_inputs(p, rng)
        one = dyn.step(p, st, f, M, 0.004, substeps=3)
        batch = dyn.step(p, SlungState.from_array(st.data[None]), f[None], M[None], 0.004,
                         substeps=3)
        assert one.data.shape == st.data.shape and not np.shares_memory(one.data, st.data)
        assert np.array_equal(one.data, batch.data[0])
        with pytest.raises(ValueError, match="f must have shape"):
            dyn.step(p, st, f[:-1], M, 0.004)
        with pytest.raises(ValueError, match="M must have shape"):
            dyn.step(p, st, f, M[..., :2], 0.004)
