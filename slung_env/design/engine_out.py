"""Engine out: does a static hover survive the loss of any one quad? (spec
``shared/spec/configuration.md`` section 3). One LP per failure (scipy HiGHS, imported only
when an LP is solved).

Units: forces in newtons (N), masses in kilograms (kg), lengths in metres (m), gravity in
m/s^2; ``thrust`` is the *capability* of one quadrotor (its maximum total thrust). Frames:
attachment points ``rho`` are in the payload body frame (origin at the payload centre of
mass, e3 pointing DOWN); only their x, y enter the moment balance.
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
    """

    mode: str
    failed: int
    thrust: float
    feasible: bool
    required_thrust: float
    margin: float
    margin_fraction: float
    tensions: np.ndarray | None = field(repr=False, compare=False)

    def as_dict(self) -> dict:
        """JSON-friendly ``{feasible, required_thrust, margin, margin_fraction, mode,
        failed}`` (an episode's ``info["lp"]``)."""
        return {"mode": self.mode, "failed": self.failed, "feasible": self.feasible,
                "required_thrust": self.required_thrust, "margin": self.margin,
                "margin_fraction": self.margin_fraction}


def _min_max_thrust_capped(rho_xy, wg, cap, load, moment):
    """LP: least ``s`` with ``T_i + w_i <= cap_i s``, ``T_i >= 0``, ``sum T_i = load`` and
    ``sum T_i rho_i = moment``; ``cap_i`` in (0, 1] the fraction of the capability quad i
    still has. Returns ``(s, T)`` or ``(inf, None)``."""
    from scipy.optimize import linprog

    nw = len(wg)
    scale = max(float(np.max(np.abs(rho_xy))), 1e-300)
    c = np.zeros(nw + 1)
    c[-1] = 1.0
    A_ub = np.hstack([np.eye(nw), -np.asarray(cap, dtype=np.float64)[:, None]])
    A_eq = np.zeros((3, nw + 1))
    A_eq[0, :nw] = 1.0
    A_eq[1:, :nw] = rho_xy.T / scale
    b_eq = np.array([load, moment[0] / scale, moment[1] / scale])
    res = linprog(c, A_ub=A_ub, b_ub=-wg, A_eq=A_eq, b_eq=b_eq,
                  bounds=[(0.0, None)] * nw + [(None, None)], method="highs")
    if res.status == 2:
        return math.inf, None
    if res.status != 0:
        raise RuntimeError(f"engine-out LP failed: {res.message}")
    T = np.maximum(res.x[:nw], 0.0)
    return float(np.max((T + wg) / cap)), T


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
    rho = np.asarray(rho, dtype=np.float64)
    if rho.ndim != 2 or rho.shape[1] != 3 or rho.shape[0] < 1 or not np.all(np.isfinite(rho)):
        raise ValueError(f"rho must be a finite array of shape (n, 3) with n >= 1 (m), got "
                         f"shape {rho.shape}")
    n = rho.shape[0]
    m0 = _check_number("m0", m0, "kg")
    thrust = _check_number("thrust", thrust, "N")
    g = _check_number("g", g, "m/s^2")
    m_arr = np.broadcast_to(np.asarray(m, dtype=np.float64), (n,)).copy()
    if not np.all(np.isfinite(m_arr)) or np.any(m_arr < 0):
        raise ValueError(f"m must be a finite quad mass >= 0 (kg), a scalar or shape ({n},), "
                         f"got {m!r}")
    if isinstance(failed, bool) or not isinstance(failed, (int, np.integer)) or not 0 <= failed < n:
        raise ValueError(f"failed must be a quad index in [0, {n - 1}], got {failed!r}")
    failed = int(failed)
    wg = m_arr * g
    rxy = rho[:, :2]
    tensions = np.zeros(n)
    if mode == "dead_weight":
        case = _failure_case(rxy, m0 * g, wg, thrust, failed)
        s, T = case.required_thrust, case.tensions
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
            s, T = _min_max_thrust_capped(rxy[work], wg[work], cap, m0 * g, np.zeros(2))
        if T is None:
            tensions = None
        else:
            tensions[work] = T
    margin = thrust - s
    return FailureVerdict(mode, failed, thrust, bool(s <= thrust), float(s), float(margin),
                          float(margin / thrust), None if tensions is None else _readonly(tensions))
