"""``rotor_thrusts``: the four rotor thrusts of each quad, through an X-frame mixer.

Rotors (quad body frame, x forward, y right, z DOWN, arms of ``arm_length`` a at 45
degrees, ``d = a / sqrt 2``), each pushing ``-T_j e3`` at ``r_j = (x_j, y_j, 0)``:

====== =========== ======== =========
rotor  position    spin s_j yaw c s_j
====== =========== ======== =========
0      (+d, +d)    +1       front right
1      (-d, -d)    +1       rear left
2      (+d, -d)    -1       front left
3      (-d, +d)    -1       rear right
====== =========== ======== =========

Mixer ``(f, M) = A T``: ``f = sum T_j``, ``M1 = -sum y_j T_j``, ``M2 = sum x_j T_j``,
``M3 = c sum s_j T_j`` (``c`` = ``yaw_coefficient``, m). So the moment limits follow from
the geometry: with ``0 <= T_j <= T_max = f_max / 4``, ``|M1|, |M2| <= 2 d T_max`` (=
``moment_limits[:2]``) and ``|M3| <= 2 c T_max = c f_max / 2`` (half the ``physical``
mode's default yaw limit), and not all at once (the feasible set is the image of the
box). ``inverse`` is ``A^-1`` (exact to rounding, 1e-12, inside the limits).

Per quad ``Box(-1, 1, (4,))``, one entry per rotor: -1 -> 0 N, 0 -> a quarter of the
quad's hover share, +1 -> ``T_max``, piecewise linear (so the zero action is the
constant-thrust hover). Thrust caps (``task.thrust_cap``) scale each rotor's ``T_max``
to ``cap / 4``; moment caps clip the mixed moments. ``last_action`` holds the clipped
rotor actions.
"""

from __future__ import annotations

import math

import numpy as np

from .base import ActionMap

#: rotor positions (units of d) and spins
_XY = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])
_SPIN = np.array([1.0, 1.0, -1.0, -1.0])


def mixer_matrix(arm_length: float, yaw_coefficient: float) -> np.ndarray:
    """A (4, 4): ``(f, M1, M2, M3) = A T``."""
    d = arm_length / math.sqrt(2.0)
    A = np.empty((4, 4))
    A[0] = 1.0
    A[1] = -d * _XY[:, 1]
    A[2] = d * _XY[:, 0]
    A[3] = yaw_coefficient * _SPIN
    return A


def mix(T: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Rotor thrusts (..., 4) -> (f, M1, M2, M3) (..., 4)."""
    return T @ A.T


def inverse(u: np.ndarray, A: np.ndarray) -> np.ndarray:
    """(f, M1, M2, M3) (..., 4) -> rotor thrusts (..., 4) (unclipped)."""
    return u @ np.linalg.inv(A).T


class RotorThrustActions(ActionMap):
    name = "rotor_thrusts"

    def __init__(self, config):
        super().__init__(config)
        a = config.actuation
        self.A = mixer_matrix(a.arm_length, a.yaw_coefficient)
        self.Ainv = np.linalg.inv(self.A)
        #: moments every rotor can give together at the hover thrust: the square inside
        #: the mixer's roll/pitch diamond (half the single-axis limits), and the yaw limit
        #: ``c f_max / 2`` halved likewise; what a controller should size its loops for
        m = config.moment_limits
        self.controller_moment_limits = np.array([m[0] / 2, m[1] / 2,
                                                  a.yaw_coefficient * config.thrust_limit / 4])

    def bounds(self):
        return -np.ones(4, dtype=np.float32), np.ones(4, dtype=np.float32)

    def rotor_limits(self, task) -> np.ndarray:
        """Per-rotor capability (1 or B, n) (N): f_max / 4, or the thrust cap / 4."""
        tmax = np.asarray(task.f_max) / 4.0
        if task.thrust_cap is not None:
            tmax = np.minimum(tmax, task.thrust_cap / 4.0)
        return tmax

    def to_thrusts(self, a, task) -> np.ndarray:
        """Clipped normalized rotor actions (B, n, 4) -> rotor thrusts (N)."""
        th = np.asarray(task.hover_f)[..., None] / 4.0
        tmax = self.rotor_limits(task)[..., None]
        return np.where(a <= 0.0, (a + 1.0) * th, th + a * (tmax - th))

    def to_actions(self, T, task) -> np.ndarray:
        """Rotor thrusts (B, n, 4) -> normalized rotor actions (clipped to the box)."""
        th = np.asarray(task.hover_f)[..., None] / 4.0
        tmax = self.rotor_limits(task)[..., None]
        T = np.clip(T, 0.0, tmax)
        return np.where(T <= th, T / th - 1.0, (T - th) / np.maximum(tmax - th, 1e-300))

    def apply(self, actions, task) -> bool:
        if not np.all(np.isfinite(actions)):
            return False
        a = np.clip(actions, -1.0, 1.0)
        u = mix(self.to_thrusts(a, task), self.A)
        if task.moment_cap is not None:
            u[..., 1:] = np.clip(u[..., 1:], -task.moment_cap, task.moment_cap)
        task.inputs[:] = u
        task.last_action[:] = a
        return True
