"""Swarm sizing (spec configuration.md sections 2-3): counts, recommendations, engine out,
the slung-size CLI and the SystemParams bridge.

Every expected value is derived by hand from the spec's rules in the comment next to it.
Paper example: P = 14.715 N (1.5 kg), w = 7.4066 N (0.755 kg), payload 1 x 0.8 x 0.2 m,
SF = 1.2, paper layout, where side(n) = 0.8 for n = 2, 3 and 0.8 sin(pi/n) for n >= 4.
"""

import math
import runpy
import sys
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from slung_env.design.cli import main
from slung_env.design.engine_out import engine_out
from slung_env.design.layouts import LAYOUTS, attachment_points, side_length
from slung_env.design.sizing import (MAX_COUNT, SCENARIOS, n_min_count, n_safety_count,
                                     round_half_up, size_swarm)
from slung_env.params import G
from .examples import examples

P, W_Q, DIMS = 14.715, 7.4066, (1.0, 0.8, 0.2)
M0, MQ = 1.5, 0.755                      # the same payload and quad in kg
RANK = {s: i for i, s in enumerate(SCENARIOS)}  # ok 0 < caution 1 < infeasible 2


def side(n):
    return 0.8 if n in (2, 3) else 0.8 * math.sin(math.pi / n)


def fits(res, n):
    return n == 1 or side_length(n, res.dims, res.layout) >= res.d_safe


# =========================================================================== counting rules
@pytest.mark.parametrize("x, expected", [(0.5, 1), (1.5, 2), (2.5, 3), (3.5, 4), (2.4999, 2),
                                         (7.2, 7), (3.6, 4), (0.0, 0)])
def test_round_half_up(x, expected):
    assert round_half_up(x) == expected


def test_safety_factor_is_the_decimal_it_is_written_as():
    # 1.005 x 100 = 100.5 -> 101; in binary floating point 1.005 * 100 = 100.49999999999999,
    # which a float round-half-up would send to 100.
    assert 1.005 * 100 < 100.5
    assert n_safety_count(1.005, 100) == 101
    assert n_safety_count(1.2, 6) == 7 and n_safety_count(1.25, 2) == 3


def test_n_min_count():
    assert n_min_count(P, 10.0, W_Q) == 6            # 14.715 / 2.5934 = 5.674 -> 6
    assert n_min_count(10.0, 15.0, 5.0) == 1         # exactly 1.0 -> 1
    assert n_min_count(P, W_Q, W_Q) is None           # T <= w: no count lifts anything
    assert n_min_count(P, 5.0, W_Q) is None


# =========================================================================== the paper's table
@pytest.mark.parametrize("T, r, n, n0, ns, scenario, max_radius, min_thrust", [
    # n0 = ceil(14.715 / 2.5934 = 5.674) = 6, ns = round(7.2) = 7, d_safe = 0.30 <=
    # side(7) = 0.3471: ns fits -> 7, ok.
    (10, 0.10, 7, 6, 7, "ok", None, None),
    # same counts; d_safe = 0.36 > side(7) = 0.3471 but <= side(6) = 0.4 -> n0 = 6, caution.
    # max radius side(7)/3.01 = 0.347107/3.01 = 0.115318; n_fit = 6 (side(7) < 0.36), so
    # min thrust (14.715 + 6 x 7.4066)/5 + 0.01 = 59.1546/5 + 0.01 = 11.8409 -> 11.84.
    (10, 0.12, 6, 6, 7, "caution", 0.115318, 11.84),
    # n0 = ceil(14.715 / 6.5934 = 2.232) = 3, ns = round(3.6) = 4; d_safe = 0.54 <=
    # side(4) = 0.5657 -> 4, ok.
    (14, 0.18, 4, 3, 4, "ok", None, None),
    # n0 = ceil(14.715 / 17.5934 = 0.836) = 1, ns = round(1.2) = 1: a single quad always
    # fits -> 1, ok, whatever the radius.
    (25, 0.50, 1, 1, 1, "ok", None, None),
])
def test_paper_table(T, r, n, n0, ns, scenario, max_radius, min_thrust):
    res = size_swarm(T, r, W_Q, P, DIMS, 1.2)
    assert (res.n, res.n_min, res.n_safety, res.scenario) == (n, n0, ns, scenario)
    assert res.d_safe == pytest.approx(3 * r)
    for got, want, tol in ((res.max_radius, max_radius, 1e-6), (res.min_thrust, min_thrust, 0.01)):
        assert (got is None) == (want is None)
        if want is not None:
            assert got == pytest.approx(want, abs=tol)
    if max_radius is not None:  # the exact values behind the rounded table entries
        assert res.max_radius == pytest.approx(side(7) / 3.01, rel=1e-12)
        assert res.min_thrust == pytest.approx((P + 6 * W_Q) / 5 + 0.01, rel=1e-12)


