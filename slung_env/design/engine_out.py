"""Engine out: does a static hover survive the loss of any one quad? (spec
``shared/spec/configuration.md`` section 3). One LP per failure (scipy HiGHS, imported only
when an LP is solved).

Units: forces in newtons (N), masses in kilograms (kg), lengths in metres (m), gravity in
m/s^2; ``thrust`` is the *capability* of one quadrotor (its maximum total thrust). Frames:
attachment points ``rho`` are in the payload body frame (origin at the payload centre of
mass, e3 pointing DOWN); with vertical links (the default) only their x, y enter the moment
balance. With given link directions ``q`` (tilted links, ``docs/tilted_links.md``) the full
force and moment balance is solved, horizontal components included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from ..params import G
from ._numbers import _ceil_to, _check_number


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
    #: True when the working links were held at given (tilted) directions ``q``
    tilted: bool = False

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
        if math.isinf(self.min_thrust) and self.tilted:
            return (f"{head} NOT survivable at any thrust with the working links held at "
                    "their tilted directions: no non-negative tensions along them balance the "
                    "force and moment of the payload plus the hanging quad.")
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


def _balance(rho_xy: np.ndarray, load: float, moment: np.ndarray):
    """Equality rows ``(A_eq, b_eq)`` over the variables ``(T_1 .. T_nw, s)``: ``sum T_i =
    load`` and ``sum T_i rho_i = moment``, the moment rows in units of the layout's size."""
    nw = len(rho_xy)
    scale = max(float(np.max(np.abs(rho_xy))), 1e-300)
    A_eq = np.zeros((3, nw + 1))
    A_eq[0, :nw] = 1.0
    A_eq[1:, :nw] = rho_xy.T / scale
    return A_eq, np.array([load, moment[0] / scale, moment[1] / scale])


def _min_max_thrust(rho_xy: np.ndarray, wg: np.ndarray, load: float, moment: np.ndarray,
                    cap=None):
    """LP: least ``s`` with ``T_i + w_i <= cap_i s``, ``T_i >= 0``, ``sum T_i = load`` and
    ``sum T_i rho_i = moment``; ``cap_i`` in (0, 1] the fraction of the capability quad i
    still has (None: all 1). Returns ``(s, T)`` or ``(inf, None)`` where infeasible."""
    from scipy import sparse
    from scipy.optimize import linprog

    nw = len(wg)
    c = np.zeros(nw + 1)
    c[-1] = 1.0
    col = -np.ones((nw, 1)) if cap is None else -np.asarray(cap, dtype=np.float64)[:, None]
    A_ub = sparse.hstack([sparse.eye(nw), col], format="csr")
    A_eq, b_eq = _balance(rho_xy, load, moment)
    res = linprog(c, A_ub=A_ub, b_ub=-wg, A_eq=A_eq, b_eq=b_eq,
                  bounds=[(0.0, None)] * nw + [(None, None)], method="highs")
    if res.status == 2:  # infeasible: no tensions balance the load, whatever the thrust
        return math.inf, None
    if res.status != 0:
        raise RuntimeError(f"engine-out LP failed: {res.message}")
    T = np.maximum(res.x[:nw], 0.0)
    need = T + wg if cap is None else (T + wg) / np.asarray(cap, dtype=np.float64)
    return float(np.max(need)), T


def _max_min_tension(rho_xy: np.ndarray, wg: np.ndarray, load: float, moment: np.ndarray,
                     thrust: float, cap=None) -> float:
    """LP: the largest ``t`` with ``T_i >= t``, ``T_i + w_i <= cap_i thrust``, ``sum T_i =
    load`` and ``sum T_i rho_i = moment`` (the links of ``_min_max_thrust``, at a given
    capability): how far the best static hover keeps every working link from going slack
    (N). ``-inf`` where no allocation fits the caps; 0 where every one needs a slack link."""
    from scipy.optimize import linprog

    nw = len(wg)
    if nw == 0:
        return -math.inf
    capv = np.ones(nw) if cap is None else np.asarray(cap, dtype=np.float64)
    hi = capv * float(thrust) - wg
    if np.any(hi < 0.0):                     # a quad cannot lift even itself
        return -math.inf
    c = np.zeros(nw + 1)
    c[-1] = -1.0
    A_ub = np.hstack([-np.eye(nw), np.ones((nw, 1))])              # t - T_i <= 0
    A_eq, b_eq = _balance(rho_xy, load, moment)
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(nw), A_eq=A_eq, b_eq=b_eq,
                  bounds=[(0.0, h) for h in hi] + [(None, None)], method="highs")
    if res.status == 2:
        return -math.inf
    if res.status != 0:
        raise RuntimeError(f"engine-out tension LP failed: {res.message}")
    t = float(res.x[-1])
    return t if t > 0.0 else 0.0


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


