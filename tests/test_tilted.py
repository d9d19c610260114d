"""Tilted links (``docs/tilted_links.md``): the equilibrium, the sizing with tilt,
the engine-out LP along given directions, the config / tasks / controller.

Every expected value is derived by hand in the comment next to it. Conventions: e3 DOWN,
``q_i`` FROM quad i TO its attachment point, link force on the payload ``-T_i q_i``, on the
quad ``+T_i q_i``, thrust force ``-f_i R_i e3``.
"""

import math

import numpy as np
import pytest

from agents.constant_thrust import hover_check
from slung_env.physics import dynamics as dyn
from slung_env.design.cli import main as size_cli
from slung_env.design.engine_out import engine_out
from slung_env.design.layouts import (attachment_points, fit_tilt, link_directions,
                                      quad_polygon_side, side_length)
from slung_env.design.sizing import size_swarm
from slung_env.params import G, QuadParams, SystemParams

E3 = np.array([0.0, 0.0, 1.0])
TILTS_DEG = (10.0, 30.0, 45.0)


def _params(rho, m0=1.5, m=0.755, l=1.0):
    return SystemParams(m0, np.diag([0.2, 0.3, 0.4]), rho, m, QuadParams.paper().J, l)


def _balance(p, q, T):
    """Net force and moment (about the CoM) on the payload at R0 = I: gravity + links."""
    F = p.m0 * p.g * E3 - np.sum(T[:, None] * q, axis=0)
    M = -np.sum(np.cross(p.rho, T[:, None] * q), axis=0)
    return F, M


# =========================================================================== equilibrium
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_zero_tilt_is_the_vertical_path_bit_for_bit(n):
    p = SystemParams.paper_example(n)
    ref = dyn.hover_state(p)
    assert np.array_equal(dyn.hover_state(p, link_tilt=0.0).data, ref.data)
    assert np.array_equal(dyn.hover_state(p, link_tilt=0).data, ref.data)
    assert np.array_equal(dyn.hover_state(p, q=np.tile(E3, (n, 1))).data, ref.data)
    assert np.array_equal(dyn.hover_thrusts(p, link_tilt=0.0), p.m * p.g + dyn.hover_tensions(p))
    assert np.array_equal(ref.q, np.tile(E3, (n, 1))) and np.array_equal(ref.R[0], np.eye(3))


@pytest.mark.parametrize("n", range(2, 17))
@pytest.mark.parametrize("deg", TILTS_DEG)
def test_regular_tilted_equilibrium_hand_derived(n, deg):
    # Regular layout, equal quads: the links q_i = cos(t) e3 - sin(t) u_i (u_i outward
    # unit radial) carry equal tensions T with n T cos(t) = m0 g (vertical balance); the
    # horizontal pulls sum T sin(t) u_i = 0 and the moments cancel by symmetry. Each quad
    # needs f R e3 = m g e3 + T q, |.| = hypot(m g + m0 g / n, m0 g tan(t) / n), and sits
    # at rho_i - l q_i: on the circle of radius r + l sin(t), l cos(t) above the top face.
    p = SystemParams.paper_example(n)
    t = math.radians(deg)
    T = p.m0 * p.g / (n * math.cos(t))
    s = dyn.hover_state(p, link_tilt=t)
    r = np.hypot(p.rho[:, 0], p.rho[:, 1])
    u = np.stack([p.rho[:, 0] / r, p.rho[:, 1] / r, np.zeros(n)], axis=1)
    np.testing.assert_allclose(s.q, math.cos(t) * E3 - math.sin(t) * u, rtol=0, atol=1e-15)
    f = dyn.hover_thrusts(p, link_tilt=t)
    np.testing.assert_allclose(f, math.hypot(p.m[0] * G + p.m0 * G / n,
                                             p.m0 * G * math.tan(t) / n), rtol=1e-14)
    # the acceptance check: the simulator's tensions at the equilibrium, to 1e-12
    np.testing.assert_allclose(dyn.tensions(p, s, f), T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dyn.hover_tensions(p, link_tilt=t), T, rtol=0, atol=1e-12)
    # attitudes: R e3 along the required thrust, heading = e1 projected (max R e1 . e1)
    b3 = p.m[:, None] * G * E3 + T * s.q
    b3 /= np.linalg.norm(b3, axis=1, keepdims=True)
    np.testing.assert_allclose(s.R[:, :, 2], b3, rtol=0, atol=1e-15)
    b1 = np.array([1.0, 0, 0]) - b3[:, :1] * b3
    np.testing.assert_allclose(s.R[:, :, 0], b1 / np.linalg.norm(b1, axis=1, keepdims=True),
                               rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.swapaxes(s.R, 1, 2) @ s.R, np.broadcast_to(np.eye(3), s.R.shape),
                               atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(s.R), 1.0, atol=1e-15)
    x = dyn.quad_positions(p, s)
    np.testing.assert_allclose(np.hypot(x[:, 0], x[:, 1]), r + math.sin(t), rtol=1e-14)
    np.testing.assert_allclose(x[:, 2], p.rho[:, 2] - math.cos(t), rtol=1e-14)
    # every derivative vanishes at the equilibrium (to rounding)
    d = dyn.derivatives(p, s, f, np.zeros((n, 3)))
    assert np.max(np.abs(d.data)) < 1e-13


