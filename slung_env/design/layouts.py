"""Hover layouts: where the links attach on the payload (spec ``shared/spec/configuration.md``
sections 1 and 3).

Units: lengths in metres (m). Frames: attachment points ``rho`` are in the payload body
frame: origin at the payload centre of mass, x along the box's W side, y along its H side,
**e3 pointing DOWN**, so the top face of a box ``dims = (W, H, Z)`` is at ``z = -Z/2`` and a
quad hovering on a vertical link of length l sits at ``rho_i - l e3``.

``attachment_points``, ``side_length``
    The hover layouts: ``"paper"`` (spec section 1, the default) and ``"max_spread"`` (the
    largest centred regular polygon, over rotations, inside the top face; section 3).
``check_link_tilt``, ``link_directions``, ``quad_polygon_side``, ``fit_tilt``
    Tilted links (``docs/tilted_links.md``): each link leaves its attachment point tilted by
    ``theta`` from the vertical, radially outward from the payload's centre of mass, so the
    quads sit on a polygon of circumradius ``r + l sin(theta)``.

Only numpy: ``slung_env.params`` imports this module, so it imports nothing of the package.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Sequence

import numpy as np

LAYOUTS = ("paper", "max_spread")


# =========================================================================== validation
def _check_n(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    return int(n)


def _check_dims(dims) -> tuple[float, float, float]:
    d = np.asarray(dims, dtype=np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise ValueError(f"dims must be three finite sizes > 0 (x, y, z) in metres, got {dims!r}")
    return float(d[0]), float(d[1]), float(d[2])


def _check_layout(layout: str) -> str:
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    return layout


# =========================================================================== layouts
def _paper_vertices(n: int, W: float, H: float, k: np.ndarray):
    """x, y of vertices k of the paper's polygon (spec section 1), n >= 2."""
    ang = (n - 2) * math.pi / n
    theta = -ang / 2.0 + k * 2.0 * math.pi / n
    if n == 3:
        r = min(W, H) / 2.0 / math.cos(ang / 2.0)
        return r * np.sin(theta), r * np.cos(theta)
    r = min(W, H) / 2.0
    return r * np.cos(theta), r * np.sin(theta)


_AXES = np.array([0.0, 0.5, 1.0, 1.5]) * math.pi
_GRID = 1024          # rotations sampled on [0, pi/n] before the golden-section polish
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def _boundary_distance(alpha, W: float, H: float):
    """Distance from the centre of the W x H rectangle to its boundary along angle alpha."""
    with np.errstate(divide="ignore"):
        return np.minimum(0.5 * W / np.abs(np.cos(alpha)), 0.5 * H / np.abs(np.sin(alpha)))


def _fit_radius(phi, n: int, W: float, H: float):
    """Largest circumradius of a centred regular n-gon with a vertex at angle ``phi`` that
    fits the rectangle (closed form): the least boundary distance over its vertices.

    The boundary distance has its minima on the axes (0, pi/2, pi, 3pi/2) and grows
    monotonically towards the corners, so the least one over all n vertices is attained by
    a vertex flanking an axis: only those 8 are evaluated, whatever n.
    """
    step = 2.0 * math.pi / n
    phi = np.asarray(phi, dtype=np.float64)[..., None]
    first = phi + np.ceil((_AXES - phi) / step) * step  # first vertex at/after each axis
    alpha = np.concatenate([first, first - step], axis=-1)
    return np.min(_boundary_distance(alpha, W, H), axis=-1)


