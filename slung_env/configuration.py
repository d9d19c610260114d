"""Hover configuration and swarm sizing (spec: ``shared/spec/configuration.md``).

Units: SI throughout. Forces in newtons (N), lengths in metres (m), masses in kilograms
(kg), gravity in m/s^2. ``thrust`` always means the *capability* of one quadrotor (its
maximum total thrust), never its hover thrust.

Frames: attachment points ``rho`` are in the payload body frame: origin at the payload
centre of mass, x along the box's W side, y along its H side, **e3 pointing DOWN**, so the
top face of a box ``dims = (W, H, Z)`` is at ``z = -Z/2`` and a quad hovering on a vertical
link of length l sits at ``rho_i - l e3``.

Contents
--------
``attachment_points``, ``side_length``
    The hover layouts: ``"paper"`` (spec section 1, the default) and ``"max_spread"`` (the
    largest centred regular polygon, over rotations, inside the top face; section 3).
``size_swarm``
    The seed paper's count rules made exact (section 2) -> ``SizingResult``, which also
    carries the least thrust that really gives "ok" and an engine-out verdict.
``engine_out``
    Does a static hover survive the loss of any one quad (section 3)? One LP per failure.
``main``
    The ``slung-size`` command line (``python -m slung_env.configuration --help``).
"""

from __future__ import annotations

import argparse
import csv
import decimal
import math
import numbers
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Iterable, Sequence

import numpy as np

from .params import G, PAPER_DIMS, QuadParams, SystemParams

LAYOUTS = ("paper", "max_spread")

#: Counts above this never "fit": far beyond any real swarm, and it keeps every count a
#: small integer (and the engine-out LP small) whatever the inputs.
MAX_COUNT = 1_000

#: The paper's margins in its recommendations: radius ``side / 3.01``, thrust ``+ 0.01 N``.
RADIUS_DIVISOR = 3.01
THRUST_MARGIN = 0.01

SCENARIOS = ("ok", "caution", "infeasible")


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


