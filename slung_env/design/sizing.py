"""Swarm sizing: how many quads lift this payload? (spec ``shared/spec/configuration.md``
sections 2-3).

Units: SI throughout. Forces in newtons (N), lengths in metres (m), masses in kilograms
(kg), gravity in m/s^2. ``thrust`` always means the *capability* of one quadrotor (its
maximum total thrust), never its hover thrust. Layouts and their frame: ``layouts``.

``size_swarm``
    The seed paper's count rules made exact (section 2) -> ``SizingResult``, which also
    carries the least thrust that really gives "ok" and an engine-out verdict. With
    ``max_tilt_deg > 0`` a count that does not fit with vertical links may fit with links
    tilted outward (``docs/tilted_links.md``): ``link_tilt_deg`` is then reported beside n.
"""

from __future__ import annotations

import decimal
import math
from dataclasses import dataclass, field
from typing import Sequence

from ..params import G, PAPER_DIMS, QuadParams, SystemParams
from ._numbers import _ceil_to, _check_number
from .engine_out import EngineOutResult, engine_out
from .layouts import (_check_dims, _check_layout, attachment_points, check_link_tilt,
                      fit_tilt, link_directions, quad_polygon_side, side_length)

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
    where none does; vertical links); ``engine_out``, the single-failure verdict for the
    chosen n (None if n == 0; it never changes n; at a tilt, with the working links held at
    their tilted directions). ``message``: human-readable summary, one finding a line.

    Tilted links (``size_swarm(max_tilt_deg=...)``): ``max_tilt_deg`` and ``link_length``
    (m) as asked; ``link_tilt_deg``, the tilt of the answer (0 where the vertical layout
    fits, or n == 0); ``quad_side`` (m), the distance between adjacent quads at that tilt;
    ``thrust_need`` (N), each quad's hover thrust ``|m g e3 + T q|`` there and
    ``thrust_margin = thrust - thrust_need`` (None where n == 0); ``tilt_note``, what the
    tilt search found (None with ``max_tilt_deg == 0``, which is the paper's algorithm,
    unchanged).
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
    max_tilt_deg: float = 0.0
    link_length: float = 1.0
    link_tilt_deg: float = 0.0
    quad_side: float | None = None
    thrust_need: float | None = None
    thrust_margin: float | None = None
    tilt_note: str | None = field(default=None, repr=False)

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
            links = " with vertical links" if self.max_tilt_deg > 0 else ""
            lines.append(f"Least thrust for 'ok' at this radius{links} (exact): "
                         f"{_ceil_to(self.min_thrust_ok, 4):.4f} N per quad.")
        if self.tilt_note is not None:
            lines.append(self.tilt_note)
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
        if self.scenario == "ok" and self.link_tilt_deg > 0:
            return (f"OK: use n = {_quads(self.n)} on links tilted {self.link_tilt_deg:.4f} deg "
                    f"outward: n0 = {n0} lift the payload, ns = round_half_up({sf} x {n0}) = "
                    f"{ns} with the safety factor (quads {self.quad_side:.4f} m apart >= {fit}; "
                    f"vertical side {self.side_safety:.4f} m is too close).")
        if self.scenario == "caution" and self.link_tilt_deg > 0:
            return (f"CAUTION: use n = {_quads(n0)} (n0) on links tilted "
                    f"{self.link_tilt_deg:.4f} deg outward (quads {self.quad_side:.4f} m apart "
                    f">= {fit}): they lift the payload, but without the safety factor; "
                    f"{self._too_close(ns, self.side_safety)}, even tilted.")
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
            ("min thrust for 'ok'" + (" (vertical)" if self.max_tilt_deg > 0 else ""),
             "-" if self.min_thrust_ok is None
             else f"{_ceil_to(self.min_thrust_ok, 4):.4f} N"),
            ("engine-out min thrust", "-" if self.engine_out is None
             else ("never" if math.isinf(self.engine_out.min_thrust)
                   else f"{_ceil_to(self.engine_out.min_thrust, 2):.2f} N")),
        ]
        if self.max_tilt_deg > 0:
            rows[-5:-5] = [
                ("max link tilt, link length", f"{self.max_tilt_deg:g} deg, "
                                               f"{self.link_length:g} m"),
                ("link tilt of n", f"{self.link_tilt_deg:.4f} deg"),
                ("quad spacing at that tilt", f"{fmt(self.quad_side, '.4f')} m"),
                ("thrust need |m g e3 + T q|", f"{fmt(self.thrust_need, '.4f')} N per quad"),
                ("thrust margin", f"{fmt(self.thrust_margin, '.4f')} N per quad"),
            ]
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)

    # ------------------------------------------------------------------ simulation
    def system_params(self, m0: float | None = None, quad_mass: float | None = None,
                      quad_inertia=None, l: float | None = None) -> SystemParams:
        """``SystemParams`` of the sized swarm (n quads in this result's layout and dims).

        ``m0`` (kg) and ``quad_mass`` (kg) default to ``payload_weight / g`` and
        ``quad_weight / g``; if given they must agree with those weights (the sizing was done
        for them). ``quad_inertia`` (3, 3) kg m^2 defaults to the paper quad's inertia scaled
        by mass; ``l`` is the link length (m; default ``link_length``, which a tilted answer
        was sized for and must keep). ValueError if n == 0 (nothing to build). Hover it with
        ``dynamics.hover_state(params, link_tilt=math.radians(link_tilt_deg))``.
        """
        if l is None:
            l = self.link_length
        elif self.link_tilt_deg > 0 and not math.isclose(float(l), self.link_length,
                                                          rel_tol=1e-12):
            raise ValueError(f"l = {l!r} m disagrees with the link length {self.link_length!r} m "
                             "the tilt was sized for; size the swarm again")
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
               layout: str = "paper", g: float = G, max_tilt_deg: float = 0.0,
               link_length: float = 1.0) -> SizingResult:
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

    Tilted links: ``max_tilt_deg`` in [0, 90) (default 0: the paper's algorithm, unchanged)
    and ``link_length`` (m). Where the vertical layout does not give "ok", a count n may
    still be used on links tilted outward by the smallest tilt at which its quads are
    ``d_safe`` apart (``layouts.fit_tilt``: they sit on a polygon of circumradius
    ``r + l sin(theta)``), if that tilt is at most ``max_tilt_deg`` and the thrust need
    there, ``|m g e3 + T q| = sqrt((w + P/n)^2 + (P tan(theta) / n)^2)`` (equal tensions
    ``T = P / (n cos(theta))``), is within ``thrust``. Order of preference: ns vertical
    ("ok"), ns tilted ("ok"), n0 vertical ("caution"), n0 tilted ("caution"), else
    "infeasible". Recommendations and ``min_thrust_ok`` stay those of vertical links.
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
    max_tilt = check_link_tilt(max_tilt_deg, "max_tilt_deg", "deg")
    l = _check_number("link_length", link_length, "m")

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
    tilt, note = 0.0, None
    if max_tilt > 0:
        scenario, n, tilt, note = _tilted(scenario, n, n0, ns, T, w, P, fits, l,
                                          math.radians(max_tilt), max_tilt)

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
        rho = attachment_points(n, dims, layout)
        q = None if tilt == 0.0 else link_directions(rho, tilt)
        eo = engine_out(rho, P / g, w / g, T, g, failures=(0,), q=q)
    tilted = {}
    if max_tilt > 0:
        need = None if n == 0 else thrust_need(n, P, w, tilt)
        tilted = dict(max_tilt_deg=max_tilt, link_length=l, link_tilt_deg=math.degrees(tilt),
                      quad_side=None if n == 0 else quad_polygon_side(n, dims, layout, tilt, l),
                      thrust_need=need, thrust_margin=None if n == 0 else T - need,
                      tilt_note=note)
    return SizingResult(
        thrust=T, quad_radius=r_q, quad_weight=w, payload_weight=P, dims=dims,
        safety_factor=sf, layout=layout, g=g, n=n, n_min=n0, n_safety=ns,
        scenario=scenario, d_safe=fits.d_safe, side_min=side(n0), side_safety=side(ns),
        n_fit=n_fit, max_radius=max_radius, min_thrust=min_thrust,
        min_thrust_ok=_least_ok_thrust(P, w, sf, fits, n_fit), engine_out=eo, **tilted)


def thrust_need(n: int, P: float, w: float, link_tilt: float = 0.0) -> float:
    """Hover thrust (N) of each of ``n`` equal quads (weight ``w`` N) carrying a payload of
    weight ``P`` (N) on a regular layout with links tilted by ``link_tilt`` (rad):
    ``|w e3 + T q|`` with the equal tension ``T = P / (n cos(theta))``, i.e.
    ``sqrt((w + P/n)^2 + (P tan(theta) / n)^2)`` (``w + P/n`` for vertical links)."""
    return math.hypot(w + P / n, P * math.tan(link_tilt) / n)


def _tilted(scenario, n, n0, ns, T, w, P, fits: _Fit, l, max_tilt, max_tilt_deg):
    """The tilt search of ``size_swarm``: (scenario, n, tilt in rad, note line)."""
    if scenario == "ok" or n0 is None:
        return scenario, n, 0.0, (f"Tilted links (up to {max_tilt_deg:g} deg, l = {l:g} m): "
                                  "not needed." if scenario == "ok" else
                                  "Tilted links: no count lifts the payload, whatever the tilt.")
    tried = []
    candidates = [(ns, "ok", "ns")]
    if scenario != "caution" and n0 != ns:
        candidates.append((n0, "caution", "n0"))
    for count, scen, name in candidates:
        if count > MAX_COUNT:
            tried.append(f"{name} = {count} is beyond the {MAX_COUNT} quads this tool considers")
            continue
        tilt = fit_tilt(count, fits.dims, fits.d_safe, fits.layout, l, max_tilt)
        if tilt is None:
            tilt_any = fit_tilt(count, fits.dims, fits.d_safe, fits.layout, l, math.pi / 2)
            why = ("no tilt below 90 deg spreads them enough" if tilt_any is None else
                   f"it needs {math.degrees(tilt_any):.4f} deg")
            tried.append(f"{name} = {count} does not fit within {max_tilt_deg:g} deg ({why})")
            continue
        need = thrust_need(count, P, w, tilt)
        if need > T:
            tried.append(f"{name} = {count} fits at {math.degrees(tilt):.4f} deg but needs "
                         f"{need:.4f} N per quad > {T:.4f} N")
            continue
        note = (f"Tilted links (up to {max_tilt_deg:g} deg, l = {l:g} m): {name} = {count} "
                f"fits at {math.degrees(tilt):.4f} deg; thrust need {need:.4f} N per quad, "
                f"margin {T - need:.4f} N.")
        if tried:
            note += " (" + "; ".join(tried) + ".)"
        return scen, count, tilt, note
    if scenario == "caution":
        tried.append(f"n0 = {n0} fits with vertical links")
    return scenario, n, 0.0, f"Tilted links (up to {max_tilt_deg:g} deg, l = {l:g} m): " + \
        "; ".join(tried) + "."