# =========================================================================== derived rows
def test_infeasible_row():
    # T = 10: n0 = 6, ns = 7 as above. d_safe = 0.42 > side(6) = 0.4 -> neither fits -> 0.
    # max radius side(7)/3.01 again; n_fit = 5 (side(5) = 0.4702 >= 0.42 > side(6)), so the
    # paper's min thrust is (14.715 + 5 x 7.4066)/4 + 0.01 = 12.947.
    # Least 'ok' thrust: the fitting counts are 1..5; the largest k with round(1.2 k) <= 5
    # is k = 4 (4.8 -> 5; k = 5 gives 6), and n0 = 4 needs T - w >= P/4: T = w + P/4.
    res = size_swarm(10, 0.14, W_Q, P)
    assert (res.n, res.scenario, res.n_fit) == (0, "infeasible", 5)
    assert res.max_radius == pytest.approx(side(7) / 3.01, rel=1e-12)
    assert res.min_thrust == pytest.approx((P + 5 * W_Q) / 4 + 0.01, rel=1e-12)
    assert res.min_thrust_ok == pytest.approx(W_Q + P / 4, rel=1e-12)
    assert res.engine_out is None and "NOT FEASIBLE" in res.message


@pytest.mark.parametrize("T", [W_Q, 5.0, 0.1])
def test_thrust_at_or_below_own_weight_is_infeasible_not_an_error(T):
    # No n0 exists, so no radius helps: max radius None. d_safe = 0.3 -> n_fit = 8
    # (0.8 sin(pi/8) = 0.306 >= 0.3 > 0.8 sin(pi/9) = 0.274): min thrust
    # (P + 8 w)/7 + 0.01. Least 'ok': largest k with round(1.2 k) <= 8 is 7 (8.4 -> 8):
    # w + P/7.
    res = size_swarm(T, 0.10, W_Q, P)
    assert (res.n, res.n_min, res.n_safety, res.scenario) == (0, None, None, "infeasible")
    assert res.max_radius is None
    assert res.min_thrust == pytest.approx((P + 8 * W_Q) / 7 + 0.01, rel=1e-12)
    assert res.min_thrust_ok == pytest.approx(W_Q + P / 7, rel=1e-12)


def test_nothing_but_one_quad_fits():
    # d_safe = 0.9 > 0.8 = the largest side: n_fit = 1, so min thrust = P + w (one quad
    # lifting the payload and itself). T = 10: n0 = 6, ns = 7, infeasible. Least 'ok':
    # ns must be 1, so k = 1 (round(1.2) = 1): w + P, the same number.
    res = size_swarm(10, 0.30, W_Q, P)
    assert (res.n, res.scenario, res.n_fit) == (0, "infeasible", 1)
    assert res.min_thrust == pytest.approx(P + W_Q, rel=1e-12)
    assert res.min_thrust_ok == pytest.approx(P + W_Q, rel=1e-12)


def test_n0_is_one_special_case():
    # T = 25: n0 = 1. SF = 1.5: ns = round_half_up(1.5) = 2. d_safe = 0.9 > side(2) = 0.8:
    # ns does not fit, n0 = 1 always does -> n = 1, caution, radius recommendation only:
    # side(2)/3.01 = 0.8/3.01. No thrust gives 'ok': ns >= round(1.5) = 2 for any n0 >= 1
    # and no count >= 2 fits at this radius.
    res = size_swarm(25, 0.30, W_Q, P, safety_factor=1.5)
    assert (res.n, res.n_min, res.n_safety, res.scenario) == (1, 1, 2, "caution")
    assert res.max_radius == pytest.approx(0.8 / 3.01, rel=1e-12)
    assert res.min_thrust is None and res.min_thrust_ok is None
    assert "single quad" in res.message


