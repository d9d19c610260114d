"""SystemParams / SlungState / step: validation of bad input, and the paper's numbers.

Spec: shared/spec/physics.md ("Numbers of the paper's example") and configuration.md (1).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from slung_env.physics import dynamics as dyn
from slung_env.params import G, PAPER_DIMS, PayloadParams, QuadParams, SystemParams, box_inertia


@pytest.fixture(scope="module")
def p3():
    return SystemParams.paper_example(3)


# ----------------------------------------------------------------------------- bad params
@pytest.mark.parametrize("field, value, match", [
    ("m0", 0.0, r"m0 must be > 0"),
    ("m0", -1.5, r"m0 must be > 0"),
    ("m0", math.inf, r"m0 must be finite"),
    ("m0", math.nan, r"m0 must be finite"),
    ("m0", "heavy", r"m0 must be numeric"),
    ("m", 0.0, r"^m must be > 0"),
    ("m", [0.755, -0.1, 0.755], r"^m must be > 0"),
    ("m", [0.755, math.nan, 0.755], r"^m must be finite"),
    ("l", [1.0, 0.0, 1.0], r"^l must be > 0"),
    ("l", -1.0, r"^l must be > 0"),
    ("l", [1.0, math.inf, 1.0], r"^l must be finite"),
    ("g", 0.0, r"^g must be > 0"),
    ("g", -9.81, r"^g must be > 0"),
    ("g", math.nan, r"^g must be finite"),
    ("J0", np.diag([1.0, 2.0, -3.0]), r"J0 must be positive definite"),
    ("J0", np.diag([1.0, 0.0, 3.0]), r"J0 must be positive definite"),
    ("J0", [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], r"J0 must be symmetric"),
    ("J0", np.eye(2), r"J0 must have shape \(3, 3\)"),
    ("J0", np.full((3, 3), math.nan), r"J0 must be finite"),
    ("J", np.diag([0.08, 0.08, -0.1]), r"J\[0\] must be positive definite"),
    ("J", [[0.1, 0.0, 0.2], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]], r"J\[0\] must be symmetric"),
    ("J", np.stack([np.eye(3), np.eye(3), np.diag([1.0, 1.0, 0.0])]), r"J\[2\] must be positive"),
    ("J", np.stack([np.eye(3)] * 2), r"J must have shape \(n, 3, 3\) = \(3, 3, 3\)"),
    ("J", np.ones(3), r"J must have shape \(n, 3, 3\)"),
    ("rho", np.ones((3, 2)), r"rho must have shape \(n, 3\)"),
    ("rho", np.ones(3), r"rho must have shape \(n, 3\)"),
    ("rho", np.zeros((0, 3)), r"rho must have shape \(n, 3\) with n >= 1"),
    ("rho", [[0, 0, -0.1], [0, math.nan, -0.1], [0.1, 0, -0.1]], r"rho must be finite"),
    ("m", [0.755, 0.755], r"^m must have shape \(n,\) = \(3,\)"),
    ("l", [1.0, 1.0, 1.0, 1.0], r"^l must have shape \(n,\) = \(3,\)"),
    ("m0", "1.5", r"m0 must be numeric"),
    ("m0", True, r"m0 must be numeric"),
    ("m", [0.755, 1j, 0.755], r"^m must be numeric"),
    ("J0", np.diag([1.0, 1.0, 10.0]), r"J0 is not the inertia of any rigid body.*triangle"),
    ("J", np.diag([0.01, 0.01, 0.1]), r"J\[0\] is not the inertia of any rigid body"),
    ("link_model", "rope", r"link_model must be one of \('rigid', 'cable'\)"),
    ("cable_stiffness", 0.0, r"cable_stiffness must be > 0"),
    ("cable_stiffness", [1.0, 2.0], r"cable_stiffness must be a number or have shape"),
    ("cable_damping", -0.1, r"cable_damping must be >= 0"),
    ("cable_damping", math.nan, r"cable_damping must be finite"),
])
def test_bad_params_raise_naming_the_field(p3, field, value, match):
    with pytest.raises(ValueError, match=match):
        p3.replace(**{field: value})


def test_n_mismatch_rho_vs_other_arrays(p3):
    # rho says n = 2 but the (explicit, per-quad) m, l, J arrays have 3 entries
    with pytest.raises(ValueError, match=r"to match rho"):
        p3.replace(rho=p3.rho[:2])
    with pytest.raises(ValueError, match=r"^l must have shape \(n,\) = \(2,\)"):
        p3.replace(rho=p3.rho[:2], m=p3.m[:2])
    with pytest.raises(ValueError, match=r"^J must have shape \(n, 3, 3\) = \(2, 3, 3\)"):
        p3.replace(rho=p3.rho[:2], m=p3.m[:2], l=p3.l[:2])
    ok = p3.replace(rho=p3.rho[:2], m=p3.m[:2], l=p3.l[:2], J=p3.J[:2])
    assert ok.n == 2 and ok.state_dim == 54


def test_component_dataclasses_validate():
    with pytest.raises(ValueError, match=r"m0 must be > 0"):
        PayloadParams(0.0, np.eye(3))
    with pytest.raises(ValueError, match=r"J0 must be symmetric"):
        PayloadParams(1.0, np.triu(np.ones((3, 3))))
    with pytest.raises(ValueError, match=r"^m must be > 0"):
        QuadParams(-0.755, np.eye(3))
    with pytest.raises(ValueError, match=r"^J must be positive definite"):
        QuadParams(0.755, -np.eye(3))
    with pytest.raises(ValueError, match=r"dims must be > 0"):
        box_inertia(1.0, (1.0, 0.0, 0.2))
    with pytest.raises(ValueError, match=r"mass must be > 0"):
        box_inertia(-1.0, (1.0, 0.8, 0.2))


def test_params_arrays_are_readonly_copies(p3):
    rho = np.array(p3.rho)
    p = p3.replace(rho=rho)
    rho[0, 0] = 99.0                      # the caller's array is not shared
    assert p.rho[0, 0] == p3.rho[0, 0]
    for name in ("J0", "rho", "m", "J", "l", "J0inv", "Jinv"):
        arr = getattr(p, name)
        assert arr.dtype == np.float64
        with pytest.raises(ValueError):
            arr.flat[0] = 1.0


# ----------------------------------------------------------------------------- bad state / step
def _good_fields(n, batch=()):
    q = np.zeros(batch + (n, 3))
    q[..., 2] = 1.0
    return dict(x0=np.zeros(batch + (3,)), v0=np.zeros(batch + (3,)),
                R0=np.broadcast_to(np.eye(3), batch + (3, 3)), Omega0=np.zeros(batch + (3,)),
                q=q, omega=np.zeros(batch + (n, 3)),
                R=np.broadcast_to(np.eye(3), batch + (n, 3, 3)), Omega=np.zeros(batch + (n, 3)))


@pytest.mark.parametrize("field, shape", [
    ("x0", (2,)), ("v0", (3, 1)), ("R0", (9,)), ("Omega0", (4,)),
    ("omega", (2, 3)), ("R", (3, 3)), ("Omega", (3, 2)),
])
def test_slungstate_wrong_field_shapes(field, shape):
    kw = _good_fields(3)
    kw[field] = np.zeros(shape)
    with pytest.raises(ValueError, match=rf"^{field} must have shape"):
        dyn.SlungState(**kw)


def test_slungstate_bad_q_and_batch_mismatch():
    kw = _good_fields(3)
    kw["q"] = np.zeros(3)
    with pytest.raises(ValueError, match=r"^q must have shape \(n, 3\)"):
        dyn.SlungState(**kw)
    kw = _good_fields(3, batch=(4,))
    kw["x0"] = np.zeros(3)                # unbatched x0 in a batch of 4
    with pytest.raises(ValueError, match=r"^x0 must have shape \(4, 3\)"):
        dyn.SlungState(**kw)
    assert dyn.SlungState(**_good_fields(3, batch=(4,))).batch_shape == (4,)


@pytest.mark.parametrize("D", [17, 35, 37, 18])
def test_from_array_bad_length(D):
    with pytest.raises(ValueError, match=r"18 \+ 18 n"):
        dyn.SlungState.from_array(np.zeros(D))


def test_from_array_bad_ndim():
    with pytest.raises(ValueError, match=r"1-D or 2-D"):
        dyn.SlungState.from_array(np.zeros((2, 2, 72)))


def test_state_n_vs_params_n(p3):
    s = dyn.hover_state(SystemParams.paper_example(4))
    with pytest.raises(ValueError, match=r"n=4 quads but params has n=3"):
        dyn.step(p3, s, np.zeros(4), np.zeros((4, 3)))


@pytest.mark.parametrize("dt", [0.0, -0.005, math.nan, math.inf])
def test_step_bad_dt(p3, dt):
    s = dyn.hover_state(p3)
    with pytest.raises(ValueError, match=r"^dt must be a finite number > 0"):
        dyn.step(p3, s, dyn.hover_thrusts(p3), np.zeros((3, 3)), dt=dt)


@pytest.mark.parametrize("substeps", [0, -1, 1.5])
def test_step_bad_substeps(p3, substeps):
    s = dyn.hover_state(p3)
    with pytest.raises(ValueError, match=r"^substeps must be an integer >= 1"):
        dyn.step(p3, s, dyn.hover_thrusts(p3), np.zeros((3, 3)), substeps=substeps)


@pytest.mark.parametrize("fshape, Mshape, match", [
    ((2,), (3, 3), r"^f must have shape \(3,\)"),
    ((3, 1), (3, 3), r"^f must have shape \(3,\)"),
    ((), (3, 3), r"^f must have shape \(3,\)"),
    ((3,), (3,), r"^M must have shape \(3, 3\)"),
    ((3,), (3, 2), r"^M must have shape \(3, 3\)"),
    ((3,), (4, 3), r"^M must have shape \(3, 3\)"),
])
def test_step_bad_input_shapes(p3, fshape, Mshape, match):
    s = dyn.hover_state(p3)
    for call in (lambda: dyn.step(p3, s, np.ones(fshape), np.zeros(Mshape)),
                 lambda: dyn.derivatives(p3, s, np.ones(fshape), np.zeros(Mshape))):
        with pytest.raises(ValueError, match=match):
            call()


def test_batched_input_shapes_must_match_batch(p3):
    s = dyn.SlungState.stack([dyn.hover_state(p3)] * 5)
    with pytest.raises(ValueError, match=r"^f must have shape \(5, 3\)"):
        dyn.step(p3, s, dyn.hover_thrusts(p3), np.zeros((5, 3, 3)))   # unbatched f
    with pytest.raises(ValueError, match=r"^M must have shape \(5, 3, 3\)"):
        dyn.step(p3, s, np.ones((5, 3)), np.zeros((3, 3)))


def test_step_rejects_non_state(p3):
    with pytest.raises(TypeError, match=r"SlungState"):
        dyn.step(p3, dyn.hover_state(p3).data, np.ones(3), np.zeros((3, 3)))


def test_hover_state_bad_x0(p3):
    with pytest.raises(ValueError, match=r"^x0 must be 3 finite numbers"):
        dyn.hover_state(p3, x0=(0.0, math.nan, 0.0))
    with pytest.raises(ValueError, match=r"^x0 must be 3 finite numbers"):
        dyn.hover_state(p3, x0=(0.0, 0.0))


# ----------------------------------------------------------------------------- paper numbers
def test_paper_example_values(p3):
    # spec: m0 = 1.5 kg, box 1.0 x 0.8 x 0.2 m, m_i = 0.755 kg, J_i, l_i = 1 m, g = 9.81
    assert p3.n == 3 and p3.state_dim == 72
    assert p3.m0 == 1.5 and p3.g == 9.81 == G
    assert PAPER_DIMS == (1.0, 0.8, 0.2)
    np.testing.assert_array_equal(p3.m, [0.755] * 3)
    np.testing.assert_array_equal(p3.l, [1.0] * 3)
    for J in p3.J:
        np.testing.assert_array_equal(J, np.diag([0.0820, 0.0845, 0.1377]))
    # J0 of the box, written out by hand: m0/12 (b^2+c^2, a^2+c^2, a^2+b^2)
    np.testing.assert_allclose(p3.J0, np.diag([1.5 / 12 * (0.64 + 0.04), 1.5 / 12 * (1.0 + 0.04),
                                               1.5 / 12 * (1.0 + 0.64)]), rtol=1e-14)
    np.testing.assert_allclose(p3.J0, np.diag([0.085, 0.13, 0.205]), rtol=1e-14)
    np.testing.assert_allclose(p3.J0inv @ p3.J0, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(p3.Jinv @ p3.J, np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-14)


def test_paper_example_rho_matches_spec(p3):
    # physics.md lists rho_1 = (-0.2309, 0.4), rho_2 = (-0.2309, -0.4), rho_3 = (0.4619, 0);
    # configuration.md's vertex order theta_k = -30, 90, 210 deg gives the same SET in the
    # order (-0.2309, 0.4), (0.4619, 0), (-0.2309, -0.4). Compare as sets (to 1e-4).
    spec = np.array([[-0.2309, 0.4, -0.1], [-0.2309, -0.4, -0.1], [0.4619, 0.0, -0.1]])
    got = np.array(p3.rho)
    for r in spec:
        assert np.min(np.max(np.abs(got - r), axis=1)) < 1e-4, (r, got)
    for r in got:
        assert np.min(np.max(np.abs(spec - r), axis=1)) < 1e-4, (r, spec)
    # the exact values: circumradius 0.8/sqrt(3), one vertex on +x, all on z = -0.1
    np.testing.assert_allclose(np.linalg.norm(got[:, :2], axis=1), 0.8 / math.sqrt(3), rtol=1e-14)
    np.testing.assert_allclose(got[:, 2], -0.1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got[np.argmax(got[:, 0])], [0.8 / math.sqrt(3), 0, -0.1], atol=1e-15)
    np.testing.assert_allclose(got.sum(axis=0)[:2], 0.0, atol=1e-15)
    # side 0.8 (configuration.md)
    sides = [np.linalg.norm(got[i, :2] - got[(i + 1) % 3, :2]) for i in range(3)]
    np.testing.assert_allclose(sides, 0.8, rtol=1e-14)


def test_paper_hover_thrust(p3):
    # spec: (1.5 + 3 x 0.755) x 9.81 / 3 = 12.31155 N. (The spec prints "12.3117"; the
    # formula it gives evaluates to 12.31155, which rounds to 12.3116: a typo in the spec.)
    expect = (1.5 + 3 * 0.755) * 9.81 / 3
    assert abs(expect - 12.31155) < 1e-12
    f = dyn.hover_thrusts(p3)
    np.testing.assert_allclose(f, expect, rtol=0, atol=1e-9)
    assert abs(f[0] - 12.3116) < 1e-4
    np.testing.assert_allclose(dyn.hover_tensions(p3), 1.5 * 9.81 / 3, rtol=0, atol=1e-9)


@pytest.mark.parametrize("n", [1, 2, 4, 6])
def test_paper_layout_other_n(n):
    p = SystemParams.paper_example(n)
    assert p.n == n
    np.testing.assert_allclose(p.rho[:, 2], -0.1, atol=1e-15)
    if n == 1:
        np.testing.assert_allclose(p.rho, [[0.0, 0.0, -0.1]], atol=1e-15)
    else:
        np.testing.assert_allclose(np.linalg.norm(p.rho[:, :2], axis=1), 0.4, rtol=1e-14)
        np.testing.assert_allclose(p.rho.sum(axis=0)[:2], 0.0, atol=1e-15)
    np.testing.assert_allclose(dyn.hover_thrusts(p), p.total_mass * 9.81 / n, rtol=1e-12)


def test_box_inertia_formula():
    rng = np.random.default_rng(0)
    for _ in range(5):
        m = rng.uniform(0.1, 5.0)
        a, b, c = rng.uniform(0.05, 2.0, 3)
        J = box_inertia(m, (a, b, c))
        np.testing.assert_allclose(np.diag(J), [m * (b * b + c * c) / 12, m * (a * a + c * c) / 12,
                                                m * (a * a + b * b) / 12], rtol=1e-14)
        np.testing.assert_array_equal(J - np.diag(np.diag(J)), 0.0)
        # independent: integrate a uniform grid of point masses over the box
        k = 40
        g = lambda s: (np.arange(k) + 0.5) / k * s - s / 2  # noqa: E731
        X, Y, Z = np.meshgrid(g(a), g(b), g(c), indexing="ij")
        P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        Jnum = m / P.shape[0] * (np.sum(P * P) * np.eye(3) - P.T @ P)
        np.testing.assert_allclose(J, Jnum, rtol=2e-3, atol=1e-12)
    pb = PayloadParams.box(1.5, PAPER_DIMS)
    np.testing.assert_allclose(pb.J0, SystemParams.paper_example(3).J0, rtol=1e-15)


def test_to_dict_from_dict_round_trip():
    rng = np.random.default_rng(1)
    n = 4
    A = rng.normal(size=(n, 3, 3))
    J = 0.1 * np.eye(3) + 0.01 * np.einsum("nij,nkj->nik", A, A)   # full, and physical
    p = SystemParams(2.3, box_inertia(2.3, (0.7, 0.5, 0.3)) + 0.001 * np.ones((3, 3)),
                     rng.normal(size=(n, 3)), rng.uniform(0.5, 1.0, n), J,
                     rng.uniform(0.5, 2.0, n), g=9.7, link_model="cable",
                     cable_stiffness=rng.uniform(500, 2000, n), cable_damping=0.3)
    d = p.to_dict()
    d2 = json.loads(json.dumps(d))           # JSON-friendly
    for dd in (d, d2):
        p2 = SystemParams.from_dict(dd)
        assert p2 == p
        for k in ("J0", "rho", "m", "J", "l", "cable_stiffness", "cable_damping"):
            assert np.array_equal(getattr(p2, k), getattr(p, k))
        assert p2.m0 == p.m0 and p2.g == p.g and p2.link_model == "cable"
    assert SystemParams.from_dict({k: v for k, v in d.items() if k != "g"}).g == G
    old = {k: v for k, v in d.items() if not k.startswith(("link_model", "cable_"))}
    assert SystemParams.from_dict(old) == p.replace(link_model="rigid", cable_stiffness=1500.0,
                                                    cable_damping=0.75)
    assert p != p.replace(m0=2.4)
    assert p != p.replace(g=9.81)
    # replace keeps everything else
    p3 = p.replace(l=3.0)
    np.testing.assert_array_equal(p3.l, 3.0)
    assert p3.replace(l=p.l) == p


def test_scalar_broadcast():
    p = SystemParams(1.0, np.eye(3), np.zeros((2, 3)), 0.5, np.eye(3) * 0.1, 2.0)
    np.testing.assert_array_equal(p.m, [0.5, 0.5])
    np.testing.assert_array_equal(p.l, [2.0, 2.0])
    assert p.J.shape == (2, 3, 3)
    assert p.total_mass == 2.0