@pytest.mark.parametrize("deg", TILTS_DEG)
def test_constant_thrust_holds_the_tilted_equilibrium(deg):
    # the acceptance check: drift < 1e-10 over 10 s for n = 2..16 (the tilted equilibrium
    # is a strict minimum of the potential of the constant forces: see docs)
    for n in range(2, 17):
        res = hover_check(SystemParams.paper_example(n), link_tilt=math.radians(deg))
        assert res.passed, (n, deg, res.max_drift)
        assert max(res.max_drift.values()) < 1e-10


def test_negative_control_tilted_links_with_vertical_thrusts_drift():
    # Tilted links with the vertical case's thrusts (magnitudes m g + T_vertical, level
    # quads): nothing balances the inward horizontal pull of the links; it must FAIL, by
    # far. With the tilted attitudes but the vertical magnitudes it fails too (too little
    # lift along the tilted thrust axes).
    n, t = 8, math.radians(30)
    p = SystemParams.paper_example(n)
    level = hover_check(p, link_tilt=t, f=dyn.hover_thrusts(p), R=np.broadcast_to(np.eye(3), (n, 3, 3)))
    assert not level.passed and level.max_drift["link_direction"] > 0.1
    short = hover_check(p, link_tilt=t, f=dyn.hover_thrusts(p))
    assert not short.passed and short.max_drift["payload_position"] > 0.1


def test_irregular_triangle_hand_derived():
    # Links along q_i = -rho_i / |rho_i| all pass through the centre of mass, so their
    # moments vanish; the force balance sum T_i q_i = m0 g e3 then reads, with
    # T_i = W w_i |rho_i|: horizontal sum w_i rho_i,xy = 0 (w = barycentric coordinates of
    # the origin in the triangle) and vertical W sum w_i (Z/2) = m0 g. For
    # A = (0.3, 0), B = (-0.1, 0.2), C = (-0.1, -0.1): x: 0.3 wA = 0.1 (1 - wA) -> wA = 1/4;
    # y: 0.2 wB = 0.1 wC, wB + wC = 3/4 -> wB = 1/4, wC = 1/2. Z/2 = 0.1 -> W = 10 m0 g.
    # n = 3 unknowns, rank 3: the solution is unique (so also the minimum-norm one).
    rho = np.array([[0.3, 0.0, -0.1], [-0.1, 0.2, -0.1], [-0.1, -0.1, -0.1]])
    p = _params(rho)
    q = -rho / np.linalg.norm(rho, axis=1, keepdims=True)
    expect = 10 * p.m0 * G * np.array([0.25, 0.25, 0.5]) * np.linalg.norm(rho, axis=1)
    T = dyn.hover_tensions(p, q=q)
    np.testing.assert_allclose(T, expect, rtol=1e-13)
    F, M = _balance(p, q, T)
    assert np.max(np.abs(F)) < 1e-12 and np.max(np.abs(M)) < 1e-12
    s = dyn.hover_state(p, q=q)
    f = dyn.hover_thrusts(p, q=q)
    np.testing.assert_allclose(f, np.linalg.norm(p.m[:, None] * G * E3 + expect[:, None] * q,
                                                 axis=1), rtol=1e-13)
    np.testing.assert_allclose(dyn.tensions(p, s, f), expect, rtol=0, atol=1e-12)
    d = dyn.derivatives(p, s, f, np.zeros((3, 3)))
    assert np.max(np.abs(d.data)) < 1e-12
    # the same links tilted radially instead: the horizontal balance sum T_i u_i = 0 and
    # the moment balance sum T_i rho_i,xy = 0 leave no solution for this triangle
    with pytest.raises(ValueError, match="no non-negative link tensions"):
        dyn.hover_tensions(p, link_tilt=0.2)