def test_ns_is_one_special_case():
    # T = 25: n0 = 1; SF = 1.4: ns = round(1.4) = 1 -> n = 1, ok, even with a 10 m radius.
    res = size_swarm(25, 10.0, W_Q, P, safety_factor=1.4)
    assert (res.n, res.n_safety, res.scenario, res.max_radius, res.min_thrust) == \
        (1, 1, "ok", None, None)


def test_half_up_not_bankers():
    # T = 15: n0 = ceil(14.715 / 7.5934 = 1.938) = 2; SF = 1.25: ns = round_half_up(2.5) = 3
    # (Python's round gives 2); d_safe = 0.6 <= side(3) = 0.8 -> 3, ok.
    res = size_swarm(15, 0.20, W_Q, P, safety_factor=1.25)
    assert (res.n_min, res.n_safety, res.n, res.scenario) == (2, 3, 3, "ok")


def test_decimal_safety_factor_row():
    # P = 100, w = 1, T = 2: n0 = ceil(100 / 1) = 100; SF = 1.005: ns = 100.5 -> 101.
    # r = 0.008: d_safe = 0.024 <= side(101) = 0.8 sin(pi/101) = 0.02488 -> 101, ok.
    res = size_swarm(2.0, 0.008, 1.0, 100.0, safety_factor=1.005)
    assert (res.n_min, res.n_safety, res.n, res.scenario) == (100, 101, 101, "ok")


def test_paper_min_thrust_need_not_give_ok_but_min_thrust_ok_does():
    # P = 100, w = 1, r = 0.072: d_safe = 0.216; side(11) = 0.8 sin(pi/11) = 0.2254 >= 0.216
    # > side(12) = 0.2071, so n_fit = 11. T = 5: n0 = 25, ns = 30: infeasible.
    # Paper: min thrust (100 + 11)/10 + 0.01 = 11.11. Fed back: n0 = ceil(100/10.11 = 9.89)
    # = 10, ns = 12 > 11 does not fit, n0 = 10 does -> only caution.
    # Exact: largest k with round(1.2 k) <= 11 is 9 (10.8 -> 11; k = 10 gives 12), so
    # min_thrust_ok = 1 + 100/9 = 12.111, which gives n0 = 9, ns = 11: ok.
    res = size_swarm(5.0, 0.072, 1.0, 100.0)
    assert (res.scenario, res.n_fit) == ("infeasible", 11)
    assert res.min_thrust == pytest.approx(11.11, rel=1e-12)
    back = size_swarm(res.min_thrust, 0.072, 1.0, 100.0)
    assert (back.n_min, back.n_safety, back.n, back.scenario) == (10, 12, 10, "caution")
    assert res.min_thrust_ok == pytest.approx(1 + 100 / 9, rel=1e-12)
    ok = size_swarm(res.min_thrust_ok, 0.072, 1.0, 100.0)
    assert (ok.n_min, ok.n, ok.scenario) == (9, 11, "ok")


def test_max_spread_rescues_a_case_the_paper_layout_rejects():
    # T = 10 (n0 = 6, ns = 7), r = 0.14 (d_safe = 0.42): paper layout infeasible (above).
    # max_spread hexagon: side 0.4/sin 60 = 0.4619 >= 0.42, fits; any heptagon on the face
    # has side <= min(W, H) tan(pi/7) = 0.3853 < 0.42 (incircle bound): caution, n = 6.
    res = size_swarm(10, 0.14, W_Q, P, layout="max_spread")
    assert (res.n, res.scenario) == (6, "caution")
    assert res.side_min == pytest.approx(0.4 / math.sin(math.pi / 3), rel=1e-12)
    assert res.max_radius == pytest.approx(side_length(7, DIMS, "max_spread") / 3.01)


def test_min_thrust_ok_is_the_least_float():
    res = size_swarm(10, 0.12, W_Q, P)
    T = res.min_thrust_ok
    assert size_swarm(T, 0.12, W_Q, P).scenario == "ok"
    assert size_swarm(math.nextafter(T, 0.0), 0.12, W_Q, P).scenario != "ok"


