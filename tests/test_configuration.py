"""Hover layouts (spec configuration.md section 1, and the "max_spread" layout of section 3)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slung_env.design.layouts import LAYOUTS, attachment_points, side_length
from slung_env.params import SystemParams
from .examples import examples

DIMS = (1.0, 0.8, 0.2)


# --------------------------------------------------------------------------- paper layout
def test_layouts():
    assert LAYOUTS[0] == "paper" and "max_spread" in LAYOUTS


def test_paper_n1_centre_on_top_face():
    np.testing.assert_array_equal(attachment_points(1, DIMS), [[0.0, 0.0, -0.1]])
    assert side_length(1, DIMS) == 0.0


def test_paper_n2_and_n3_spec_points():
    np.testing.assert_allclose(attachment_points(2, DIMS)[:, :2], [[0.4, 0.0], [-0.4, 0.0]],
                               atol=1e-15)
    # spec: (-0.2309, +-0.4), (0.4619, 0); vertex order follows t_k = -30, 90, 210 deg
    np.testing.assert_allclose(attachment_points(3, DIMS)[:, :2],
                               [[-0.2309, 0.4], [0.4619, 0.0], [-0.2309, -0.4]], atol=1e-4)


@pytest.mark.parametrize("n, side", [(2, 0.8), (3, 0.8), (4, 0.5657), (5, 0.4702), (6, 0.4),
                                     (7, 0.3471), (8, 0.3061)])
def test_paper_side_lengths_spec_table(n, side):
    assert side_length(n, DIMS) == pytest.approx(side, abs=5e-5)
    if n >= 4:
        assert side_length(n, DIMS) == pytest.approx(0.8 * math.sin(math.pi / n), rel=1e-13)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_side_length_is_the_distance_of_the_first_two_points(layout):
    for n in range(2, 61):
        rho = attachment_points(n, DIMS, layout)
        assert side_length(n, DIMS, layout) == float(np.linalg.norm(rho[1, :2] - rho[0, :2]))


def test_paper_triangle_kept_verbatim_even_where_it_leaves_a_square_face():
    """Spec section 1 is the authority: its n = 3 circumradius min(W, H)/2/cos(30 deg) pokes
    out of a face narrower than 2/sqrt(3) of its height. Documented, not "fixed" (the
    max_spread layout is the one that always stays on the face)."""
    rho = attachment_points(3, (1.0, 1.0, 0.2))
    assert rho[:, 0].max() == pytest.approx(1 / math.sqrt(3))  # > 0.5 = W/2
    assert np.all(np.abs(attachment_points(3, (1.0, 1.0, 0.2), "max_spread")[:, :2]) <= 0.5)


# --------------------------------------------------------------------------- both layouts
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("n", range(1, 13))
def test_regular_polygon_centred_equilibrium(layout, n):
    """Hover needs the attachment centroid at the payload CoM (equal thrusts, zero moment);
    a regular polygon: equal radii, equal sides, consecutive points adjacent."""
    rho = attachment_points(n, DIMS, layout)
    assert rho.shape == (n, 3) and np.all(rho[:, 2] == -0.1)
    np.testing.assert_allclose(rho[:, :2].sum(axis=0), 0.0, atol=1e-14)
    if n >= 2:
        radii = np.linalg.norm(rho[:, :2], axis=1)
        np.testing.assert_allclose(radii, radii[0], rtol=1e-12)
        sides = np.linalg.norm(rho[:, :2] - np.roll(rho[:, :2], -1, axis=0), axis=1)
        np.testing.assert_allclose(sides, side_length(n, DIMS, layout), rtol=1e-12)
        pair = np.linalg.norm(rho[:, None, :2] - rho[None, :, :2], axis=-1)
        assert pair[~np.eye(n, dtype=bool)].min() == pytest.approx(sides[0], rel=1e-12)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_system_params_accepts_layout(layout):
    p = SystemParams.from_layout(5, DIMS, layout=layout)
    np.testing.assert_array_equal(p.rho, attachment_points(5, DIMS, layout))


@pytest.mark.parametrize("bad, name", [(dict(n=0), "n"), (dict(n=2.0), "n"), (dict(n=True), "n"),
                                       (dict(dims=(1.0, 0.8)), "dims"),
                                       (dict(dims=(1.0, -0.8, 0.2)), "dims"),
                                       (dict(dims=(1.0, math.nan, 0.2)), "dims"),
                                       (dict(layout="circle"), "layout")])
@pytest.mark.parametrize("fn", [attachment_points, side_length])
def test_bad_input_names_the_argument(fn, bad, name):
    kw = dict(n=4, dims=DIMS, layout="paper") | bad
    with pytest.raises(ValueError, match=rf"^{name} must"):
        fn(**kw)


# --------------------------------------------------------------------------- max spread
def brute_force_radius(n, W, H, samples=20001):
    """Independent oracle: every vertex of every sampled rotation (no flanking shortcut)."""
    phi = np.linspace(0.0, 2 * math.pi / n, samples)[:, None] + 2 * math.pi * np.arange(n) / n
    c, s = np.abs(np.cos(phi)), np.abs(np.sin(phi))
    with np.errstate(divide="ignore"):
        return np.minimum(W / 2 / c, H / 2 / s).min(axis=1).max()


def circumradius(n, dims, layout):
    return float(np.linalg.norm(attachment_points(n, dims, layout)[0, :2]))


@pytest.mark.parametrize("dims", [DIMS, (1.0, 1.0, 0.1), (0.3, 2.0, 0.1), (1.7, 0.2, 0.5)])
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 7, 8, 9, 12, 13, 25])
def test_max_spread_is_the_optimum(n, dims):
    W, H, _ = dims
    R = circumradius(n, dims, "max_spread")
    brute = brute_force_radius(n, W, H)
    assert R >= brute * (1 - 1e-12)               # nothing sampled beats it ...
    assert R <= brute * (1 + 2e-4)                # ... and the sampling gets close to it
    assert R <= min(W, H) / 2 / math.cos(math.pi / n) * (1 + 1e-12)  # incircle bound
    assert R <= math.hypot(W, H) / 2 * (1 + 1e-12)


@pytest.mark.parametrize("n, dims, side", [
    # n = 2: the two points span the diagonal, side sqrt(W^2 + H^2)
    (2, DIMS, math.hypot(1.0, 0.8)),
    # n = 4: the axis-aligned square of side min(W, H) (it achieves the incircle bound
    # R cos(pi/4) = min(W, H)/2, which no rotation can beat)
    (4, DIMS, 0.8),
    # n = 6 on 1 x 0.8: vertices at 0, 60, ... deg, top and bottom edges flush at y = +-0.4:
    # R = 0.4 / sin 60 = 0.4 / cos 30 (the incircle bound again), x extent R = 0.462 <= 0.5;
    # side = R
    (6, DIMS, 0.4 / math.sin(math.pi / 3)),
    # n = 8 in a unit square: four edges flush on the four sides, R = 0.5 / cos 22.5 deg,
    # side = 2 R sin 22.5 = tan 22.5 deg (incircle bound achieved)
    (8, (1.0, 1.0, 0.1), math.tan(math.pi / 8)),
])
def test_max_spread_hand_values(n, dims, side):
    assert side_length(n, dims, "max_spread") == pytest.approx(side, rel=1e-12)


@settings(max_examples=examples(200), deadline=None)
@given(n=st.integers(1, 40), W=st.floats(0.05, 5.0), H=st.floats(0.05, 5.0),
       Z=st.floats(0.01, 1.0))
def test_max_spread_inside_face_and_never_smaller_than_paper(n, W, H, Z):
    dims = (W, H, Z)
    rho = attachment_points(n, dims, "max_spread")
    assert np.all(np.abs(rho[:, 0]) <= W / 2) and np.all(np.abs(rho[:, 1]) <= H / 2)
    assert np.all(rho[:, 2] == -Z / 2)
    paper = attachment_points(n, dims, "paper")
    # Compare where the paper's polygon is itself on the face (its n = 3 triangle may poke
    # out, see above). Equality happens (n = 3 on 1 x 0.8, n = 6 ...), both then touching
    # the boundary, so allow rounding.
    if np.all(np.abs(paper[:, 0]) <= W / 2 * (1 + 1e-12)) and \
            np.all(np.abs(paper[:, 1]) <= H / 2 * (1 + 1e-12)):
        assert circumradius(n, dims, "max_spread") >= circumradius(n, dims, "paper") * (1 - 1e-12)
        assert side_length(n, dims, "max_spread") >= side_length(n, dims, "paper") * (1 - 1e-12)