def _check_number(name: str, value, unit: str, minimum: float = 0.0,
                  inclusive: bool = False) -> float:
    """A finite real number > minimum (>= with ``inclusive``), else ValueError naming it."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    x = float(value) if ok else math.nan
    if not math.isfinite(x) or (x < minimum if inclusive else x <= minimum):
        bound = f"{'>=' if inclusive else '>'} {minimum:g}"
        raise ValueError(f"{name} must be a finite number {bound} ({unit}), got {value!r}")
    return x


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


# =========================================================================== counting rules
def round_half_up(x) -> int:
    """Round to the nearest integer, halves up (2.5 -> 3, not Python's banker's 2).

    A float is taken as the decimal number it prints as (``repr``), so ``1.005 * 100``
    written exactly as ``Decimal('100.5')`` rounds to 101; ``decimal.Decimal`` is exact.
    """
    d = x if isinstance(x, decimal.Decimal) else decimal.Decimal(repr(float(x)))
    with decimal.localcontext() as ctx:
        ctx.prec = max(28, d.adjusted() + 10)
        return int(d.to_integral_value(rounding=decimal.ROUND_HALF_UP))


def n_min_count(P: float, T: float, w: float) -> int | None:
    """``n0 = ceil(P / (T - w))``: quads needed without safety factor (None if none do:
    ``T <= w``, or a net lift per quad so small the count overflows)."""
    if T <= w:
        return None
    ratio = P / (T - w)
    return math.ceil(ratio) if math.isfinite(ratio) else None


def n_safety_count(safety_factor: float, n0: int) -> int:
    """``ns = round_half_up(SF * n0)``, SF taken as the decimal number it is written as."""
    return round_half_up(decimal.Decimal(repr(float(safety_factor))) * n0)


class _Fit:
    """Which counts fit a layout at a safety distance: ``n == 1 or side(n) >= d_safe``."""

    def __init__(self, dims, layout: str, d_safe: float):
        self.dims, self.layout, self.d_safe = dims, layout, d_safe
        self._side: dict[int, float] = {}

    def side(self, n: int) -> float:
        if n not in self._side:
            self._side[n] = side_length(n, self.dims, self.layout)
        return self._side[n]

    def __call__(self, n: int) -> bool:
        return n == 1 or (2 <= n <= MAX_COUNT and self.side(n) >= self.d_safe)

    def largest(self) -> int:
        """``n_fit``: the largest n >= 2 that fits (1 if none), n <= MAX_COUNT.

        Bounds: a regular n-gon inside the face contains its incircle, of radius R cos(pi/n)
        <= min(W, H)/2, so side(n) = 2 R sin(pi/n) <= min(W, H) tan(pi/n) for n >= 3 in both
        layouts; and side(n) >= min(W, H) sin(pi/n) (the inscribed-circle polygon). Counting
        down from the upper bound therefore reaches the answer within a few steps.
        """
        m = min(self.dims[0], self.dims[1])
        x = math.atan(self.d_safe / m)
        top = MAX_COUNT if x < math.pi / MAX_COUNT else min(MAX_COUNT, int(math.pi / x) + 1)
        for n in range(top, 2, -1):
            if self(n):
                return n
        return 2 if self(2) else 1


# =========================================================================== engine out
def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class FailureCase:
    """Static hover after quad ``failed`` (index k) loses all thrust.

    ``required_thrust`` (N): the least per-quad thrust capability for which this failure
    leaves a static hover, ``inf`` where none does. ``margin`` (N): ``thrust -
    required_thrust``, the largest achievable tension margin ``min_i (T - m_i g - T_i)``
    over the working quads (>= 0: survives; ``-inf``: never). ``limiting``: the working
    quad that needs the most thrust in that allocation (None where none exists).
    ``tensions`` (n,) N: link tensions of that allocation; the failed quad's entry is its
    weight ``m_k g``, which its link pulls DOWN, while the others pull UP. None if none.
    """

    failed: int
    required_thrust: float
    margin: float
    limiting: int | None
    tensions: np.ndarray | None = field(repr=False, compare=False)


@dataclass(frozen=True)
class EngineOutResult:
    """Single-quad failure analysis of a layout at thrust capability ``thrust`` (N).

    ``survives``: every analysed failure leaves a static hover. ``min_thrust`` (N): the
    least capability for which it does (``math.inf`` if none). ``cases``: one
    ``FailureCase`` per analysed failure; ``worst`` the one with the least margin.
    """

    n: int
    thrust: float
    survives: bool
    min_thrust: float
    cases: tuple[FailureCase, ...]

    @property
    def worst(self) -> FailureCase:
        return min(self.cases, key=lambda c: c.margin)

    @property
    def margin(self) -> float:
        """Worst-case tension margin (N) over the failures: ``thrust - min_thrust``."""
        return self.worst.margin

    def summary(self) -> str:
        head = "Engine out (one quad loses all thrust and hangs from its link):"
        if self.n == 1:
            return f"{head} NOT survivable: a single quad has no backup."
        if math.isinf(self.min_thrust):
            return (f"{head} NOT survivable at any thrust: the load point (payload plus the "
                    "hanging quad) lies outside the support polygon of the remaining "
                    "attachment points.")
        w = self.worst
        need = f"needs >= {_ceil_to(self.min_thrust, 2):.2f} N per quad"
        if self.survives:
            return (f"{head} survives the loss of any one quad ({need}; margin "
                    f"{self.margin:.2f} N, limiting quad {w.limiting} when quad {w.failed} "
                    "fails).")
        return (f"{head} does NOT survive at {self.thrust:.2f} N: {need} (short by "
                f"{-self.margin:.2f} N; limiting quad {w.limiting} when quad {w.failed} "
                "fails).")


def _min_max_thrust(rho_xy: np.ndarray, wg: np.ndarray, load: float, moment: np.ndarray):
    """LP: least ``s`` with ``T_i + w_i <= s``, ``T_i >= 0``, ``sum T_i = load`` and
    ``sum T_i rho_i = moment``. Returns ``(s, T)`` or ``(inf, None)`` where infeasible."""
    from scipy import sparse
    from scipy.optimize import linprog

    nw = len(wg)
    scale = max(float(np.max(np.abs(rho_xy))), 1e-300)  # moment rows in units of the layout
    c = np.zeros(nw + 1)
    c[-1] = 1.0
    A_ub = sparse.hstack([sparse.eye(nw), -np.ones((nw, 1))], format="csr")
    A_eq = np.zeros((3, nw + 1))
    A_eq[0, :nw] = 1.0
    A_eq[1:, :nw] = rho_xy.T / scale
    b_eq = np.array([load, moment[0] / scale, moment[1] / scale])
    res = linprog(c, A_ub=A_ub, b_ub=-wg, A_eq=A_eq, b_eq=b_eq,
                  bounds=[(0.0, None)] * nw + [(None, None)], method="highs")
    if res.status == 2:  # infeasible: no tensions balance the load, whatever the thrust
        return math.inf, None
    if res.status != 0:
        raise RuntimeError(f"engine-out LP failed: {res.message}")
    T = np.maximum(res.x[:nw], 0.0)
    return float(np.max(T + wg)), T


def _failure_case(rho_xy: np.ndarray, m0g: float, wg: np.ndarray, thrust: float,
                  k: int) -> FailureCase:
    n = len(wg)
    work = np.flatnonzero(np.arange(n) != k)
    if work.size == 0:
        return FailureCase(k, math.inf, -math.inf, None, None)
    s, T = _min_max_thrust(rho_xy[work], wg[work], m0g + wg[k], wg[k] * rho_xy[k])
    if T is None:
        return FailureCase(k, math.inf, -math.inf, None, None)
    tensions = np.zeros(n)
    tensions[work] = T
    tensions[k] = wg[k]
    limiting = int(work[np.argmax(T + wg[work])])
    return FailureCase(k, s, thrust - s, limiting, _readonly(tensions))


def engine_out(rho, m0: float, m, thrust: float, g: float = G,
               failures: Iterable[int] | None = None) -> EngineOutResult:
    """Does a static hover survive the loss of any one quad? (spec section 3)

    ``rho`` (n, 3) m: attachment points (payload frame); ``m0`` kg: payload mass; ``m`` kg:
    quad mass, a scalar or (n,) (0 allowed: idealised massless quads); ``thrust`` N: the
    capability of each quad; ``g`` m/s^2. ``failures``: the quads to fail, one at a time
    (default all; a symmetric layout needs only one).

    With quad k failed (zero thrust, hanging from its link, so it loads the payload with
    its weight ``m_k g`` at ``rho_k``), the other links must carry ``T_i`` with
    ``0 <= T_i <= thrust - m_i g``, ``sum T_i = m0 g + m_k g`` and zero net moment about
    the payload centre of mass, ``sum T_i rho_i,xy = m_k g rho_k,xy``. Per k, one LP
    (scipy HiGHS) minimises the largest thrust ``max_i (T_i + m_i g)``: its optimum is the
    exact least capability that survives failure k, and ``min_thrust`` is the largest of
    them. Geometrically, the load point must lie in the convex hull of the remaining
    attachment points: a regular triangle never survives, nor a square once the failed
    quad has weight.
    """
    try:
        rho = np.asarray(rho, dtype=np.float64)
    except (TypeError, ValueError):
        rho = np.full((0, 0), np.nan)
    if rho.ndim != 2 or rho.shape[1] != 3 or rho.shape[0] < 1 or not np.all(np.isfinite(rho)):
        raise ValueError(f"rho must be a finite array of shape (n, 3) with n >= 1 (m), got "
                         f"shape {rho.shape}")
    n = rho.shape[0]
    m0 = _check_number("m0", m0, "kg")
    thrust = _check_number("thrust", thrust, "N")
    g = _check_number("g", g, "m/s^2")
    try:
        m_arr = np.asarray(m, dtype=np.float64)
    except (TypeError, ValueError):
        m_arr = np.full(n, np.nan)
    if m_arr.ndim == 0:
        m_arr = np.full(n, float(m_arr))
    if m_arr.shape != (n,) or not np.all(np.isfinite(m_arr)) or np.any(m_arr < 0):
        raise ValueError(f"m must be a finite quad mass >= 0 (kg), a scalar or shape ({n},), "
                         f"got {m!r}")
    ks = range(n) if failures is None else tuple(failures)
    if not ks or any(isinstance(k, bool) or not isinstance(k, (int, np.integer))
                     or not 0 <= k < n for k in ks):
        raise ValueError(f"failures must be quad indices in [0, {n - 1}], got {failures!r}")
    wg = m_arr * g
    cases = tuple(_failure_case(rho[:, :2], m0 * g, wg, thrust, int(k)) for k in ks)
    min_thrust = max(c.required_thrust for c in cases)
    return EngineOutResult(n, thrust, bool(min_thrust <= thrust), min_thrust, cases)


# =========================================================================== sizing
def _quads(n: int) -> str:
    return f"{n} quad" if n == 1 else f"{n} quads"


def _ceil_to(x: float, decimals: int) -> float:
    """``x`` rounded UP to ``decimals`` places (a printed minimum stays sufficient)."""
    s = 10.0 ** decimals
    c = math.ceil(x * s) / s
    while c < x:  # the product x * s may have rounded down onto an integer
        c = (round(c * s) + 1) / s
    return c


@dataclass(frozen=True)
class SizingResult:
    """Answer of ``size_swarm``. Forces in N, lengths in m.

    The paper's answer: ``n`` (0 = not feasible), ``n_min`` (n0), ``n_safety`` (ns);
    n0 and ns are None when no count lifts the payload (``thrust <= quad_weight``).
    ``scenario`` is "ok", "caution" or "infeasible". ``d_safe = 3 quad_radius``;
    ``side_min`` / ``side_safety`` are the side lengths of the n0 / ns layouts, ``n_fit``
    the largest count that fits at this radius (1 if none >= 2 does).
    Recommendations (the paper's, None where the spec gives none): ``max_radius``, the
    largest quad radius that fits ns with this thrust; ``min_thrust``, the paper's
    thrust for this radius (the engine-out heuristic; it reproduces the paper's table but
    does not always give "ok").
    Ours: ``min_thrust_ok``, the exact least thrust that gives "ok" at this radius (None
    where none does); ``engine_out``, the single-failure verdict for the chosen n (None if
    n == 0; it never changes n). ``message``: human-readable summary, one finding a line.
    """

    thrust: float
    quad_radius: float
    quad_weight: float
    payload_weight: float
    dims: tuple[float, float, float]
    safety_factor: float
    layout: str
    g: float
    n: int
    n_min: int | None
    n_safety: int | None
    scenario: str
    d_safe: float
    side_min: float | None
    side_safety: float | None
    n_fit: int
    max_radius: float | None
    min_thrust: float | None
    min_thrust_ok: float | None
    engine_out: EngineOutResult | None = field(repr=False)
    message: str = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "message", "\n".join(self._lines()))

    @property
    def feasible(self) -> bool:
        return self.n > 0

    # ------------------------------------------------------------------ report
    def _lines(self) -> list[str]:
        lines = [self._verdict()]
        rec = []
        if self.max_radius is not None:
            rec.append(f"quad radius <= {self.max_radius:.6f} m with this thrust")
        if self.min_thrust is not None:
            rec.append(f"thrust >= {self.min_thrust:.2f} N per quad with this radius")
        if rec:
            lines.append("Recommendation (paper): " + ", or ".join(rec) + ".")
        if self.min_thrust_ok is None:
            lines.append("No thrust gives 'ok' at this radius: ns never fits.")
        else:
            lines.append(f"Least thrust for 'ok' at this radius (exact): "
                         f"{_ceil_to(self.min_thrust_ok, 4):.4f} N per quad.")
        lines.append(self.engine_out.summary() if self.engine_out is not None
                     else "Engine out: not evaluated (no feasible count).")
        return lines

    def _verdict(self) -> str:
        n0, ns, sf = self.n_min, self.n_safety, f"{self.safety_factor:g}"
        fit = f"d_safe = 3 r_q = {self.d_safe:.4f} m"
        if n0 is None:
            return (f"NOT FEASIBLE: the thrust capability {self.thrust:.4f} N leaves no net lift "
                    f"over the quad's own weight {self.quad_weight:.4f} N; no number of these "
                    "quads lifts the payload.")
        if self.scenario == "ok":
            why = "" if ns == 1 else f" (side {self.side_safety:.4f} m >= {fit})"
            lift = "lifts" if n0 == 1 else "lift"
            return (f"OK: use n = {_quads(self.n)}: n0 = {n0} {lift} the payload, ns = "
                    f"round_half_up({sf} x {n0}) = {ns} with the safety factor{why}.")
        miss = self._too_close(ns, self.side_safety)
        if self.scenario == "caution":
            what = ("a single quad lifts the payload, with no redundancy" if n0 == 1 else
                    "they lift the payload, but without the safety factor")
            return f"CAUTION: use n = {_quads(n0)} (n0): {what}; {miss}."
        n0_side = "too many" if self.side_min is None else f"side {self.side_min:.4f} m"
        return f"NOT FEASIBLE (n = 0): {miss}, and n0 = {n0} neither ({n0_side})." 

    def _too_close(self, count: int, side: float | None) -> str:
        if count > MAX_COUNT:
            return f"ns = {count} is beyond the {MAX_COUNT} quads this tool considers"
        return (f"ns = {count} would be too close (side {side:.4f} m < d_safe = 3 r_q = "
                f"{self.d_safe:.4f} m)")

    def table(self) -> str:
        """The full result as a two-column table (what the CLI prints)."""
        fmt = lambda x, spec: "-" if x is None else format(x, spec)  # noqa: E731
        W, H, Z = self.dims
        rows = [
            ("thrust capability T", f"{self.thrust:.4f} N per quad"),
            ("quad radius r_q", f"{self.quad_radius:.4f} m"),
            ("quad weight w", f"{self.quad_weight:.4f} N"),
            ("payload weight P", f"{self.payload_weight:.4f} N"),
            ("payload W x H x Z", f"{W:g} x {H:g} x {Z:g} m, layout '{self.layout}'"),
            ("safety factor SF", f"{self.safety_factor:g}"),
            ("safety distance d_safe", f"{self.d_safe:.4f} m (3 r_q)"),
            ("n0 = ceil(P / (T - w))", f"{fmt(self.n_min, 'd')}   side "
                                       f"{fmt(self.side_min, '.4f')} m"),
            ("ns = round_half_up(SF n0)", f"{fmt(self.n_safety, 'd')}   side "
                                          f"{fmt(self.side_safety, '.4f')} m"),
            ("largest count that fits", f"{self.n_fit}"),
            ("n (0 = not feasible)", f"{self.n}   ({self.scenario})"),
            ("max radius (paper)", f"{fmt(self.max_radius, '.6f')} m"),
            ("min thrust (paper)", f"{fmt(self.min_thrust, '.2f')} N"),
            ("min thrust for 'ok'", "-" if self.min_thrust_ok is None
             else f"{_ceil_to(self.min_thrust_ok, 4):.4f} N"),
            ("engine-out min thrust", "-" if self.engine_out is None
             else ("never" if math.isinf(self.engine_out.min_thrust)
                   else f"{_ceil_to(self.engine_out.min_thrust, 2):.2f} N")),
        ]
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)

    # ------------------------------------------------------------------ simulation
    def system_params(self, m0: float | None = None, quad_mass: float | None = None,
                      quad_inertia=None, l: float = 1.0) -> SystemParams:
        """``SystemParams`` of the sized swarm (n quads in this result's layout and dims).

        ``m0`` (kg) and ``quad_mass`` (kg) default to ``payload_weight / g`` and
        ``quad_weight / g``; if given they must agree with those weights (the sizing was done
        for them). ``quad_inertia`` (3, 3) kg m^2 defaults to the paper quad's inertia scaled
        by mass; ``l`` is the link length (m). ValueError if n == 0 (nothing to build).
        """
        if self.n == 0:
            raise ValueError("n == 0: the sizing found no feasible count, so there is no "
                             "swarm to build; follow the recommendations first")
        m0 = self._mass("m0", m0, self.payload_weight)
        m = self._mass("quad_mass", quad_mass, self.quad_weight)
        paper = QuadParams.paper()
        J = paper.J * (m / paper.m) if quad_inertia is None else quad_inertia
        return SystemParams.from_layout(self.n, self.dims, m0, QuadParams(m, J), l,
                                        self.layout, self.g)

    def _mass(self, name: str, value, weight: float) -> float:
        expected = weight / self.g
        if value is None:
            return expected
        value = _check_number(name, value, "kg")
        if not math.isclose(value, expected, rel_tol=1e-9):
            raise ValueError(f"{name} = {value!r} kg disagrees with the sized weight "
                             f"{weight!r} N / g = {expected!r} kg; size the swarm again")
        return value


def _least_ok_thrust(P: float, w: float, sf: float, fits: _Fit, n_fit: int) -> float | None:
    """The least thrust that gives "ok" at this radius, exactly (least float).

    "ok" holds iff ``ns(n0(T))`` fits, and ``n0(T) = k`` exactly for ``T`` in
    ``[w + P/k, w + P/(k-1))``. ``ns(k)`` grows with k, so the least such thrust is
    ``w + P/k`` for the largest k whose ns fits; no fitting count exceeds ``n_fit``.
    """
    k = int((n_fit + 0.5) / sf) + 2
    while k >= 1 and n_safety_count(sf, k) > n_fit:
        k -= 1
    while k >= 1 and not fits(n_safety_count(sf, k)):
        k -= 1
    if k < 1:
        return None
    T = w + P / k
    while (n_min_count(P, T, w) or math.inf) > k:          # rounding left us a hair low
        T = math.nextafter(T, math.inf)
    while (n_min_count(P, math.nextafter(T, -math.inf), w) or math.inf) <= k:
        T = math.nextafter(T, -math.inf)                   # ... or a hair high
    return T


def size_swarm(thrust: float, quad_radius: float, quad_weight: float, payload_weight: float,
               dims: Sequence[float] = PAPER_DIMS, safety_factor: float = 1.2,
               layout: str = "paper", g: float = G) -> SizingResult:
    """How many quads lift this payload? The paper's algorithm, made exact (spec section 2).

    ``thrust`` N: thrust capability of one quad; ``quad_radius`` m: centre to propeller
    tip; ``quad_weight`` N; ``payload_weight`` N; ``dims`` m: payload box (W, H, Z);
    ``safety_factor`` >= 1; ``layout`` one of ``LAYOUTS``; ``g`` m/s^2 (only to turn the
    weights into masses for the engine-out check and ``system_params``).

    n0 = ceil(P / (T - w)); ns = round_half_up(SF n0); a count n fits when n == 1 or its
    side length >= d_safe = 3 r_q. ns fits: "ok", n = ns. Else n0 fits: "caution", n = n0
    (n0 == 1: radius recommendation only). Else: "infeasible", n = 0. Recommendations: max
    radius side(ns) / 3.01; min thrust (P + n_fit w) / (n_fit - 1) + 0.01 (P + w if
    n_fit == 1). ``thrust <= quad_weight`` is a valid question: "infeasible".
    Raises ValueError, naming the argument and its allowed range, on bad input.
    """
    T = _check_number("thrust", thrust, "N")
    r_q = _check_number("quad_radius", quad_radius, "m")
    w = _check_number("quad_weight", quad_weight, "N")
    P = _check_number("payload_weight", payload_weight, "N")
    dims = _check_dims(dims)
    layout = _check_layout(layout)
    sf = _check_number("safety_factor", safety_factor, "dimensionless", minimum=1.0,
                       inclusive=True)
    g = _check_number("g", g, "m/s^2")

    fits = _Fit(dims, layout, 3.0 * r_q)
    n_fit = fits.largest()
    n0 = n_min_count(P, T, w)
    ns = None if n0 is None else n_safety_count(sf, n0)
    if n0 is not None and fits(ns):
        scenario, n = "ok", ns
    elif n0 is not None and fits(n0):
        scenario, n = "caution", n0
    else:
        scenario, n = "infeasible", 0

    max_radius = min_thrust = None
    if scenario != "ok":
        if ns is not None and ns <= MAX_COUNT:
            max_radius = fits.side(ns) / RADIUS_DIVISOR
        if n0 != 1:
            min_thrust = (P + w if n_fit == 1
                          else (P + n_fit * w) / (n_fit - 1) + THRUST_MARGIN)

    side = lambda c: None if c is None or c > MAX_COUNT else fits.side(c)  # noqa: E731
    eo = None
    if n > 0:  # every layout is a regular polygon: by symmetry one failure stands for all
        eo = engine_out(attachment_points(n, dims, layout), P / g, w / g, T, g, failures=(0,))
    return SizingResult(
        thrust=T, quad_radius=r_q, quad_weight=w, payload_weight=P, dims=dims,
        safety_factor=sf, layout=layout, g=g, n=n, n_min=n0, n_safety=ns,
        scenario=scenario, d_safe=fits.d_safe, side_min=side(n0), side_safety=side(ns),
        n_fit=n_fit, max_radius=max_radius, min_thrust=min_thrust,
        min_thrust_ok=_least_ok_thrust(P, w, sf, fits, n_fit), engine_out=eo)


# =========================================================================== figure
def plot_sizing(result: SizingResult, path: str, l: float = 1.0) -> None:
    """Save the paper's figure: attachment points on the top face (left) and a 3D view of
    quads, links and payload (right). Quads sit at ``rho_i - l e3`` on vertical links of
    length ``l`` (m); e3 points DOWN, so the 3D view plots ``-z`` upwards.

    When n == 0 the rejected ns layout is drawn (its quads overlap their safety circles).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    l = _check_number("l", l, "m")
    W, H, Z = result.dims
    count = result.n or (result.n_safety if result.n_safety and result.n_safety <= MAX_COUNT
                         else 0)
    rho = attachment_points(count, result.dims, result.layout) if count else np.zeros((0, 3))
    r_q = result.quad_radius

    fig = Figure(figsize=(12, 5.5))
    FigureCanvasAgg(fig)  # the Agg backend, without touching pyplot's global state
    ax = fig.add_subplot(1, 2, 1)
    ax.add_patch(Rectangle((-W / 2, -H / 2), W, H, fill=True, fc="0.9", ec="k"))
    for i, (x, y) in enumerate(rho[:, :2]):
        ax.add_patch(Circle((x, y), r_q, fc="tab:blue", alpha=0.25, ec="tab:blue"))
        ax.add_patch(Circle((x, y), result.d_safe / 2, fill=False, ec="tab:red", ls="--"))
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 4))
    ax.plot(rho[:, 0], rho[:, 1], "ko", ms=4)
    ax.plot([0], [0], "k+", ms=10)
    reach = max(W / 2, H / 2, *(np.abs(rho[:, :2]).ravel() + 1.5 * r_q)) * 1.1
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, payload frame)")
    ax.set_ylabel("y (m, payload frame)")
    what = (f"{count} attachment points" if result.n else
            f"REJECTED ns = {count} layout" if count else "no count lifts the payload")
    ax.set_title(f"top face: {what} ({result.layout} layout)\n"
                 f"blue: quad r_q = {r_q:g} m, dashed: d_safe/2 (touching = d_safe apart)",
                 fontsize=9)

    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    _draw_box(ax3, W, H, Z)
    ring = np.linspace(0.0, 2.0 * math.pi, 40)
    top = Z / 2.0                       # display height -z of the top face
    for x, y in rho[:, :2]:
        ax3.plot([x, x], [y, y], [top, top + l], "k-", lw=1)          # link, vertical
        ax3.plot(x + r_q * np.cos(ring), y + r_q * np.sin(ring), np.full(ring.size, top + l),
                 color="tab:blue")                                    # propeller disc
        ax3.scatter([x], [y], [top + l], color="tab:blue", s=12)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("-z (m, up; e3 points down)")
    span = max(W, H, 2 * reach)
    ax3.set_box_aspect((span, span, top + l + Z / 2))
    ax3.set_xlim(-span / 2, span / 2)
    ax3.set_ylim(-span / 2, span / 2)
    ax3.set_zlim(-Z / 2, top + l * 1.05)
    ax3.set_title(f"quads at rho_i - l e3, l = {l:g} m", fontsize=9)
    fig.suptitle(result.message.splitlines()[0], fontsize=9, wrap=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _draw_box(ax, W: float, H: float, Z: float) -> None:
    """Edges of the payload box, display z = -body z."""
    xs, ys, zs = (-W / 2, W / 2), (-H / 2, H / 2), (-Z / 2, Z / 2)
    for y in ys:
        for z in zs:
            ax.plot(xs, (y, y), (z, z), color="0.4")
    for x in xs:
        for z in zs:
            ax.plot((x, x), ys, (z, z), color="0.4")
        for y in ys:
            ax.plot((x, x), (y, y), zs, color="0.4")


# =========================================================================== command line
def _table_header() -> str:
    return (f"{'T (N)':>9} {'r_q (m)':>8} {'n0':>5} {'ns':>5} {'n':>5}  {'scenario':<10} "
            f"{'max r (m)':>10} {'min T (N)':>10} {'min T ok (N)':>12}  engine out")


def _table_row(r: SizingResult) -> str:
    def fmt(x, spec):  # "-" for None, right-aligned like the numbers
        width = int(spec.split(".")[0].rstrip("df") or 0)
        return f"{'-':>{width}}" if x is None else format(x, spec)

    if r.engine_out is None:
        eo = "-"
    elif math.isinf(r.engine_out.min_thrust):
        eo = "never"
    else:
        need = f"{_ceil_to(r.engine_out.min_thrust, 2):.2f} N"
        eo = f"survives (>= {need})" if r.engine_out.survives else f"fails (needs {need})"
    ok = "-" if r.min_thrust_ok is None else f"{_ceil_to(r.min_thrust_ok, 4):.4f}"
    return (f"{r.thrust:9.4g} {r.quad_radius:8.4g} {fmt(r.n_min, '5d')} "
            f"{fmt(r.n_safety, '5d')} {r.n:5d}  {r.scenario:<10} {fmt(r.max_radius, '10.6f')} "
            f"{fmt(r.min_thrust, '10.2f')} {ok:>12}  {eo}")


def _read_table(path: str) -> list[tuple[float, float, int]]:
    """(thrust, radius, line) rows of a CSV; '#' comments, blank lines and a header allowed."""
    rows, header_seen = [], False
    with open(path, newline="") as fh:
        for line, rec in enumerate(csv.reader(fh), start=1):
            rec = [c.strip() for c in rec]
            if not any(rec) or rec[0].startswith("#"):
                continue
            try:
                rows.append((float(rec[0]), float(rec[1]), line))
            except (ValueError, IndexError):
                if rows or header_seen or len(rec) < 2:
                    raise ValueError(f"{path}:{line}: expected 'thrust (N), radius (m)', got "
                                     f"{','.join(rec)!r}") from None
                header_seen = True
    if not rows:
        raise ValueError(f"{path}: no (thrust, radius) rows")
    return rows


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slung-size",
        description="How many quadrotors lift a slung rigid payload? The seed paper's sizing "
                    "rules (Lee, Sreenath & Kumar 2013, Sec. IV) made exact, with the least "
                    "thrust for 'ok' and an engine-out check. SI units: N, m, kg.")
    p.add_argument("--thrust", type=float, metavar="N",
                   help="thrust capability of ONE quad (N, its maximum total thrust)")
    p.add_argument("--radius", type=float, metavar="M",
                   help="quad radius, centre to propeller tip (m); d_safe = 3 x radius")
    q = p.add_mutually_exclusive_group(required=True)
    q.add_argument("--quad-mass", type=float, metavar="KG", help="mass of one quad (kg)")
    q.add_argument("--quad-weight", type=float, metavar="N", help="weight of one quad (N)")
    q = p.add_mutually_exclusive_group(required=True)
    q.add_argument("--payload-mass", type=float, metavar="KG", help="payload mass (kg)")
    q.add_argument("--payload-weight", type=float, metavar="N", help="payload weight (N)")
    p.add_argument("--dims", type=float, nargs=3, default=list(PAPER_DIMS),
                   metavar=("W", "H", "Z"),
                   help="payload box x, y, z sizes (m); default %(default)s")
    p.add_argument("--safety-factor", type=float, default=1.2, metavar="SF",
                   help="safety factor >= 1 (dimensionless); default %(default)s")
    p.add_argument("--layout", choices=LAYOUTS, default="paper",
                   help="attachment layout; default %(default)s")
    p.add_argument("--g", type=float, default=G, metavar="G",
                   help="gravity (m/s^2), turns masses into weights; default %(default)s")
    p.add_argument("--link-length", type=float, default=1.0, metavar="M",
                   help="link length for the --plot 3D view (m); default %(default)s")
    p.add_argument("--plot", metavar="FILE",
                   help="save the layout figure (PNG) for the single --thrust/--radius case")
    p.add_argument("--table", metavar="CSV",
                   help="CSV of 'thrust (N), radius (m)' rows (header, '#' lines allowed): "
                        "print a paper-style table instead of a single case")
    return p