def _row_space(A: np.ndarray, b: np.ndarray):
    """An equivalent, well-conditioned form ``(A', b')`` of ``A x = b`` (orthonormal rows:
    the numerically zero rows of a rank-deficient A dropped), or None where ``b`` is not in
    the range of ``A`` (no x at all, whatever its sign)."""
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    keep = S > 1e-12 * max(float(S[0]), 1e-300)
    c = U.T @ b
    scale = max(float(np.max(np.abs(b))), 1e-300)
    if np.linalg.norm(b - U[:, keep] @ c[keep]) > 1e-9 * scale:
        return None
    return Vt[keep], c[keep] / S[keep]


def _thrust_bounds(wg: np.ndarray, qz: np.ndarray, s: float):
    """Interval ``[lo, hi]`` of tensions ``T >= 0`` with ``|w e3 + T q| <= s`` per link
    (``|w e3 + T q|^2 = T^2 + 2 w q_z T + w^2``); ``lo > hi`` where none."""
    disc = s * s - wg * wg * (1.0 - qz * qz)
    root = np.sqrt(np.maximum(disc, 0.0))
    lo = np.maximum(-wg * qz - root, 0.0)
    hi = np.where(disc >= 0.0, -wg * qz + root, -1.0)
    return lo, hi


def _feasible(A, b, lo, hi):
    from scipy.optimize import linprog

    if np.any(lo > hi):
        return None
    res = linprog(np.zeros(A.shape[1]), A_eq=A, b_eq=b, bounds=list(zip(lo, hi)),
                  method="highs")
    return np.maximum(res.x, 0.0) if res.status == 0 else None


def _min_max_thrust_tilted(rho: np.ndarray, q: np.ndarray, wg: np.ndarray, load: float,
                           moment: np.ndarray):
    """Least ``s`` with ``|w_i e3 + T_i q_i| <= s``, ``T_i >= 0``, ``sum T_i q_i = load e3``
    and ``sum T_i rho_i x q_i = moment`` (the 6-row balance). Each bound is an interval of
    ``T_i``, so for a fixed ``s`` feasibility is one LP; ``s`` is found by bisection to a
    relative 1e-12. Returns ``(s, T)`` or ``(inf, None)`` where no ``T >= 0`` balances."""
    A = np.vstack([q.T, np.cross(rho, q).T])
    b = np.concatenate([[0.0, 0.0, load], moment])
    reduced = _row_space(A, b)
    if reduced is None:
        return math.inf, None
    A, b = reduced
    T = _feasible(A, b, np.zeros(len(wg)), np.full(len(wg), np.inf))
    if T is None:
        return math.inf, None
    need = lambda T: np.hypot(wg + T * q[:, 2], T * np.hypot(q[:, 0], q[:, 1]))  # noqa: E731
    hi_s = float(np.max(need(T)))
    # least |w e3 + T q| over T >= 0: w (at T = 0) for a link pointing down (q_z >= 0)
    lo_s = float(np.max(np.where(q[:, 2] >= 0.0, wg,
                                 wg * np.sqrt(np.maximum(1.0 - q[:, 2] ** 2, 0.0)))))
    best = T
    for _ in range(200):
        if hi_s - lo_s <= 1e-12 * hi_s:
            break
        mid = 0.5 * (lo_s + hi_s)
        T = _feasible(A, b, *_thrust_bounds(wg, q[:, 2], mid))
        if T is None:
            lo_s = mid
        else:
            best, hi_s = T, min(mid, float(np.max(need(T))))
    return float(np.max(need(best))), best