def test_engine_out_is_reported_but_does_not_change_n():
    res = size_swarm(10, 0.10, W_Q, P)
    assert (res.n, res.scenario) == (7, "ok")          # the paper's answer stands ...
    assert not res.engine_out.survives                 # ... though losing a quad is fatal
    lines = res.message.splitlines()
    assert lines[0].startswith("OK") and lines[-1].startswith("Engine out")
    assert "does NOT survive" in lines[-1]
    # one failure analysed by symmetry == all failures analysed
    full = engine_out(attachment_points(7, DIMS), P / G, W_Q / G, 10.0)
    assert res.engine_out.min_thrust == pytest.approx(full.min_thrust, rel=1e-9)


# =========================================================================== engine out
@pytest.mark.parametrize("thrust", [1.0, 10.0, 1e3, 1e9])
@pytest.mark.parametrize("m", [MQ, 0.0])
def test_triangle_never_survives(thrust, m):
    # The two remaining vertices span a line that misses the centroid, and the load point
    # (between the centroid and the failed vertex) lies on the failed vertex's side.
    res = engine_out(attachment_points(3, DIMS), M0, m, thrust)
    assert not res.survives and res.min_thrust == math.inf
    assert all(c.limiting is None and c.tensions is None for c in res.cases)


@pytest.mark.parametrize("thrust", [10.0, 1e6])
def test_square_never_survives_once_the_quad_has_weight(thrust):
    res = engine_out(attachment_points(4, DIMS), M0, MQ, thrust)
    assert not res.survives and res.min_thrust == math.inf


def test_square_with_massless_quads_survives_on_the_diagonal():
    # m = 0: the load point is the centre, on the diagonal of the two neighbours, which
    # carry m0 g / 2 each (the opposite quad cannot help: its moment has nothing to cancel it).
    res = engine_out(attachment_points(4, DIMS), M0, 0.0, 10.0)
    assert res.survives and res.min_thrust == pytest.approx(M0 * G / 2, rel=1e-9)


def test_single_quad_never_survives():
    res = engine_out(attachment_points(1, DIMS), M0, MQ, 1e6)
    assert not res.survives and res.min_thrust == math.inf


def test_hexagon_min_thrust_by_hand():
    # Fail vertex k; mirror symmetry about its axis lets the min-max allocation be symmetric
    # (averaging an optimum with its mirror image keeps it optimal): a on both neighbours
    # (at 60 deg from k), b on both second neighbours (120 deg), c opposite (180 deg).
    # Force: 2a + 2b + c = (m0 + m) g. Moment along k's axis (radius R):
    # R(a/2 + a/2 - b/2 - b/2 - c) = m g R  ->  a = m g + b + c, the largest tension.
    # So minimise b + c with 4b + 3c = (m0 + m) g - 2 m g: all on b, c = 0:
    # a = m g + (m0 - m) g / 4 = (m0 + 3 m) g / 4, and the thrust a + m g = (m0 + 7 m) g / 4
    # (16.640 N for the paper's masses). Independent of R, so both layouts agree.
    want = (M0 + 7 * MQ) * G / 4
    for layout in LAYOUTS:
        res = engine_out(attachment_points(6, DIMS, layout), M0, MQ, 20.0)
        assert res.survives and res.min_thrust == pytest.approx(want, rel=1e-9)
        assert res.margin == pytest.approx(20.0 - want, rel=1e-9)


def feasible(rho, m0, m, thrust, k):
    """Independent oracle: the spec's feasibility question, as a pure feasibility LP."""
    n, g = len(rho), G
    work = [i for i in range(n) if i != k]
    A_eq = np.vstack([np.ones(n - 1), rho[work, 0], rho[work, 1]])
    b_eq = [m0 * g + m[k] * g, m[k] * g * rho[k, 0], m[k] * g * rho[k, 1]]
    if any(thrust - m[i] * g < 0 for i in work):
        return False
    res = linprog(np.zeros(n - 1), A_eq=A_eq, b_eq=b_eq,
                  bounds=[(0.0, thrust - m[i] * g) for i in work], method="highs")
    return res.status == 0


@pytest.mark.parametrize("n, m", [(6, MQ), (8, MQ), (8, [0.3, 0.9, 0.5, 0.7, 0.2, 0.8, 0.4, 0.6]),
                                  (12, 0.2)])