#: ``size_swarm`` argument -> the command-line option that sets it (for error messages).
_OPTION = {"thrust": "--thrust", "quad_radius": "--radius", "quad_weight": "--quad-weight",
           "payload_weight": "--payload-weight", "dims": "--dims",
           "safety_factor": "--safety-factor", "layout": "--layout", "g": "--g",
           "l": "--link-length"}


def _cli_message(exc: Exception) -> str:
    """The error text with the Python argument name replaced by its option."""
    text = str(exc)
    head, sep, rest = text.partition(" must ")
    where, _, name = head.rpartition(": ")
    if sep and name in _OPTION:
        return f"{where}: {_OPTION[name]} must {rest}" if where else f"{_OPTION[name]} must {rest}"
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """``slung-size``: print the sizing table, the recommendation and the engine-out verdict.

    Exit code 0 with an answer (feasible or not); argparse's 2 with a message on bad input.
    """
    parser = _parser()
    a = parser.parse_args(argv)
    if a.table is None and (a.thrust is None or a.radius is None):
        parser.error("--thrust and --radius are required (or give --table CSV)")
    if a.table is not None and (a.thrust is not None or a.radius is not None or a.plot):
        parser.error("--table replaces --thrust/--radius/--plot; give one or the other")
    try:
        g = _check_number("--g", a.g, "m/s^2")
        w = (a.quad_weight if a.quad_mass is None
             else _check_number("--quad-mass", a.quad_mass, "kg") * g)
        P = (a.payload_weight if a.payload_mass is None
             else _check_number("--payload-mass", a.payload_mass, "kg") * g)
        common = dict(quad_weight=w, payload_weight=P, dims=a.dims,
                      safety_factor=a.safety_factor, layout=a.layout, g=g)
        if a.table is not None:
            rows = _read_table(a.table)
            results = []
            for T, r, line in rows:
                try:
                    results.append(size_swarm(T, r, **common))
                except ValueError as exc:
                    raise ValueError(f"{a.table}:{line}: {exc}") from None
            print(f"Swarm sizing table: P = {P:.4f} N, w = {w:.4f} N, payload "
                  f"{' x '.join(f'{d:g}' for d in a.dims)} m, SF = {a.safety_factor:g}, "
                  f"layout '{a.layout}'")
            print(_table_header())
            for res in results:
                print(_table_row(res))
            return 0
        res = size_swarm(a.thrust, a.radius, **common)
        if a.plot:
            plot_sizing(res, a.plot, a.link_length)
    except (ValueError, OSError) as exc:
        parser.error(_cli_message(exc))
    print("Swarm sizing (seed paper Sec. IV, exact)")
    print(res.table())
    print()
    print(res.message)
    if a.plot:
        print(f"\nfigure: {a.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