def test_min_norm_among_many_tensions():
    # n = 5 links through one point C = (0, 0, 0.3) below the CoM axis' attachment plane
    # (every moment about C vanishes, so about the CoM too, since the weight passes through
    # C): 3 force equations, 5 unknowns. The answer is the minimum-norm non-negative one:
    # balance holds, and where all T > 0 it lies in the row space of the balance matrix.
    rng = np.random.default_rng(3)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 5))
    rho = np.stack([0.3 * np.cos(ang), 0.25 * np.sin(ang), np.full(5, -0.1)], axis=1)
    p = _params(rho)
    C = np.array([0.0, 0.0, 0.3])
    q = (C - rho) / np.linalg.norm(C - rho, axis=1, keepdims=True)
    T = dyn.hover_tensions(p, q=q)
    F, M = _balance(p, q, T)
    assert np.max(np.abs(F)) < 1e-12 and np.max(np.abs(M)) < 1e-12
    A = np.vstack([q.T, np.cross(rho, q).T])
    if np.all(T > 0):
        y = np.linalg.lstsq(A.T, T, rcond=None)[0]
        np.testing.assert_allclose(A.T @ y, T, atol=1e-12)
    assert np.all(T >= 0)


def test_no_equilibrium_for_unequal_tilts_of_two_links():
    # n = 2 at (-a, 0) and (a, 0), tilted outward in the x-z plane by t1 != t2: horizontal
    # balance T1 sin t1 = T2 sin t2 and the y-moment z (T1 s1 - T2 s2) + a (T1 c1 - T2 c2)
    # = 0 give T1 c1 = T2 c2 too, so tan t1 = tan t2: no tensions exist.
    p = _params(np.array([[-0.4, 0.0, -0.1], [0.4, 0.0, -0.1]]))
    t1, t2 = 0.2, 0.3
    q = np.array([[math.sin(t1), 0, math.cos(t1)], [-math.sin(t2), 0, math.cos(t2)]])
    with pytest.raises(ValueError, match="no non-negative link tensions along the given"):
        dyn.hover_tensions(p, q=q)
    with pytest.raises(ValueError, match="no non-negative"):
        dyn.hover_state(p, q=q)
    q[1] = [-math.sin(t1), 0, math.cos(t1)]                    # equal tilts: fine
    np.testing.assert_allclose(dyn.hover_tensions(p, q=q), p.m0 * G / (2 * math.cos(t1)),
                               rtol=1e-13)


@pytest.mark.parametrize("bad", [-0.01, math.pi / 2, 2.0, math.nan, math.inf, "0.1", True, None])
def test_bad_tilt_raises_naming_link_tilt_and_range(bad):
    p = SystemParams.paper_example(3)
    for fn in (dyn.hover_state, dyn.hover_thrusts, dyn.hover_tensions):
        with pytest.raises(ValueError, match=r"link_tilt must be a finite angle in \[0, pi/2\)"):
            fn(p, link_tilt=bad)


def test_bad_directions_and_degenerate_layouts_raise():
    p = SystemParams.paper_example(3)
    with pytest.raises(ValueError, match=r"shape \(3, 3\)"):
        dyn.hover_thrusts(p, q=np.ones((2, 3)))
    with pytest.raises(ValueError, match="unit vectors"):
        dyn.hover_thrusts(p, q=np.ones((3, 3)))
    with pytest.raises(ValueError, match="either link_tilt or q"):
        dyn.hover_thrusts(p, link_tilt=0.1, q=np.tile(E3, (3, 1)))
    with pytest.raises(ValueError, match="off the vertical through the payload's centre"):
        dyn.hover_state(SystemParams.paper_example(1), link_tilt=0.1)
    np.testing.assert_allclose(dyn.hover_thrusts(SystemParams.paper_example(1)),
                               (1.5 + 0.755) * G, rtol=1e-15)


# =========================================================================== sizing
# The README worked example: payload 0.3 x 0.3 x 0.1 m, 3 kg; quads 0.12 m, 0.755 kg, 15 N.
EX = dict(thrust=15.0, quad_radius=0.12, quad_weight=0.755 * G, payload_weight=3.0 * G,
          dims=(0.3, 0.3, 0.1))


def test_worked_example_vertical_fits_too_few():
    # n0 = ceil(29.43 / (15 - 7.40655) = 3.876) = 4, ns = round(4.8) = 5; d_safe = 0.36 m.
    # Paper layout: r = 0.15 (n != 3): side(5) = 0.3 sin 36 = 0.1763, side(4) = 0.2121,
    # and even n = 2 (0.3) and n = 3 (0.3) are too close: n_fit = 1, not feasible.
    res = size_swarm(**EX)
    assert (res.n, res.n_min, res.n_safety, res.n_fit, res.scenario) == (0, 4, 5, 1, "infeasible")
    assert res.link_tilt_deg == 0.0 and res.tilt_note is None