def test_engine_out_lp_obeys_statics_and_min_thrust_is_tight(n, m):
    rho = attachment_points(n, DIMS)
    m = np.broadcast_to(np.asarray(m, float), (n,))
    thrust = 40.0
    res = engine_out(rho, M0, m, thrust)
    assert res.survives and math.isfinite(res.min_thrust)
    for c in res.cases:       # statics checked with numpy, independently of the LP
        k, T = c.failed, c.tensions
        work = np.arange(n) != k
        assert T[k] == pytest.approx(m[k] * G)
        assert T[work].sum() == pytest.approx(M0 * G + m[k] * G, rel=1e-10)
        np.testing.assert_allclose(T[work] @ rho[work, :2], m[k] * G * rho[k, :2],
                                   atol=1e-10 * M0 * G)
        f = T[work] + m[work] * G
        assert np.all(T[work] >= 0) and np.all(f <= thrust)
        assert f.max() == pytest.approx(c.required_thrust, rel=1e-12)
        assert c.margin == pytest.approx(thrust - c.required_thrust)
        assert c.limiting == np.flatnonzero(work)[np.argmax(f)]
    worst = res.worst.failed
    for scale, expect in ((1 + 1e-6, True), (1 - 1e-6, False)):
        T = res.min_thrust * scale
        assert engine_out(rho, M0, m, T).survives is expect
        assert feasible(rho, M0, m, T, worst) is expect
        assert all(feasible(rho, M0, m, T, k) for k in range(n)) is expect


@settings(max_examples=examples(100), deadline=None)
@given(n=st.integers(3, 12), m0=st.floats(0.1, 10.0), ratio=st.floats(0.0, 0.95))
def test_engine_out_matches_the_convex_hull_criterion(n, m0, ratio):
    # Regular polygon of circumradius R, equal masses: the load point sits at
    # m/(m0 + m) R towards the failed vertex; the chord of its neighbours is at R cos(2pi/n).
    # Some thrust survives iff m/(m0 + m) < cos(2 pi / n) (away from the boundary).
    m = ratio * m0 / (1 - ratio)        # so that m / (m0 + m) = ratio
    margin = math.cos(2 * math.pi / n) - ratio
    if abs(margin) < 1e-6:
        return
    res = engine_out(attachment_points(n, DIMS, "max_spread"), m0, m, 1e9, failures=(0,))
    assert math.isfinite(res.min_thrust) == (margin > 0)


@pytest.mark.parametrize("kw, name", [
    (dict(rho=np.zeros((3, 2))), "rho"), (dict(rho=np.full((3, 3), np.nan)), "rho"),
    (dict(rho="abc"), "rho"), (dict(m0=0.0), "m0"), (dict(m=-0.1), "m"),
    (dict(m=[0.1, 0.2]), "m"), (dict(m="heavy"), "m"),
    (dict(thrust=-1.0), "thrust"), (dict(thrust=math.inf), "thrust"), (dict(g=0.0), "g"),
    (dict(failures=[3]), "failures"), (dict(failures=[]), "failures"),
])
def test_engine_out_bad_input(kw, name):
    args = dict(rho=attachment_points(3, DIMS), m0=M0, m=MQ, thrust=10.0) | kw
    with pytest.raises(ValueError, match=rf"^{name} must"):
        engine_out(**args)


# =========================================================================== properties
def inputs():
    return dict(thrust=st.floats(0.5, 200.0), r=st.floats(0.01, 1.0), w=st.floats(0.5, 50.0),
                p=st.floats(0.5, 500.0), sf=st.floats(1.0, 3.0),
                W=st.floats(0.2, 2.0), H=st.floats(0.2, 2.0), layout=st.sampled_from(LAYOUTS))


def sized(thrust, r, w, p, sf, W, H, layout):
    return size_swarm(thrust, r, w, p, (W, H, 0.2), sf, layout)


