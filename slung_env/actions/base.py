"""The action-map template: what a task asks of an action abstraction.

An ``ActionMap`` knows its per-quad action space (``bounds``) and converts a batch of
actions (B, n, k) into the physical inputs ``task.inputs`` (B, n, 4) = ``(f, M1, M2, M3)``
(N, N m, quad body frame) and ``task.last_action`` (B, n, 4), the normalized command the
observation reports. It reads the task's per-system limits:

* ``task.hover_f`` (1 or B, n): each quad's hover share (N);
* ``task.f_max`` (1 or B, n) and ``task.M_max`` (1 or B, n, 3): nominal capabilities;
* ``task.thrust_cap`` / ``task.moment_cap``: None, or (B, n) and (B, n, 3) per-quad caps
  below the nominal limits (0 = a dead motor). A command above a cap is saturated at it
  (what a failing motor does); the normalized command is kept in ``last_action``.

Out-of-range actions are CLIPPED to the box (the Gymnasium convention); non-finite actions
raise ``ValueError`` (nothing is written then).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..physics.jit import BORROW
from ..physics.kernel import ri


class ActionMap:
    """Template of an action abstraction; subclasses set ``name`` and override ``bounds``
    and ``apply``. ``action_dim`` is the per-quad action length."""

    name = "action_map"
    action_dim = 4

    def __init__(self, config):
        self.config = config

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (action_dim,) float32 of one quad's action."""
        raise NotImplementedError

    def apply(self, actions: np.ndarray, task) -> bool:
        """Convert actions (B, n, action_dim) (C-contiguous float32/float64) into
        ``task.inputs`` and ``task.last_action``; False (nothing written) if any action is
        not finite."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"


def float32_bounds(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Bounds as float32, capping limits beyond float32's range at its largest finite value."""
    big = float(np.finfo(np.float32).max)
    return (np.clip(np.asarray(lo, dtype=np.float64), -big, big).astype(np.float32),
            np.clip(np.asarray(hi, dtype=np.float64), -big, big).astype(np.float32))


# ----------------------------------------------------------------------------- the kernel
@njit(**BORROW)
def all_finite(A) -> bool:
    for b in range(A.shape[0]):
        for i in range(A.shape[1]):
            for k in range(A.shape[2]):
                if not np.isfinite(A[b, i, k]):
                    return False
    return True


@njit(**BORROW)
def map_ctbm(A, physical, FH, FMAX, MMAX, FCAP, MCAP, U, An):
    """Thrust-and-moment actions A (B, n, 4) -> inputs U and normalized commands An.

    ``physical`` False: a[0] in [-1, 1] -> f piecewise linear (-1 -> 0, 0 -> hover share,
    +1 -> capability), a[1:4] -> M = a * M_max. True: (f, M) clipped to
    [0, f_max] x [-M_max, M_max], An its normalized form. FH, FMAX (1 or B, n), MMAX
    (1 or B, n, 3); FCAP (B, n) / MCAP (B, n, 3) or None: per-quad caps (saturate U).
    Returns False (and writes nothing) if any action is not finite."""
    if not all_finite(A):
        return False
    for b in range(A.shape[0]):
        fhb, fmb, mmb = FH[ri(FH, b)], FMAX[ri(FMAX, b)], MMAX[ri(MMAX, b)]
        for i in range(A.shape[1]):
            fh = fhb[i]
            fmax = fmb[i]
            if physical:
                f = min(max(A[b, i, 0], 0.0), fmax)
                U[b, i, 0] = f
                An[b, i, 0] = f / fh - 1.0 if f <= fh else (f - fh) / (fmax - fh)
                for k in range(3):
                    mk = mmb[i, k]
                    m = min(max(A[b, i, 1 + k], -mk), mk)
                    U[b, i, 1 + k] = m
                    An[b, i, 1 + k] = m / mk
            else:
                a = min(max(A[b, i, 0], -1.0), 1.0)
                An[b, i, 0] = a
                U[b, i, 0] = (a + 1.0) * fh if a <= 0.0 else fh + a * (fmax - fh)
                for k in range(3):
                    a = min(max(A[b, i, 1 + k], -1.0), 1.0)
                    An[b, i, 1 + k] = a
                    U[b, i, 1 + k] = a * mmb[i, k]
            if FCAP is not None:
                if U[b, i, 0] > FCAP[b, i]:
                    U[b, i, 0] = FCAP[b, i]
            if MCAP is not None:
                for k in range(3):
                    c = MCAP[b, i, k]
                    U[b, i, 1 + k] = min(max(U[b, i, 1 + k], -c), c)
    return True


def convert(action, config, mode: str):
    """(physical, normalized) forms of actions (..., n, 4) given in ``mode``, with the
    config's nominal limits (no caps)."""
    n = config.n
    a = np.asarray(action, dtype=np.float64)
    if a.ndim < 2 or a.shape[-2:] != (n, 4):
        raise ValueError(f"action must have shape (..., {n}, 4), got {a.shape}")
    A = np.ascontiguousarray(a.reshape(-1, n, 4))
    U, An = np.empty_like(A), np.empty_like(A)
    FH, FMAX, MMAX = nominal_limits(config)
    if not map_ctbm(A, mode == "physical", FH, FMAX, MMAX, None, None, U, An):
        raise ValueError("action must be finite")
    return U.reshape(a.shape), An.reshape(a.shape)


def nominal_limits(config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The config's hover shares (1, n), thrust capabilities (1, n) and moment limits
    (1, n, 3), in the kernel's per-system form."""
    n = config.n
    FH = np.ascontiguousarray(config.hover_thrusts[None], dtype=np.float64)
    FMAX = np.full((1, n), config.thrust_limit)
    MMAX = np.ascontiguousarray(np.broadcast_to(config.moment_limits, (1, n, 3)), dtype=np.float64)
    return FH, FMAX, MMAX
