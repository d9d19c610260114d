"""``ctbr``: collective thrust and body-rate commands, tracked by an onboard rate loop.

Per quad ``Box(-1, 1, (4,))``: ``a[0]`` thrust as in ``normalized`` (-1 -> 0 N, 0 -> the
hover share, +1 -> the capability); ``a[1:4]`` body-rate command
``Omega_c = a[1:4] * max_body_rate`` (rad/s, quad body frame; ``max_body_rate`` in the
``realism`` group, default (6, 6, 3)). The zero action is: hover thrust, hold the
attitude still.

**Rate loop** (onboard, at the PHYSICS rate, i.e. every RK4 substep, on the true body
rate; run by ``slung_env.realism``)::

    M = J K (Omega_c - Omega) + Omega x J Omega,    K = diag(rate_gain)

with the quad's nominal inertia ``J``, then clipped per axis to the moment limits
(``task.M_max``, and ``task.moment_cap`` where set). Unsaturated and without motor lag
the body rate obeys ``dOmega/dt = K (Omega_c - Omega)`` exactly: a first-order response
of time constant ``1 / K_k`` per axis; with the default gains (40, 40, 20) 1/s the
2 % settling time is ``4 / K_k`` = 0.1 s (roll, pitch) and 0.2 s (yaw) (the physics
step adds at most one step of delay). ``last_action`` is the clipped normalized action.
"""

from __future__ import annotations

import numpy as np

from .base import ActionMap, map_ctbm


class CTBRActions(ActionMap):
    name = "ctbr"
    #: the Task runs ``rate_loop`` at the physics rate (``slung_env.realism``)
    inner_loop = True

    def __init__(self, config):
        super().__init__(config)
        rc = config.realism
        self.max_rate = np.asarray(rc.max_body_rate, dtype=np.float64)
        self.gain = np.asarray(rc.rate_gain, dtype=np.float64)
        p = config.system_params
        self.J = np.array(p.J)                            # (n, 3, 3), nominal
        self.rate_cmd = None

    def bounds(self):
        return -np.ones(4, dtype=np.float32), np.ones(4, dtype=np.float32)

    def apply(self, actions, task) -> bool:
        if not np.all(np.isfinite(actions)):
            return False
        a = np.clip(actions, -1.0, 1.0)
        ctbm = np.zeros(a.shape)
        ctbm[..., 0] = a[..., 0]
        ok = map_ctbm(ctbm, False, task.hover_f, task.f_max, task.M_max, task.thrust_cap,
                      task.moment_cap, task.inputs, task.last_action)
        task.last_action[..., 1:] = a[..., 1:]
        task.inputs[..., 1:] = 0.0                      # filled by the rate loop
        self.rate_cmd = self.rate_command(a, task)
        return ok

    def rate_command(self, a, task) -> np.ndarray:
        """The body-rate command (B, n, 3) (rad/s) of the clipped actions ``a``, held over
        the control period: here ``a[1:4] * max_body_rate`` (``ctatt`` overrides it)."""
        return a[..., 1:] * self.max_rate

    def rate_loop(self, S, rate_cmd, task) -> np.ndarray:
        """Moments (B, n, 3) of the rate loop for packed states S (B, D)."""
        from .. import fields as F

        n = task.n
        Om = F.quad_field(S, "Omega", n)
        JOm = np.einsum("nij,bnj->bni", self.J, Om)
        M = (np.einsum("nij,bnj->bni", self.J, self.gain * (rate_cmd - Om))
             + np.cross(Om, JOm))
        lim = np.broadcast_to(task.M_max, M.shape)
        if task.moment_cap is not None:
            lim = np.minimum(lim, task.moment_cap)
        return np.clip(M, -lim, lim)