def test_worked_example_with_tilt():
    # ns = 5 needs a quad circumradius 0.36 / (2 sin 36) = 0.306239 m = 0.15 + sin(t):
    # t = asin(0.156239) = 8.9884 deg <= 30. Thrust need there: T = P / (5 cos t), each quad
    # hypot(w + P/5, P tan(t) / 5) = hypot(13.29255, 0.93066) = 13.3251 N <= 15: "ok".
    res = size_swarm(**EX, max_tilt_deg=30.0)
    t = math.asin(0.36 / (2 * math.sin(math.pi / 5)) - 0.15)
    assert (res.n, res.scenario) == (5, "ok")
    assert res.link_tilt_deg == pytest.approx(math.degrees(t), abs=1e-12)
    assert res.quad_side >= res.d_safe and res.quad_side == pytest.approx(0.36, abs=1e-12)
    P, w = EX["payload_weight"], EX["quad_weight"]
    assert res.thrust_need == pytest.approx(math.hypot(w + P / 5, P * math.tan(t) / 5), rel=1e-14)
    assert res.thrust_need == pytest.approx(13.3251, abs=1e-4)
    assert res.thrust_margin == pytest.approx(15.0 - res.thrust_need, rel=1e-14)
    # static balance in the simulator's model, every tension >= 0 and the thrusts in range
    p = res.system_params()
    tr = math.radians(res.link_tilt_deg)
    q = link_directions(p.rho, tr)
    T = dyn.static_tensions(p, q)
    assert np.all(T >= 0)
    F, M = _balance(p, q, T)
    assert np.max(np.abs(F)) < 1e-12 and np.max(np.abs(M)) < 1e-12
    np.testing.assert_allclose(dyn.hover_thrusts(p, link_tilt=tr), res.thrust_need, rtol=1e-13)
    assert np.all(dyn.hover_thrusts(p, link_tilt=tr) <= EX["thrust"])
    x = dyn.quad_positions(p, dyn.hover_state(p, link_tilt=tr))
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(5, 1)]
    assert d.min() >= res.d_safe - 1e-12
    assert "links tilted 8.9884 deg" in res.message and "margin 1.6749 N" in res.message
    assert "link tilt of n" in res.table()
    with pytest.raises(ValueError, match="link length"):
        res.system_params(l=2.0)


def test_zero_max_tilt_is_the_paper_algorithm():
    for kw in (EX, dict(thrust=10.0, quad_radius=0.12, quad_weight=7.4066, payload_weight=14.715)):
        a, b = size_swarm(**kw), size_swarm(**kw, max_tilt_deg=0.0, link_length=3.0)
        assert a == b and a.message == b.message and a.table() == b.table()


def test_tilt_turns_caution_into_ok_and_reports_failures():
    # paper example, T = 10 N, r_q = 0.12: vertical "caution" (ns = 7 has side 0.3471 <
    # 0.36). Tilted: r7 = 0.4 -> 0.36 / (2 sin(pi/7)) = 0.414833 = 0.4 + sin t: t = 0.8499 deg
    # (l = 1), thrust hypot(7.4066 + 2.1021, 2.1021 tan t) = 9.5087 <= 10: "ok".
    kw = dict(thrust=10.0, quad_radius=0.12, quad_weight=7.4066, payload_weight=14.715)
    res = size_swarm(**kw, max_tilt_deg=5.0)
    assert (res.n, res.scenario) == (7, "ok")
    assert res.link_tilt_deg == pytest.approx(math.degrees(math.asin(
        0.36 / (2 * math.sin(math.pi / 7)) - 0.4)), abs=1e-12)
    # a maximum below that tilt: ns does not fit, and n0 = 6 fits vertically: caution, 0 deg
    res = size_swarm(**kw, max_tilt_deg=0.5)
    assert (res.n, res.scenario, res.link_tilt_deg) == (6, "caution", 0.0)
    assert "ns = 7 does not fit within 0.5 deg (it needs 0.8" in res.message
    # T = 9.4 N: n0 = ceil(14.715 / 1.9934 = 7.38) = 8, ns = round(9.6) = 10; vertical
    # side(10) = 0.2472 and side(8) = 0.3061 < 0.36: infeasible. Tilt for 10:
    # 0.36 / (2 sin 18) = 0.58249 = 0.4 + sin t -> t = 10.515 deg; thrust
    # hypot(7.4066 + 1.4715, 1.4715 tan t) = 8.883 N <= 9.4: "ok" at 10.515 deg.
    res = size_swarm(**{**kw, "thrust": 9.4}, max_tilt_deg=20.0)
    assert (res.n, res.scenario) == (10, "ok")
    assert res.link_tilt_deg == pytest.approx(math.degrees(math.asin(
        0.36 / (2 * math.sin(math.pi / 10)) - 0.4)), abs=1e-12)