@settings(max_examples=examples(200), deadline=None)
@given(**inputs())
def test_invariants(thrust, r, w, p, sf, W, H, layout):
    res = sized(thrust, r, w, p, sf, W, H, layout)
    assert res.scenario in SCENARIOS and res.message
    if res.scenario == "ok":
        assert res.n == res.n_safety and fits(res, res.n)   # the chosen n keeps d_safe
        assert res.max_radius is None and res.min_thrust is None
    elif res.scenario == "caution":
        assert res.n == res.n_min and fits(res, res.n) and not fits(res, res.n_safety)
    else:
        assert res.n == 0 and res.engine_out is None
    assert fits(res, res.n_fit) and (res.n_fit == MAX_COUNT or not fits(res, res.n_fit + 1))
    if res.n > 0:
        assert res.engine_out.n == res.n


@settings(max_examples=examples(200), deadline=None)
@given(t2=st.floats(0.5, 200.0), **inputs())
def test_n_min_non_increasing_in_thrust(t2, thrust, r, w, p, sf, W, H, layout):
    lo, hi = sorted((thrust, t2))
    a, b = (sized(t, r, w, p, sf, W, H, layout) for t in (lo, hi))
    inf = math.inf
    assert (b.n_min or inf) <= (a.n_min or inf)      # None: no count lifts anything


@settings(max_examples=examples(200), deadline=None)
@given(r2=st.floats(0.01, 1.0), **inputs())
def test_scenario_never_improves_with_radius(r2, thrust, r, w, p, sf, W, H, layout):
    small, large = sorted((r, r2))
    a, b = (sized(thrust, q, w, p, sf, W, H, layout) for q in (small, large))
    assert RANK[b.scenario] >= RANK[a.scenario]


@settings(max_examples=examples(200), deadline=None)
@given(**inputs())
def test_max_radius_fed_back_gives_ok(thrust, r, w, p, sf, W, H, layout):
    # Same thrust -> same n0 and ns; side(ns)/3.01 gives d_safe = 3 side/3.01 < side(ns),
    # so ns fits: always "ok". The spec gives no max radius exactly when the answer is
    # already "ok", or when T <= w (there is no ns; no radius helps); and this tool none for
    # an ns beyond MAX_COUNT. Those are the only exclusions, asserted here.
    res = sized(thrust, r, w, p, sf, W, H, layout)
    if res.max_radius is None:
        assert (res.scenario == "ok" or res.n_safety is None or res.n_safety > MAX_COUNT)
        return
    back = sized(thrust, res.max_radius, w, p, sf, W, H, layout)
    assert (back.scenario, back.n) == ("ok", res.n_safety)


@settings(max_examples=examples(200), deadline=None)
@given(**inputs())
def test_min_thrust_ok_fed_back_gives_ok_and_is_least(thrust, r, w, p, sf, W, H, layout):
    res = sized(thrust, r, w, p, sf, W, H, layout)
    if res.min_thrust_ok is None:
        # then no n0 = k can give a fitting ns (ns grows with k and no count above n_fit fits)
        assert not any(fits(res, n_safety_count(sf, k)) for k in range(1, res.n_fit + 1))
        return
    assert sized(res.min_thrust_ok, r, w, p, sf, W, H, layout).scenario == "ok"
    below = math.nextafter(res.min_thrust_ok, 0.0)
    assert sized(below, r, w, p, sf, W, H, layout).scenario != "ok"


@settings(max_examples=examples(200), deadline=None)
@given(**inputs())
def test_paper_min_thrust_at_least_lifts_with_n_fit_minus_one(thrust, r, w, p, sf, W, H, layout):
    # T - w = (P + w)/(n_fit - 1) + 0.01 > P/(n_fit - 1), so n0 <= n_fit - 1 at the paper's
    # thrust: the answer is then never "infeasible" where smaller counts fit (the paper
    # layout's side shrinks with n). For n_fit == 1 the spec's P + w is the exact edge
    # (n0 = 1 only if (P + w) - w rounds back to P), so it is not tested here.
    res = sized(thrust, r, w, p, sf, W, H, layout)
    if res.min_thrust is None or res.n_fit < 2:
        return
    back = sized(res.min_thrust, r, w, p, sf, W, H, layout)
    assert back.n_min <= res.n_fit - 1
    if layout == "paper":
        assert back.scenario != "infeasible"


# =========================================================================== bad input
GOOD = dict(thrust=10.0, quad_radius=0.1, quad_weight=W_Q, payload_weight=P, dims=DIMS,
            safety_factor=1.2, layout="paper")