@lru_cache(maxsize=4096)
def _max_spread_polygon(n: int, W: float, H: float) -> tuple[float, float]:
    """(R, phi) of the largest centred regular n-gon inside W x H over rotations phi.

    The fit radius is periodic in phi with period 2 pi / n and even (the rectangle is
    symmetric about the x axis), so phi in [0, pi/n] covers every rotation. It is sampled
    on a grid of ``_GRID + 1`` points, then the best cell and its neighbours are polished by
    golden-section search to machine precision (the fit radius is a minimum of a few smooth
    branches: unimodal on a cell that fine). The best value seen is kept.
    """
    grid = np.linspace(0.0, math.pi / n, _GRID + 1)
    values = _fit_radius(grid, n, W, H)
    i = int(np.argmax(values))
    best_r, best_phi = float(values[i]), float(grid[i])
    f = lambda p: float(_fit_radius(p, n, W, H))  # noqa: E731
    a, b = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, _GRID)])
    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(200):
        if b - a <= 4.0 * np.spacing(max(abs(a), abs(b), 1.0)):
            break
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = f(d)
    for p, v in ((c, fc), (d, fd)):
        if v > best_r:
            best_r, best_phi = v, p
    return best_r, best_phi


def _max_spread_vertices(n: int, W: float, H: float, k: np.ndarray):
    R, phi = _max_spread_polygon(n, W, H)
    alpha = phi + k * 2.0 * math.pi / n
    # The optimum touches the boundary; clip the last-bit rounding so no point leaves it.
    return (np.clip(R * np.cos(alpha), -W / 2.0, W / 2.0),
            np.clip(R * np.sin(alpha), -H / 2.0, H / 2.0))


def _vertices(n: int, W: float, H: float, layout: str, k: np.ndarray):
    if n == 1:
        return np.zeros(k.shape), np.zeros(k.shape)
    if layout == "paper":
        return _paper_vertices(n, W, H, k)
    return _max_spread_vertices(n, W, H, k)


def attachment_points(n: int, dims: Sequence[float], layout: str = "paper") -> np.ndarray:
    """Attachment points ``rho`` (n, 3) of the hover layout on the payload's top face.

    ``dims = (W, H, Z)`` are the payload box's x, y, z sizes (m). ``layout="paper"`` is the
    seed paper's regular polygon (spec section 1): n = 1 at the centre; n = 3 with
    circumradius ``min(W, H) / 2 / cos(ang/2)`` and vertices ``(r sin t, r cos t)``; any
    other n with circumradius ``min(W, H) / 2`` and vertices ``(r cos t, r sin t)``, where
    ``ang = (n - 2) pi / n`` and ``t_k = -ang/2 + 2 pi k / n``.

    ``layout="max_spread"`` is the largest centred regular n-gon, over rotations, inside
    the W x H face (vertex k at angle ``phi + 2 pi k / n``, see ``_max_spread_polygon``):
    n = 2 spans the diagonal, n = 4 is the axis-aligned square of side min(W, H), and for
    any n its circumradius is at least the inscribed circle's ``min(W, H) / 2``.
    Consecutive points are adjacent vertices in both layouts.
    """
    n = _check_n(n)
    W, H, Z = _check_dims(dims)
    _check_layout(layout)
    rho = np.zeros((n, 3))
    rho[:, 2] = -Z / 2.0
    rho[:, 0], rho[:, 1] = _vertices(n, W, H, layout, np.arange(n))
    return rho


def side_length(n: int, dims: Sequence[float], layout: str = "paper") -> float:
    """Distance (m) between adjacent attachment points of the layout (0 for n = 1).

    Computed from the first two vertices only, so it is cheap for any n.
    """
    n = _check_n(n)
    W, H, _ = _check_dims(dims)
    _check_layout(layout)
    if n == 1:
        return 0.0
    x, y = _vertices(n, W, H, layout, np.arange(2))
    return float(np.linalg.norm([x[1] - x[0], y[1] - y[0]]))


# =========================================================================== tilted links
def check_link_tilt(value, name: str = "link_tilt", unit: str = "rad") -> float:
    """A link tilt angle in [0, 90 degrees), as a float in ``unit`` ("rad" or "deg"); else
    ValueError naming ``name`` and the allowed range."""
    top = 90.0 if unit == "deg" else math.pi / 2.0
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    x = float(value) if ok else math.nan
    if not (math.isfinite(x) and 0.0 <= x < top):
        rng = "[0, 90) degrees" if unit == "deg" else "[0, pi/2) rad (0 <= tilt < 90 degrees)"
        raise ValueError(f"{name} must be a finite angle in {rng}, got {value!r}")
    return x


