"""Swarm sizing: how many quads lift this payload? (spec ``shared/spec/configuration.md``
sections 2-3).

Units: SI throughout. Forces in newtons (N), lengths in metres (m), masses in kilograms
(kg), gravity in m/s^2. ``thrust`` always means the *capability* of one quadrotor (its
maximum total thrust), never its hover thrust. Layouts and their frame: ``layouts``.

``size_swarm``
    The seed paper's count rules made exact (section 2) -> ``SizingResult``, which also
    carries the least thrust that really gives "ok" and an engine-out verdict.
"""

from __future__ import annotations

import decimal
import math
from dataclasses import dataclass, field
from typing import Sequence

from ..params import G, PAPER_DIMS, QuadParams, SystemParams
from ._numbers import _ceil_to, _check_number
from .engine_out import EngineOutResult, engine_out
from .layouts import _check_dims, _check_layout, attachment_points, side_length

#: Counts above this never "fit": far beyond any real swarm, and it keeps every count a
#: small integer (and the engine-out LP small) whatever the inputs.
MAX_COUNT = 1_000

#: The paper's margins in its recommendations: radius ``side / 3.01``, thrust ``+ 0.01 N``.
RADIUS_DIVISOR = 3.01
THRUST_MARGIN = 0.01

SCENARIOS = ("ok", "caution", "infeasible")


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


# =========================================================================== sizing
def _quads(n: int) -> str:
    return f"{n} quad" if n == 1 else f"{n} quads"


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
