"""``ctatt``: collective thrust and attitude setpoints, tracked by an onboard attitude loop
over the onboard rate loop of ``ctbr``.

Per quad ``Box(-1, 1, (4,))``, in the paper's world frame (e3 down, gravity along +e3, the
thrust along -R e3):

* ``a[0]``: thrust as in ``normalized`` (-1 -> 0 N, 0 -> the hover share, +1 -> the
  capability);
* ``a[1:3]``: the tilt of the thrust axis, ``theta = a[1:3] * max_tilt`` (rad, world x and
  y): the desired thrust direction ``-b3_d`` leans from straight up by ``|theta|`` towards
  the horizontal direction ``theta / |theta|``. So ``a[1] > 0`` pushes the quad towards +x
  whatever its yaw. The tilt is largest, ``sqrt(2) max_tilt``, at the box's corners;
* ``a[3]``: the yaw setpoint ``psi_d = a[3] * pi`` (rad, about e3, world frame).

The rotation ``D = [b1_d b2_d b3_d]`` is built as in the geometric controller: ``b1c =
(cos psi_d, sin psi_d, 0)``, ``b2_d = b3_d x b1c / |.|``, ``b1_d = b2_d x b3_d``; the setpoint
is ``R_d = D R_h``, with ``R_h`` the quad's attitude in the hover equilibrium
(``task.hover_equilibrium()``: ``I`` for vertical links, so ``R_d = D``; tilted links lean
it along the link). So the zero action is the hover thrust at the hover attitude, the
equilibrium, for every layout; the tilt and yaw rotate it in the world frame.

**Attitude loop** (onboard, at the CONTROL rate, on the true attitude, as the rate loop
uses the true body rate)::

    Omega_c = clip(-K_att e_R, -max_body_rate, max_body_rate),
    e_R = vee(R_d^T R - R^T R_d) / 2,         K_att = diag(attitude_gain)

held over the control period and tracked by ``ctbr``'s rate loop at the physics rate
(``M = J K (Omega_c - Omega) + Omega x J Omega``, clipped to the moment limits). With the
default gains (attitude (8, 8, 4) 1/s over rate (40, 40, 20) 1/s) each small-angle axis is
the overdamped second-order loop ``s^2 + K s + K K_att`` (damping 1.12); its 2 % settling
time is 0.40 s (roll, pitch) and 0.79 s (yaw), plus the sample and hold, for steps small
enough not to saturate the moments (``tests/test_realism.py``). With action latency the
rate command, not the setpoint, is delayed. ``last_action`` is the clipped normalized
action.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..physics import kernel as K
from ..physics.jit import BORROW
from .ctbr import CTBRActions


class CTATTActions(CTBRActions):
    name = "ctatt"

    def __init__(self, config):
        super().__init__(config)
        rc = config.realism
        self.att_gain = np.asarray(rc.attitude_gain, dtype=np.float64)
        self.max_tilt = float(rc.max_tilt)

    def rate_command(self, a, task) -> np.ndarray:
        """The attitude loop's body-rate command (B, n, 3) (rad/s) for the clipped actions
        ``a``, from the current attitudes (``attitude_rates``)."""
        out = np.empty(a.shape[:-1] + (3,))
        attitude_rates(np.ascontiguousarray(a, dtype=np.float64), task.S,
                       self.hover_attitudes(task).reshape(-1, 9), self.max_tilt,
                       self.att_gain, self.max_rate, out)
        return out

    def hover_attitudes(self, task) -> np.ndarray:
        """The quads' hover attitudes ``R_h`` (n, 3, 3) of ``task``'s equilibrium."""
        Rh = getattr(self, "_Rh", None)
        if Rh is None:
            Rh = self._Rh = np.ascontiguousarray(task.hover_equilibrium().R, dtype=np.float64)
        return Rh

    def setpoint(self, Rd: np.ndarray, task) -> np.ndarray:
        """The normalized ``a[1:4]`` (..., n, 3) whose setpoint is the attitude ``Rd``
        (..., n, 3, 3) (``setpoint_of(Rd R_h^T)``; clipped to the box)."""
        Rh = self.hover_attitudes(task)
        return setpoint_of(Rd @ np.swapaxes(Rh, -1, -2), self.max_tilt)


@njit(**BORROW)
def attitude_rates(A, S, Rh, max_tilt, gain, max_rate, out):
    """The attitude loop: body-rate commands ``out`` (B, n, 3) (rad/s) for the finite
    actions A (B, n, 4) (clipped to the box here), packed states S (B, D) and hover
    attitudes Rh (n, 9) (row-major); the compiled form of ``reference_rates``."""
    B, n = A.shape[0], A.shape[1]
    for b in range(B):
        for i in range(n):
            tx = min(max(A[b, i, 1], -1.0), 1.0) * max_tilt
            ty = min(max(A[b, i, 2], -1.0), 1.0) * max_tilt
            psi = min(max(A[b, i, 3], -1.0), 1.0) * math.pi
            ang = math.sqrt(tx * tx + ty * ty)
            sc = math.sin(ang) / ang if ang > 0.0 else 1.0
            b3 = (-sc * tx, -sc * ty, math.cos(ang))
            b2 = K.cross(b3, (math.cos(psi), math.sin(psi), 0.0))
            nb = math.sqrt(K.dot(b2, b2))
            b2 = (b2[0] / nb, b2[1] / nb, b2[2] / nb)
            b1 = K.cross(b2, b3)
            D = (b1[0], b2[0], b3[0], b1[1], b2[1], b3[1], b1[2], b2[2], b3[2])
            Rd = K.mm(D, K.m9(Rh[i], 0))                       # R_d = D R_h
            E = K.mtm(Rd, K.m9(S[b], K.PAYLOAD + K.QUAD * i + K.R_))   # R_d^T R
            eR = (0.5 * (E[7] - E[5]), 0.5 * (E[2] - E[6]), 0.5 * (E[3] - E[1]))
            for k in range(3):
                w = -gain[k] * eR[k]
                out[b, i, k] = min(max(w, -max_rate[k]), max_rate[k])


def reference_rates(actions, S, Rh, max_tilt, gain, max_rate) -> np.ndarray:
    """The numpy definition of the attitude loop (``attitude_rates`` is tested against it):
    ``clip(-K_att e_R, -max_body_rate, max_body_rate)`` (B, n, 3) with ``R_d = D R_h``, D
    from ``desired_attitude``."""
    from .. import fields as F

    a = np.clip(actions, -1.0, 1.0)
    R = F.quad_field(S, "R", a.shape[-2]).reshape(a.shape[:-1] + (3, 3))
    Rd = desired_attitude(a[..., 1:3] * max_tilt, a[..., 3] * math.pi) @ Rh
    E = np.swapaxes(Rd, -1, -2) @ R
    W = E - np.swapaxes(E, -1, -2)
    eR = 0.5 * np.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], axis=-1)
    return np.clip(-np.asarray(gain) * eR, -np.asarray(max_rate), np.asarray(max_rate))


def desired_attitude(theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """D (..., 3, 3) from the tilt ``theta`` (..., 2) (rad, world x, y; see the module
    docstring) and the yaw ``psi`` (...) (rad)."""
    ang = np.linalg.norm(theta, axis=-1)
    s = np.where(ang > 0, np.sin(ang) / np.where(ang > 0, ang, 1.0), 1.0)
    b3 = np.stack([-s * theta[..., 0], -s * theta[..., 1], np.cos(ang)], axis=-1)
    b1c = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=-1)
    b2 = np.cross(b3, b1c)
    b2 /= np.linalg.norm(b2, axis=-1, keepdims=True)    # |tilt| < pi/2: never degenerate
    b1 = np.cross(b2, b3)
    return np.stack([b1, b2, b3], axis=-1)


def setpoint_of(D: np.ndarray, max_tilt: float) -> np.ndarray:
    """The inverse of ``desired_attitude`` as a normalized ``a[1:4]`` (..., 3): the tilt of
    ``-D e3`` over ``max_tilt`` and the yaw whose ``b1c`` gives ``D``'s ``b2``, over pi
    (clipped to the box)."""
    b3, b2 = D[..., :, 2], D[..., :, 1]
    h = -b3[..., :2]
    hn = np.linalg.norm(h, axis=-1, keepdims=True)
    ang = np.arctan2(hn, b3[..., 2:3])
    theta = np.where(hn > 0, h / np.where(hn > 0, hn, 1.0), 0.0) * ang
    psi = np.arctan2(-b2[..., 0], b2[..., 1])
    out = np.concatenate([theta / max_tilt, psi[..., None] / math.pi], axis=-1)
    return np.clip(out, -1.0, 1.0)
