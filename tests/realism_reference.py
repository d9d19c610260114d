"""Numpy references of the realism models (test-only helpers): what the compiled passes of
``slung_env.realism.kernels`` are checked against.

* ``measure``: the sensor model (``slung_env.realism.sensors``' module docstring) of
  ``kernels.sense_rows``, without the delay line;
* ``psd``: the one-sided Dryden power spectral densities that
  ``slung_env.realism.disturbances.wind.Dryden`` is built to have.
"""

from __future__ import annotations

import math

import numpy as np

from slung_env import fields as F
from slung_env.physics import kernel as K
from slung_env.realism import sensors
from slung_env.realism.disturbances import noise


def psd(omega, sigma: float, L: float, V: float, axis: str) -> np.ndarray:
    """The one-sided Dryden PSD (m^2/s^2 per rad/s) of component ``axis`` ("u", "v", "w")."""
    x = L * np.asarray(omega, dtype=np.float64) / V
    if axis == "u":
        return sigma ** 2 * 2.0 * L / (math.pi * V) / (1.0 + x * x)
    return sigma ** 2 * L / (math.pi * V) * (1.0 + 3.0 * x * x) / (1.0 + x * x) ** 2


def rodrigues(phi: np.ndarray) -> np.ndarray:
    """exp(hat(phi)) (..., 3, 3) of rotation vectors (..., 3)."""
    th = np.linalg.norm(phi, axis=-1)[..., None, None]
    Kx = np.zeros(phi.shape[:-1] + (3, 3))
    Kx[..., 0, 1], Kx[..., 0, 2] = -phi[..., 2], phi[..., 1]
    Kx[..., 1, 0], Kx[..., 1, 2] = phi[..., 2], -phi[..., 0]
    Kx[..., 2, 0], Kx[..., 2, 1] = -phi[..., 1], phi[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(th > 1e-12, np.sin(th) / th, 1.0)
        b = np.where(th > 1e-12, (1.0 - np.cos(th)) / th ** 2, 0.5)
    return np.eye(3) + a * Kx + b * (Kx @ Kx)


def measure(S: np.ndarray, n: int, rc, keys, counters, bias: np.ndarray) -> np.ndarray:
    """Measured packed states (B, D) of true ``S`` (B, D): noise of (keys, counters) plus
    ``bias`` (B, 12 + 12 n) (already scaled)."""
    out = S.copy()
    sig = sensors._sigmas(rc)
    if not any(a > 0 or b > 0 for a, b in sig.values()):
        return out
    B = S.shape[0]
    xi = noise.normals(keys, counters, noise.SENSOR, sensors.noise_dim(n))
    P = xi[:, :12]
    Qn = xi[:, 12:].reshape(B, n, 12)
    Pb = bias[:, :12]
    Qb = bias[:, 12:].reshape(B, n, 12)
    qs = out[:, F.PAYLOAD_DIM:].reshape(B, n, F.QUAD_DIM)

    def e(group, x, b):
        return sig[group][0] * x + b

    s_pos, s_vel, s_att, s_rate = (sig[g] for g in ("position", "velocity", "attitude", "rate"))
    if s_pos[0] > 0 or s_pos[1] > 0:
        out[:, K.X0:K.X0 + 3] += e("position", P[:, 0:3], Pb[:, 0:3])
    if s_vel[0] > 0 or s_vel[1] > 0:
        out[:, K.V0:K.V0 + 3] += e("velocity", P[:, 3:6], Pb[:, 3:6])
    if s_att[0] > 0 or s_att[1] > 0:
        R0 = out[:, K.R0_:K.R0_ + 9].reshape(B, 3, 3)
        dR0 = rodrigues(e("attitude", P[:, 6:9], Pb[:, 6:9]))
        out[:, K.R0_:K.R0_ + 9] = (R0 @ dR0).reshape(B, 9)
        R = qs[..., K.R_:K.R_ + 9].reshape(B, n, 3, 3)
        dR = rodrigues(e("attitude", Qn[..., 6:9], Qb[..., 6:9]))
        qs[..., K.R_:K.R_ + 9] = (R @ dR).reshape(B, n, 9)
    if s_rate[0] > 0 or s_rate[1] > 0:
        out[:, K.OM0:K.OM0 + 3] += e("rate", P[:, 9:12], Pb[:, 9:12])
        qs[..., K.OM:K.OM + 3] += e("rate", Qn[..., 9:12], Qb[..., 9:12])
    if sig["link"][0] > 0 or sig["link"][1] > 0:
        q = qs[..., K.Q:K.Q + 3]
        qs[..., K.Q:K.Q + 3] = np.einsum("bnij,bnj->bni",
                                         rodrigues(e("link", Qn[..., 0:3], Qb[..., 0:3])), q)
    if sig["link_rate"][0] > 0 or sig["link_rate"][1] > 0:
        q = qs[..., K.Q:K.Q + 3]
        w = qs[..., K.W:K.W + 3] + e("link_rate", Qn[..., 3:6], Qb[..., 3:6])
        qs[..., K.W:K.W + 3] = w - np.sum(w * q, axis=-1, keepdims=True) * q
    return out