def test_tilt_search_reports_too_little_thrust():
    # 2 quads of 0.2 m radius on a 0.2 x 0.2 box, P = 2 N, w = 1 N, T = 2.05 N: n0 = 2,
    # ns = 2; side(2) = 0.2 < d_safe = 0.6: needs 2 (0.1 + sin t) = 0.6 -> t = 11.54 deg;
    # thrust hypot(1 + 1, 1 tan t) = hypot(2, 0.2041) = 2.0104 <= 2.05 fits; with T = 2.005:
    # too little.
    kw = dict(quad_radius=0.2, quad_weight=1.0, payload_weight=2.0, dims=(0.2, 0.2, 0.1))
    ok = size_swarm(2.05, **kw, max_tilt_deg=20.0)
    t = math.asin(0.2)
    assert (ok.n, ok.scenario) == (2, "ok")
    assert ok.thrust_need == pytest.approx(math.hypot(2.0, math.tan(t)), rel=1e-14)
    bad = size_swarm(2.005, **kw, max_tilt_deg=20.0)
    assert bad.n == 0 and "ns = 2 fits at 11.5370 deg but needs 2.0104 N per quad > 2.0050 N" in bad.message
    assert "n0 = 2" not in bad.tilt_note                      # n0 == ns: tried once


@pytest.mark.parametrize("kw, name", [({"max_tilt_deg": -1.0}, "max_tilt_deg"),
                                      ({"max_tilt_deg": 90.0}, "max_tilt_deg"),
                                      ({"max_tilt_deg": math.nan}, "max_tilt_deg"),
                                      ({"link_length": 0.0}, "link_length")])
def test_sizing_bad_tilt_input(kw, name):
    with pytest.raises(ValueError, match=name):
        size_swarm(**EX, **kw)


def test_fit_tilt_is_the_least_float_that_fits():
    for n in (7, 8, 12, 16):
        t = fit_tilt(n, (1.0, 0.8, 0.2), 0.375, max_tilt=math.radians(80))
        assert quad_polygon_side(n, (1.0, 0.8, 0.2), "paper", t) >= 0.375
        assert quad_polygon_side(n, (1.0, 0.8, 0.2), "paper", math.nextafter(t, 0)) < 0.375
    assert fit_tilt(4, (1.0, 0.8, 0.2), 0.375) == 0.0          # side(4) = 0.5657 fits
    assert fit_tilt(1, (0.1, 0.1, 0.1), 5.0) == 0.0
    assert fit_tilt(12, (1.0, 0.8, 0.2), 0.375, max_tilt=0.1) is None
    assert fit_tilt(12, (1.0, 0.8, 0.2), 5.0, max_tilt=1.5) is None   # beyond 90 deg
    assert quad_polygon_side(5, (1, 0.8, 0.2)) == side_length(5, (1, 0.8, 0.2))


def test_cli_max_tilt(capsys, tmp_path):
    args = ["--thrust", "15", "--radius", "0.12", "--quad-mass", "0.755", "--payload-mass",
            "3", "--dims", "0.3", "0.3", "0.1"]
    assert size_cli(args) == 0
    assert "NOT FEASIBLE" in capsys.readouterr().out
    fig = tmp_path / "tilt.png"
    assert size_cli(args + ["--max-tilt", "30", "--plot", str(fig)]) == 0
    out = capsys.readouterr().out
    assert "OK: use n = 5 quads on links tilted 8.9884 deg" in out
    assert "thrust margin" in out and "1.6749 N per quad" in out
    assert fig.stat().st_size > 10_000
    csv = tmp_path / "t.csv"
    csv.write_text("thrust,radius\n15,0.12\n")
    assert size_cli(["--table", str(csv), "--quad-mass", "0.755", "--payload-mass", "3",
                     "--dims", "0.3", "0.3", "0.1", "--max-tilt", "30"]) == 0
    out = capsys.readouterr().out
    assert "tilt (deg)" in out and "    8.9884     1.6749" in out
    with pytest.raises(SystemExit):
        size_cli(args + ["--max-tilt", "90"])
    assert "--max-tilt must be a finite angle in [0, 90) degrees" in capsys.readouterr().err


# =========================================================================== engine out
def test_engine_out_vertical_directions_match_the_vertical_lp():
    for n in (4, 6, 8):
        rho = attachment_points(n, (1.0, 0.8, 0.2))
        a = engine_out(rho, 1.5, 0.755, 20.0)
        b = engine_out(rho, 1.5, 0.755, 20.0, q=np.tile(E3, (n, 1)))
        assert a.min_thrust == pytest.approx(b.min_thrust, rel=1e-7) or (
            math.isinf(a.min_thrust) and math.isinf(b.min_thrust))
        assert not a.tilted and b.tilted