@pytest.mark.parametrize("name, bad, rng", [
    ("thrust", 0.0, "> 0"), ("thrust", -3.0, "> 0"), ("thrust", math.nan, "> 0"),
    ("thrust", math.inf, "> 0"), ("thrust", "10", "> 0"), ("thrust", True, "> 0"),
    ("quad_radius", 0.0, "> 0"), ("quad_radius", -0.1, "> 0"), ("quad_radius", math.inf, "> 0"),
    ("quad_weight", 0.0, "> 0"), ("quad_weight", math.nan, "> 0"),
    ("payload_weight", -1.0, "> 0"), ("payload_weight", None, "> 0"),
    ("dims", (1.0, 0.8), "> 0"), ("dims", (1.0, 0.0, 0.2), "> 0"),
    ("dims", (1.0, math.inf, 0.2), "> 0"),
    ("safety_factor", 0.99, ">= 1"), ("safety_factor", math.nan, ">= 1"),
    ("safety_factor", -2, ">= 1"),
    ("layout", "circle", "one of"), ("g", 0.0, "> 0"),
])
def test_bad_input_names_argument_and_range(name, bad, rng):
    with pytest.raises(ValueError, match=rf"^{name} must") as exc:
        size_swarm(**(GOOD | {name: bad}))
    assert rng in str(exc.value)


def test_safety_factor_one_is_allowed():
    # SF = 1: ns = n0 = 6; d_safe 0.36 <= side(6) -> 6, ok
    assert size_swarm(**(GOOD | dict(quad_radius=0.12, safety_factor=1.0))).scenario == "ok"


# =========================================================================== CLI
PAPER_ARGS = ["--quad-weight", "7.4066", "--payload-weight", "14.715"]


def test_cli_prints_table_recommendation_and_engine_out(capsys):
    assert main(["--thrust", "10", "--radius", "0.12", *PAPER_ARGS]) == 0
    out = capsys.readouterr().out
    for text in ("n (0 = not feasible)       6   (caution)", "0.115318", "11.84 N",
                 "CAUTION", "Recommendation (paper)", "Engine out"):
        assert text in out


def test_cli_masses_in_kg(capsys):
    assert main(["--thrust", "10", "--radius", "0.10", "--quad-mass", "0.755",
                 "--payload-mass", "1.5"]) == 0
    assert "OK: use n = 7 quads" in capsys.readouterr().out


def test_cli_printed_min_thrust_ok_is_ok(capsys):
    # d_safe = 0.36: counts 1..6 fit; largest k with round(1.2 k) <= 6 is 5 (6.0), so the
    # least 'ok' thrust is w + P/5 = 10.3496 N, printed rounded UP, and it gives n = ns = 6.
    main(["--thrust", "10", "--radius", "0.12", *PAPER_ARGS])
    line = next(s for s in capsys.readouterr().out.splitlines() if s.startswith("Least thrust"))
    T = line.split(":")[1].split()[0]
    assert float(T) == pytest.approx(W_Q + P / 5, abs=1e-4) and float(T) >= W_Q + P / 5
    main(["--thrust", T, "--radius", "0.12", *PAPER_ARGS])
    assert "OK: use n = 6 quads" in capsys.readouterr().out


@pytest.mark.parametrize("T, r, layout", [("10", "0.10", "paper"),       # ok, 7 quads
                                          ("10", "0.16", "max_spread"),  # rejected ns = 7
                                          ("5", "0.1", "paper")])        # T < w: no quads
