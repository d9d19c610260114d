"""Wind: a mean vector plus Dryden turbulence (MIL-HDBK-1797 / MIL-F-8785C), per system.

The turbulence is the output of the Dryden shaping filters driven by white noise, with
the frozen-field (Taylor) hypothesis at airspeed V. One-sided power spectral densities
of the three components (omega in rad/s), each integrating to sigma^2::

    Phi_u(w) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2)
    Phi_v(w) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2
    Phi_w    as Phi_v with sigma_w, L_w

i.e. H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s) and
H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2.
Each filter is discretised EXACTLY at the physics step (zero-order-hold-free: the
sampled process has the continuous autocovariance at every lag; matrix exponential and
the stationary covariance, so the state starts stationary at reset). u is along the
horizontal direction of the mean wind (inertial x if there is none), v horizontal to its
right, w along e3 (down). The normals come from ``noise.normals`` (stream ``WIND``, counter
= physics substep since reset): seeded per system.
"""

from __future__ import annotations

import math

import numpy as np

from . import noise


def _expm(A: np.ndarray) -> np.ndarray:
    from scipy.linalg import expm

    return expm(A)


def _filter(sigma: float, L: float, V: float, axis: str, dt: float):
    """(Ad, Gd chol of the step covariance, C, P_inf chol): the exact discrete filter."""
    from scipy.linalg import solve_continuous_lyapunov

    tau = L / V
    if axis == "u":
        A = np.array([[-1.0 / tau]])
        Bm = np.array([[1.0]])
        C = np.array([1.0 / tau])
    else:
        A = np.array([[0.0, 1.0], [-1.0 / tau ** 2, -2.0 / tau]])
        Bm = np.array([[0.0], [1.0]])
        C = np.array([1.0 / tau ** 2, math.sqrt(3.0) / tau])
    Pinf = solve_continuous_lyapunov(A, -Bm @ Bm.T)
    scale = sigma / math.sqrt(float(C @ Pinf @ C)) if sigma > 0 else 0.0
    C = C * scale
    Ad = _expm(A * dt)
    Qd = Pinf - Ad @ Pinf @ Ad.T
    Qd = 0.5 * (Qd + Qd.T)
    return Ad, np.linalg.cholesky(Qd + 1e-300 * np.eye(len(C))), C, np.linalg.cholesky(Pinf)


class Dryden:
    """Dryden turbulence for B systems at step ``dt``: per axis the exact discrete filter
    ``f[k] = (Ad, Gd, C, chol P_inf)`` and the filter states ``x`` (B, 5), stepped in the
    physics pass (``slung_env.realism.kernels.wind_row``)."""

    def __init__(self, sigma, L, V: float, dt: float, B: int):
        self.sigma = np.asarray(sigma, dtype=np.float64)
        self.L = np.asarray(L, dtype=np.float64)
        self.V, self.dt = float(V), float(dt)
        self.f = [_filter(self.sigma[k], self.L[k], self.V, "uvw"[k], self.dt) for k in range(3)]
        self.x = np.zeros((B, 5))
        self._sl = (slice(0, 1), slice(1, 3), slice(3, 5))

    def reset(self, idx, keys: np.ndarray) -> None:
        """Stationary start states for systems ``idx`` (their keys, counter -1)."""
        xi = noise.normals(keys, np.full(len(idx), -1), noise.WIND, 5)
        for k, sl in enumerate(self._sl):
            self.x[idx, sl] = xi[:, sl] @ self.f[k][3].T