def test_engine_out_tilted_massless_hand_derived():
    # Paper layout n = 4 (vertices at -45, 45, 135, 225 deg), links tilted t, massless
    # quads. Quad 0 fails: the horizontal balance of the three others along u at 45, 135,
    # 225 deg forces T(45) = T(225), T(135) = 0; vertical 2 T cos t = m0 g. The least
    # capability is that T = m0 g / (2 cos t), and the moments cancel (opposite links).
    t = math.radians(10)
    rho = attachment_points(4, (1.0, 0.8, 0.2))
    res = engine_out(rho, 1.5, 0.0, 20.0, failures=(0,), q=link_directions(rho, t))
    assert res.min_thrust == pytest.approx(1.5 * G / (2 * math.cos(t)), rel=1e-8)
    T = res.cases[0].tensions
    np.testing.assert_allclose(T, [0.0, 1.5 * G / (2 * math.cos(t)), 0.0,
                                   1.5 * G / (2 * math.cos(t))], atol=1e-6)


def test_engine_out_tilted_weighty_quads_never_survive():
    # Radial links cannot balance the moment of a hanging quad without a net horizontal
    # force (docs/tilted_links.md): no failure is survivable at fixed tilted directions.
    rho = attachment_points(8, (1.0, 0.8, 0.2))
    res = engine_out(rho, 1.5, 0.755, 1e3, failures=(0,), q=link_directions(rho, 0.2))
    assert math.isinf(res.min_thrust) and not res.survives
    assert "held at their tilted directions" in res.summary()
    with pytest.raises(ValueError, match="q \\(link directions\\)"):
        engine_out(rho, 1.5, 0.755, 20.0, q=np.ones((3, 3)))


# =========================================================================== config, tasks
def _cfg(n, **kw):
    from slung_env.config import EnvConfig

    return EnvConfig(n=n, **kw)


def _sized_tilt_deg(n):
    # the extended sizing's least tilt for the paper payload and the env's quads:
    # d_safe = 3 x quad_radius (0.125 m) = 0.375 m, links of 1 m
    return math.degrees(fit_tilt(n, (1.0, 0.8, 0.2), 0.375, max_tilt=math.radians(80)))


@pytest.mark.parametrize("bad", [-1.0, 90.0, 120.0, math.nan, (1.0, 2.0)])
def test_config_bad_tilt(bad):
    with pytest.raises(ValueError, match=r"EnvConfig.hover_link_tilt_deg must be in \[0, 90\)"):
        _cfg(3, hover_link_tilt_deg=bad)


def test_config_tilt_builds_crowded_swarms():
    # n = 10 vertical: side 0.8 sin 18 = 0.2472 m < 0.25 m: refused (with a hint); tilted
    # by the sized tilt the quads are 0.375 m apart and it builds, for n = 10..16
    with pytest.raises(ValueError, match="hover_link_tilt_deg"):
        _cfg(10).check()
    for n in range(10, 17):
        cfg = _cfg(n, hover_link_tilt_deg=_sized_tilt_deg(n)).check()
        assert cfg.hover_spacing == pytest.approx(0.375, abs=1e-12)
        p = cfg.system_params
        np.testing.assert_array_equal(cfg.hover_thrusts,
                                      dyn.hover_thrusts(p, link_tilt=cfg.system.link_tilt))
    cfg = _cfg(3)
    assert cfg.system.link_tilt == 0.0
    np.testing.assert_array_equal(cfg.hover_thrusts, dyn.hover_thrusts(cfg.system_params))
    with pytest.raises(ValueError, match="EnvConfig.hover_link_tilt_deg: link_tilt"):
        _cfg(1, hover_link_tilt_deg=5.0).check()          # n = 1 has no outward direction