def test_cli_plot_writes_png(tmp_path, capsys, T, r, layout):
    path = tmp_path / "layout.png"
    assert main(["--thrust", T, "--radius", r, *PAPER_ARGS, "--plot", str(path),
                 "--layout", layout]) == 0
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_cli_table(tmp_path, capsys):
    csv = tmp_path / "rows.csv"
    csv.write_text("# the paper's rows\nthrust,radius\n10,0.10\n10,0.12\n\n14,0.18\n25,0.50\n")
    assert main(["--table", str(csv), *PAPER_ARGS]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = [s.split() for s in lines[2:]]
    assert [(r[0], r[4], r[5]) for r in rows] == [("10", "7", "ok"), ("10", "6", "caution"),
                                                  ("14", "4", "ok"), ("25", "1", "ok")]
    assert rows[1][6:8] == ["0.115318", "11.84"]


@pytest.mark.parametrize("argv, text", [
    (["--thrust", "-1", "--radius", "0.1", *PAPER_ARGS], "thrust must be"),
    (["--thrust", "10", "--radius", "0.1", "--payload-weight", "14.7"], "--quad-mass"),
    (["--thrust", "10", "--radius", "0.1", "--quad-mass", "1", *PAPER_ARGS], "not allowed"),
    (["--thrust", "10", *PAPER_ARGS], "--radius"),
    (["--thrust", "abc", "--radius", "0.1", *PAPER_ARGS], "invalid float"),
    (["--thrust", "10", "--radius", "0.1", *PAPER_ARGS, "--safety-factor", "0.5"],
     "--safety-factor must be a finite number >= 1"),
    (["--thrust", "10", "--radius", "0", *PAPER_ARGS], "--radius must be a finite number > 0 (m)"),
    (["--thrust", "10", "--radius", "0.1", *PAPER_ARGS, "--layout", "ring"], "invalid choice"),
    (["--thrust", "10", "--radius", "0.1", "--quad-mass", "-1", "--payload-mass", "1"],
     "--quad-mass must be"),
    (["--table", "/nonexistent/rows.csv", *PAPER_ARGS], "No such file"),
])
def test_cli_bad_input_exits_nonzero_with_message(capsys, argv, text):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code != 0
    assert text in capsys.readouterr().err


def test_cli_bad_csv_row_names_the_line(tmp_path, capsys):
    csv = tmp_path / "rows.csv"
    csv.write_text("thrust,radius\n10,0.1\n10,oops\n")
    with pytest.raises(SystemExit) as exc:
        main(["--table", str(csv), *PAPER_ARGS])
    assert exc.value.code != 0 and "rows.csv:3" in capsys.readouterr().err
    csv.write_text("10,0.1\n-10,0.1\n")
    with pytest.raises(SystemExit):
        main(["--table", str(csv), *PAPER_ARGS])
    assert "rows.csv:2: --thrust must be" in capsys.readouterr().err


def test_python_dash_m_help_states_units(capsys, monkeypatch):
    # ``python -m slung_env.design --help``, run in-process (a subprocess would pay
    # for importing the whole package again)
    monkeypatch.setattr(sys, "argv", ["slung-size", "--help"])
    with warnings.catch_warnings(), pytest.raises(SystemExit) as exc:
        warnings.simplefilter("ignore", RuntimeWarning)  # "found in sys.modules": expected
        runpy.run_module("slung_env.design", run_name="__main__")
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for unit in ("(N", "(m)", "(kg)", "m/s^2"):
        assert unit in out


# =========================================================================== SystemParams
def test_system_params_of_the_sized_swarm():
    res = size_swarm(14, 0.18, MQ * G, M0 * G)           # the paper's row: 4 quads
    p = res.system_params(l=1.5)
    assert p.n == 4 and p.m0 == pytest.approx(M0) and np.allclose(p.m, MQ)
    np.testing.assert_array_equal(p.rho, attachment_points(4, DIMS))
    assert np.all(p.l == 1.5)
    # static hover with equal thrusts: each link carries m0 g / n and the moments cancel
    np.testing.assert_allclose((p.m0 * p.g / p.n) * p.rho[:, :2].sum(axis=0), 0.0, atol=1e-12)
    J = np.diag([0.01, 0.01, 0.02])
    assert np.array_equal(res.system_params(quad_inertia=J, m0=M0).J[0], J)


def test_system_params_errors():
    with pytest.raises(ValueError, match="n == 0"):
        size_swarm(10, 0.14, W_Q, P).system_params()
    with pytest.raises(ValueError, match="^m0"):
        size_swarm(14, 0.18, W_Q, P).system_params(m0=2.0)


@pytest.mark.parametrize("T, r, layout, n", [(14, 0.18, "paper", 4), (10, 0.14, "max_spread", 6)])
def test_sized_swarm_hovers_under_constant_thrust(T, r, layout, n):
    from agents.constant_thrust import hover_check

    params = size_swarm(T, r, W_Q, P, layout=layout).system_params()
    assert params.n == n
    result = hover_check(params, duration=10.0, dt=0.005)
    assert result.passed, result.max_drift
