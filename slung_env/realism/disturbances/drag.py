"""Aerodynamic drag on the payload (a box) and on the quads (linear rotor drag).

Payload: quadratic drag of a box, per payload body axis k,
``F_b,k = -1/2 rho_air C_d A_k |v_b| v_b,k`` with ``v_b = R0^T (v0 - w)`` the air-relative
velocity in the payload frame and ``A_k`` the area of the faces normal to axis k
(``A_x = d_y d_z``, ``A_y = d_x d_z``, ``A_z = d_x d_y`` from ``dims``); the force acts at
the centre of mass (no torque), inertial ``R0 F_b``.

Quads: rotor drag (the H-force), linear in the air-relative velocity and in the rotor
plane: ``F_i = -c R_i diag(1, 1, 0) R_i^T (v_i - w)`` (N; ``c`` = ``rotor_drag``, kg/s).

Both are computed in the physics pass (``slung_env.realism.kernels.drag_wrench``); their
numpy definitions, which the tests compare it with, are in ``tests/realism_reference``.
"""

from __future__ import annotations

import numpy as np


def face_areas(dims) -> np.ndarray:
    """(A_x, A_y, A_z) of a box of ``dims`` (m^2)."""
    dx, dy, dz = (float(d) for d in dims)
    return np.array([dy * dz, dx * dz, dx * dy])