def link_directions(rho, link_tilt: float) -> np.ndarray:
    """Unit link directions ``q_i`` (n, 3), inertial with ``R0 = I``, for links tilted by
    ``link_tilt`` (rad) radially outward from the payload's centre of mass::

        q_i = cos(theta) e3 - sin(theta) u_i,    u_i = rho_i,xy / |rho_i,xy|

    (``q_i`` points FROM quad i TO its attachment point, e3 down, so the quad sits at
    ``rho_i - l q_i = rho_i + l sin(theta) u_i - l cos(theta) e3``: outward and above).
    ``link_tilt = 0`` gives ``q_i = e3`` exactly. A tilt > 0 needs every attachment point
    off the vertical through the centre of mass (else ValueError).
    """
    rho = np.asarray(rho, dtype=np.float64)
    theta = check_link_tilt(link_tilt)
    q = np.zeros((rho.shape[0], 3))
    q[:, 2] = 1.0
    if theta == 0.0:
        return q
    r = np.hypot(rho[:, 0], rho[:, 1])
    scale = max(float(np.max(np.abs(rho))), 1e-300)
    if np.any(r <= 1e-12 * scale):
        bad = np.flatnonzero(r <= 1e-12 * scale).tolist()
        raise ValueError(f"link_tilt = {link_tilt!r} > 0 needs every attachment point off the "
                         "vertical through the payload's centre of mass (the outward direction "
                         f"is undefined for rho{bad} = {rho[bad].round(6).tolist()}); use "
                         "link_tilt = 0")
    s, c = math.sin(theta), math.cos(theta)
    q[:, 0] = -s * rho[:, 0] / r
    q[:, 1] = -s * rho[:, 1] / r
    q[:, 2] = c
    return q


def quad_polygon_side(n: int, dims: Sequence[float], layout: str = "paper",
                      link_tilt: float = 0.0, l: float = 1.0) -> float:
    """Distance (m) between adjacent QUADS of the layout with links of length ``l`` (m)
    tilted by ``link_tilt`` (rad): both layouts are centred regular polygons, so the quads
    sit on one of circumradius ``r + l sin(theta)`` and the side scales by
    ``(r + l sin(theta)) / r``. ``link_tilt = 0`` is ``side_length`` exactly."""
    side = side_length(n, dims, layout)
    theta = check_link_tilt(link_tilt)
    if theta == 0.0 or n == 1:
        return side
    r = side / (2.0 * math.sin(math.pi / n))
    return side * (r + l * math.sin(theta)) / r


def fit_tilt(n: int, dims: Sequence[float], d_safe: float, layout: str = "paper",
             l: float = 1.0, max_tilt: float = 0.0) -> float | None:
    """The smallest link tilt (rad) in ``[0, max_tilt]`` at which ``n`` quads on links of
    length ``l`` (m) are at least ``d_safe`` (m) apart (``quad_polygon_side``), or None.

    0 where the vertical layout already fits; else
    ``asin((d_safe / (2 sin(pi/n)) - r) / l)`` (r the attachment circumradius), raised to
    the least float at which ``quad_polygon_side >= d_safe`` holds in floating point.
    """
    n = _check_n(n)
    if n == 1 or side_length(n, dims, layout) >= d_safe:
        return 0.0
    side = side_length(n, dims, layout)
    r = side / (2.0 * math.sin(math.pi / n))
    need = (d_safe / (2.0 * math.sin(math.pi / n)) - r) / l
    if need >= 1.0:
        return None
    theta = math.asin(need)
    while quad_polygon_side(n, dims, layout, theta, l) < d_safe:
        theta = math.nextafter(theta, math.inf)
    while theta > 0.0 and quad_polygon_side(n, dims, layout, math.nextafter(theta, 0.0),
                                            l) >= d_safe:
        theta = math.nextafter(theta, 0.0)
    return theta if theta <= max_tilt else None