def _failure_case_tilted(rho: np.ndarray, q: np.ndarray, m0g: float, wg: np.ndarray,
                         thrust: float, k: int) -> FailureCase:
    n = len(wg)
    work = np.flatnonzero(np.arange(n) != k)
    if work.size == 0:
        return FailureCase(k, math.inf, -math.inf, None, None)
    # the failed quad hangs straight down from rho_k: load w_k e3 there
    moment = np.cross(rho[k], np.array([0.0, 0.0, wg[k]]))
    s, T = _min_max_thrust_tilted(rho[work], q[work], wg[work], m0g + wg[k], moment)
    if T is None:
        return FailureCase(k, math.inf, -math.inf, None, None)
    tensions = np.zeros(n)
    tensions[work] = T
    tensions[k] = wg[k]
    need = np.hypot(wg[work] + T * q[work, 2], T * np.hypot(q[work, 0], q[work, 1]))
    limiting = int(work[np.argmax(need)])
    return FailureCase(k, s, thrust - s, limiting, _readonly(tensions))


def _check_q(q, n: int) -> np.ndarray:
    try:
        q = np.array(q, dtype=np.float64)
    except (TypeError, ValueError):
        q = np.full((0, 0), np.nan)
    if q.shape != (n, 3) or not np.all(np.isfinite(q)):
        raise ValueError(f"q (link directions) must be a finite array of shape ({n}, 3), got "
                         f"shape {q.shape}")
    if np.any(np.abs(np.linalg.norm(q, axis=1) - 1.0) > 1e-9):
        raise ValueError("q (link directions) must be unit vectors (|q_i| = 1 to 1e-9)")
    return q


def _check_inputs(rho, m0, m, thrust, g):
    """The validated ``(rho (n, 3), n, m0, m (n,), thrust, g)`` of an engine-out query."""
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
    return rho, n, m0, m_arr, thrust, g


