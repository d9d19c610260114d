"""Aerodynamic drag on the payload (a box) and on the quads (linear rotor drag).

Payload: quadratic drag of a box, per payload body axis k,
``F_b,k = -1/2 rho_air C_d A_k |v_b| v_b,k`` with ``v_b = R0^T (v0 - w)`` the air-relative
velocity in the payload frame and ``A_k`` the area of the faces normal to axis k
(``A_x = d_y d_z``, ``A_y = d_x d_z``, ``A_z = d_x d_y`` from ``dims``); the force acts at
the centre of mass (no torque), inertial ``R0 F_b``.

Quads: rotor drag (the H-force), linear in the air-relative velocity and in the rotor
plane: ``F_i = -c R_i diag(1, 1, 0) R_i^T (v_i - w)`` (N; ``c`` = ``rotor_drag``, kg/s).
"""

from __future__ import annotations

import numpy as np


def face_areas(dims) -> np.ndarray:
    """(A_x, A_y, A_z) of a box of ``dims`` (m^2)."""
    dx, dy, dz = (float(d) for d in dims)
    return np.array([dy * dz, dx * dz, dx * dy])


def payload_drag(R0: np.ndarray, v0: np.ndarray, wind: np.ndarray, cd: float, areas,
                 rho_air: float) -> np.ndarray:
    """Inertial drag force (B, 3) on the payload."""
    vb = np.einsum("bji,bj->bi", R0, v0 - wind)
    Fb = -0.5 * rho_air * cd * np.asarray(areas) * np.linalg.norm(vb, axis=1, keepdims=True) * vb
    return np.einsum("bij,bj->bi", R0, Fb)


def rotor_drag(R: np.ndarray, v: np.ndarray, wind: np.ndarray, c: float) -> np.ndarray:
    """Inertial rotor-drag forces (B, n, 3) on the quads."""
    vb = np.einsum("bnji,bnj->bni", R, v - wind[:, None, :])
    vb[..., 2] = 0.0
    return -c * np.einsum("bnij,bnj->bni", R, vb)