def test_task_starts_around_the_tilted_hover():
    from slung_env.physics.dynamics import SlungState, vector_angle
    from slung_env.tasks import make_task

    n, deg = 10, _sized_tilt_deg(10)
    cfg = _cfg(n, hover_link_tilt_deg=deg, target=(0.0, 0.0, -1.0))
    task = make_task(cfg, 64)
    p, t = cfg.system_params, math.radians(deg)
    task.reset(perturb=False)
    np.testing.assert_array_equal(task.S[3], dyn.hover_state(p, (0.0, 0.0, -1.0), link_tilt=t).data)
    np.testing.assert_array_equal(task.hover_f[0], dyn.hover_thrusts(p, link_tilt=t))
    task.reset(seeds=range(64))
    st, h = SlungState.from_array(task.S), task.hover_equilibrium()
    # links within the link-tilt range (10 deg) of the TILTED q_i, thrust axes within the
    # quad-tilt range (5 deg) of the tilted R_i e3; constraints hold
    assert np.degrees(vector_angle(st.q, h.q[None])).max() <= 10.0 + 1e-9
    assert np.degrees(vector_angle(st.q, h.q[None])).max() > 5.0    # and they do spread
    cos = np.sum(st.R[..., 2] * h.R[None, :, :, 2], axis=-1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() <= 5.0 + 1e-9
    assert np.max(np.abs(np.sum(st.q * st.omega, axis=-1))) < 1e-15
    assert np.max(np.abs(np.linalg.norm(st.q, axis=-1) - 1)) < 1e-15
    RtR = np.swapaxes(st.R, -1, -2) @ st.R
    assert np.max(np.abs(RtR - np.eye(3))) < 1e-14
    assert np.all(task.code == 0)


def test_reset_keeps_quads_apart_by_scaling_the_same_draws_down():
    from slung_env.tasks import make_task
    from slung_env.tasks.hover import quad_clearance, sample_perturbed

    cfg = _cfg(6)                                      # vertical: hover spacing 0.4 m
    task = make_task(cfg, 50)
    need = task.start_clearance
    assert need == pytest.approx(0.25 + 0.05)          # min(0.05, (0.4 - 0.25) / 2)
    task.reset(seeds=range(50))
    assert np.all(quad_clearance(task.S, task.P) >= need)
    # the raw draws from the same seeds: the rows that were too close came back as the
    # same draw with every relative range times 0.9^k (one k per start, same axes: link
    # and quad tilts, payload and quad rates) and the team's offset and velocity unchanged
    from slung_env.physics.dynamics import SlungState, vector_angle

    raw = sample_perturbed(cfg.reset, task.hover_start(np.arange(50)),
                           [np.random.default_rng(s) for s in range(50)])
    close = quad_clearance(raw, task.P) < need
    assert 0 < close.sum() < 50
    np.testing.assert_array_equal(task.S[~close], raw[~close])
    a, b = SlungState.from_array(task.S[close]), SlungState.from_array(raw[close])
    for f in ("x0", "v0", "R0"):                       # R0: the default payload tilt is 0
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    ratio = vector_angle(a.q, E3) / vector_angle(b.q, E3)
    k = np.log(ratio) / np.log(0.9)
    np.testing.assert_allclose(k, np.round(k[:, :1]) * np.ones_like(k), atol=1e-6)
    assert np.all(np.round(k) >= 1)
    s = 0.9 ** np.round(k[:, 0])
    thrust = lambda st: np.einsum("...ij,j->...i", st.R, E3)  # noqa: E731
    np.testing.assert_allclose(vector_angle(thrust(a), E3),
                               s[:, None] * vector_angle(thrust(b), E3), rtol=1e-9)
    np.testing.assert_allclose(a.Omega0, s[:, None] * b.Omega0, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(a.Omega, s[:, None, None] * b.Omega, rtol=1e-12, atol=1e-16)
    # deterministic: the same seeds give the same starts; the streams advance as for one draw
    again = make_task(cfg, 50)
    again.reset(seeds=range(50))
    np.testing.assert_array_equal(again.S, task.S)
    nxt = [np.random.default_rng(s) for s in range(50)]
    for g in nxt:
        g.random(11 + 10 * 6)
    assert all(a.random() == b.random() for a, b in zip(task.rngs, nxt))


def test_crowded_starts_leave_a_controller_time_to_react():
    """At n = 8 the vertical hover has 5.6 cm between rotor discs. A start scaled down to
    clear them must also scale its thrust tilts and rates: with full 5 deg quad tilts, the
    geometric controller lost 5 of these 40 seeded starts to a collision within 0.24 s."""
    from agents.geometric import GeometricController
    from slung_env.tasks import make_task

    task = make_task(_cfg(8), 40)
    task.reset(seeds=range(10000, 10040))
    pol = GeometricController(task.config)
    pol.reset(task)
    coll = task.REASONS.index("quad_collision")
    for _ in range(25):                                # the first second, at 25 Hz
        term, _trunc = task.step(pol.act_task(task))
        assert not np.any(term & (task.code == coll))


@pytest.mark.parametrize("n", [6, 8])
def test_batched_start_search_takes_the_least_clearing_shrink(n):
    """``_keep_quads_apart`` tries ``START_TRIES_PER_PASS`` shrinks per batched pass; each
    start is still, bitwise, the one-at-a-time definition: the least k in 1..60 whose
    0.9^k-scaled tilts clear (k = 61: untilted). n = 8 needs more than one pass (most of its
    starts need k > 8)."""
    from slung_env.tasks import make_task
    from slung_env.tasks.hover import perturbation_draws, quad_clearance

    task = make_task(_cfg(n), 40)
    idx = np.arange(40)
    d = perturbation_draws([np.random.default_rng(s) for s in idx], n)
    task.reset(seeds=range(40))
    need, ks = task.start_clearance, []
    for b in idx:
        for k in range(0, 62):
            scale = 1.0 if k == 0 else (0.9 ** k if k <= 60 else 0.0)
            ref = task._perturbed_start(idx[[b]], d[[b]], scale)
            if quad_clearance(ref, task.P)[0] >= need:
                break
        ks.append(k)
        np.testing.assert_array_equal(task.S[b], ref[0])
    assert max(ks) > task.START_TRIES_PER_PASS or n == 6
    assert sum(k > 0 for k in ks) > 10


def test_default_hover_starts_are_the_raw_draws():
    # n = 3: the starts stay >= 0.45 m apart, so the clearance rule never touches them
    from slung_env.tasks import make_task
    from slung_env.tasks.hover import sample_perturbed

    cfg = _cfg(3)
    task = make_task(cfg, 200)
    task.reset(seeds=range(200))
    raw = sample_perturbed(cfg.reset, task.hover_start(np.arange(200)),
                           [np.random.default_rng(s) for s in range(200)])
    np.testing.assert_array_equal(task.S, raw)


def test_constant_thrust_holds_the_tilted_hover_in_the_env():
    from agents.constant_thrust import ConstantThrustPolicy
    from slung_env.tasks import make_task

    for action_mode in ("normalized", "physical"):
        cfg = _cfg(12, hover_link_tilt_deg=_sized_tilt_deg(12), action_mode=action_mode)
        task = make_task(cfg, 1)
        task.reset(perturb=False)
        S0 = task.S.copy()
        pol = ConstantThrustPolicy()
        for _ in range(cfg.max_steps):                 # 10 s
            task.step(pol.act_task(task))
        assert task.code[0] == 0 and np.max(np.abs(task.S - S0)) < 1e-10


def test_allocation_holds_the_tilted_link_forces():
    # at the hover wrench (F = -m0 g e3, M = 0, R0 = I) min-norm + the internal feed-forward
    # gives exactly the static tilted link forces -T_i q_i; the feed-forward adds no wrench
    from agents.geometric import allocate, allocation_matrix, tilted_internal_forces

    p = SystemParams.paper_example(12)
    t = math.radians(_sized_tilt_deg(12))
    nu_N = tilted_internal_forces(p, t)
    assert np.max(np.abs(allocation_matrix(p.rho) @ nu_N.ravel())) < 1e-12
    al = allocate(p.rho, np.eye(3), -p.m0 * G * E3, np.zeros(3), internal=nu_N)
    q = dyn.hover_state(p, link_tilt=t).q
    np.testing.assert_allclose(al.mu, -dyn.hover_tensions(p, link_tilt=t)[:, None] * q,
                               atol=1e-12)
    assert tilted_internal_forces(p, 0.0) is None


def test_geometric_controller_is_still_at_the_exact_tilted_hover():
    from agents.geometric import GeometricController
    from slung_env.tasks import make_task

    cfg = _cfg(10, hover_link_tilt_deg=_sized_tilt_deg(10), action_mode="physical")
    task = make_task(cfg, 1)
    task.reset(perturb=False)
    a = GeometricController(cfg).act_task(task)
    np.testing.assert_allclose(a[0, :, 0], cfg.hover_thrusts, rtol=0, atol=1e-9)
    assert np.max(np.abs(a[0, :, 1:])) < 1e-9


def test_geometric_controller_recovers_tilted_hover_quick():
    from agents.geometric import GeometricController
    from slung_env.evaluation import evaluate

    cfg = _cfg(12, hover_link_tilt_deg=_sized_tilt_deg(12))
    assert evaluate(GeometricController(cfg), cfg, episodes=8)["success_rate"] == 1.0


@pytest.mark.slow
@pytest.mark.parametrize("n", [8, 10, 12])
def test_geometric_controller_crowding_acceptance(n):
    # the acceptance: >= 95 % on the evaluation protocol at the sized tilt
    from agents.geometric import GeometricController
    from slung_env.evaluation import evaluate

    cfg = _cfg(n, hover_link_tilt_deg=_sized_tilt_deg(n))
    assert evaluate(GeometricController(cfg), cfg, episodes=50)["success_rate"] >= 0.95


@pytest.mark.slow
def test_worked_example_in_simulation():
    from agents.geometric import GeometricController
    from slung_env.evaluation import evaluate

    res = size_swarm(**EX, max_tilt_deg=30.0)
    cfg = _cfg(res.n, dims=EX["dims"], payload_mass=3.0, quad_radius=EX["quad_radius"],
               max_thrust=EX["thrust"], hover_link_tilt_deg=res.link_tilt_deg)
    assert evaluate(GeometricController(cfg), cfg, episodes=50)["success_rate"] >= 0.95