def engine_out(rho, m0: float, m, thrust: float, g: float = G,
               failures: Iterable[int] | None = None, q=None) -> EngineOutResult:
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

    ``q`` (n, 3), optional: the link directions (unit, FROM quad TO attachment point;
    ``design.layouts.link_directions`` for tilted links). The working links keep them, and
    the balance is the full one, horizontal components included:
    ``sum_{i != k} T_i q_i = (m0 g + m_k g) e3`` and
    ``sum_{i != k} T_i rho_i x q_i = rho_k x (m_k g e3)``; each working quad needs the
    thrust ``|m_i g e3 + T_i q_i|``, and ``min_thrust`` is the least largest one (an LP per
    trial thrust, bisected). ``q`` None (the default) is the vertical case above, unchanged.
    With radial tilts and weighty quads no failure is survivable at fixed directions (the
    radial links cannot balance the hanging quad's moment without a net horizontal force;
    ``docs/tilted_links.md``).
    """
    rho, n, m0, m_arr, thrust, g = _check_inputs(rho, m0, m, thrust, g)
    ks = range(n) if failures is None else tuple(failures)
    if not ks or any(isinstance(k, bool) or not isinstance(k, (int, np.integer))
                     or not 0 <= k < n for k in ks):
        raise ValueError(f"failures must be quad indices in [0, {n - 1}], got {failures!r}")
    wg = m_arr * g
    if q is not None:
        q = _check_q(q, n)
        cases = tuple(_failure_case_tilted(rho, q, m0 * g, wg, thrust, int(k)) for k in ks)
        min_thrust = max(c.required_thrust for c in cases)
        return EngineOutResult(n, thrust, bool(min_thrust <= thrust), min_thrust, cases,
                               tilted=True)
    cases = tuple(_failure_case(rho[:, :2], m0 * g, wg, thrust, int(k)) for k in ks)
    min_thrust = max(c.required_thrust for c in cases)
    return EngineOutResult(n, thrust, bool(min_thrust <= thrust), min_thrust, cases)


# ----------------------------------------------------------------------------- failure modes
#: The failure modes ``failure_verdict`` analyses (the ``engine_out`` task's ``failure_mode``).
FAILURE_MODES = ("dead_weight", "release", "partial")


@dataclass(frozen=True)
class FailureVerdict:
    """The static verdict for one failure of one mode (``failure_verdict``).

    ``mode`` and ``failed`` (quad k); ``feasible``: a static hover exists at ``thrust``;
    ``required_thrust`` (N): the least per-quad capability for which it does (``inf``:
    none); ``margin`` (N): ``thrust - required_thrust``; ``margin_fraction``: ``margin /
    thrust``; ``tensions`` (n,) N of the least-thrust allocation (None if none): the failed
    quad's entry is ``-m_k g`` for ``dead_weight`` (its link pulls it down), 0 for
    ``release``, its own tension for ``partial``.

    ``tension_margin`` (N): the largest minimum working-link tension of any static hover
    at ``thrust`` (``-inf`` where infeasible): the distance of the best hover from the
    other edge of the feasible set, where a cable goes slack (a cable cannot push).
    A hover can be thrust-feasible with a wide ``margin`` yet need a link at zero
    tension (e.g. a square losing one corner: the load sits on the diagonal of its two
    neighbours, and the third link carries nothing): the statics then hold only on the
    slack boundary, and any transient slackens that link: ``degenerate`` says so (feasible
    with ``tension_margin`` zero, to 1e-9 of the capability: the LP's round-off).
    """

    mode: str
    failed: int
    thrust: float
    feasible: bool
    required_thrust: float
    margin: float
    margin_fraction: float
    tensions: np.ndarray | None = field(repr=False, compare=False)
    tension_margin: float = -math.inf

    @property
    def degenerate(self) -> bool:
        return self.feasible and self.tension_margin <= 1e-9 * self.thrust

    def as_dict(self) -> dict:
        """JSON-friendly ``{feasible, required_thrust, margin, margin_fraction,
        tension_margin, degenerate, mode, failed}`` (an episode's ``info["lp"]``)."""
        return {"mode": self.mode, "failed": self.failed, "feasible": self.feasible,
                "required_thrust": self.required_thrust, "margin": self.margin,
                "margin_fraction": self.margin_fraction, "tension_margin": self.tension_margin,
                "degenerate": self.degenerate}


def failure_verdict(rho, m0: float, m, thrust: float, failed: int, mode: str = "dead_weight",
                    fraction: float = 0.5, g: float = G) -> FailureVerdict:
    """The static engine-out verdict for quad ``failed`` failing in ``mode``.

    ``dead_weight``: the LP of ``engine_out`` (quad k gives no thrust and hangs from its
    link: the others carry ``m0 g + m_k g``, the extra ``m_k g`` at ``rho_k``); its
    ``required_thrust`` equals ``engine_out(...).cases[k].required_thrust``.
    ``release``: quad k and its link leave, the others carry ``m0 g`` alone (no moment
    from k). ``partial``: quad k keeps ``fraction`` of the capability (``0 <= T_k <=
    fraction * thrust - m_k g``); the others as usual, all n links share ``m0 g``.
    Arguments as ``engine_out``; ``fraction`` in (0, 1] (``partial`` only).
    """
    if mode not in FAILURE_MODES:
        raise ValueError(f"mode must be one of {FAILURE_MODES}, got {mode!r}")
    rho, n, m0, m_arr, thrust, g = _check_inputs(rho, m0, m, thrust, g)
    if isinstance(failed, bool) or not isinstance(failed, (int, np.integer)) or not 0 <= failed < n:
        raise ValueError(f"failed must be a quad index in [0, {n - 1}], got {failed!r}")
    failed = int(failed)
    wg = m_arr * g
    rxy = rho[:, :2]
    tensions = np.zeros(n)
    if mode == "dead_weight":
        case = _failure_case(rxy, m0 * g, wg, thrust, failed)
        s, T = case.required_thrust, case.tensions
        work = np.flatnonzero(np.arange(n) != failed)
        tmin = _max_min_tension(rxy[work], wg[work], m0 * g + wg[failed],
                                wg[failed] * rxy[failed], thrust)
        if T is not None:
            tensions = np.array(T)
            tensions[failed] = -wg[failed]
        else:
            tensions = None
    else:
        if mode == "release":
            work = np.flatnonzero(np.arange(n) != failed)
            cap = np.ones(work.size)
        else:
            fraction = _check_number("fraction", fraction, "of the capability")
            if fraction > 1.0:
                raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
            work = np.arange(n)
            cap = np.where(work == failed, fraction, 1.0)
        if work.size == 0:
            s, T = math.inf, None
        else:
            s, T = _min_max_thrust(rxy[work], wg[work], m0 * g, np.zeros(2), cap)
        tmin = _max_min_tension(rxy[work], wg[work], m0 * g, np.zeros(2), thrust, cap)
        if T is None:
            tensions = None
        else:
            tensions[work] = T
    margin = thrust - s
    if s > thrust:
        tmin = -math.inf                     # no hover within the caps (LP round-off aside)
    return FailureVerdict(mode, failed, thrust, bool(s <= thrust), float(s), float(margin),
                          float(margin / thrust), None if tensions is None else _readonly(tensions),
                          float(tmin))
