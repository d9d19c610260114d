"""Domain randomisation: each system's physical parameters drawn at every reset.

Uniform draws (relative half-widths from the ``realism`` config group; 0 = not drawn),
from a child of the system's own seed sequence (``slung_env.realism``), in this order:

=========================== ================================================================
parameter                   draw
=========================== ================================================================
payload mass ``m0``         ``m0 (1 + U(-r, r))``, r = ``payload_mass_range``
payload inertia ``J0``      ``J0 (1 + U(-r, r))`` (one scale), r = ``payload_inertia_range``
CoM offset ``c`` (m)        ``U(-r, r)`` per payload axis: every ``rho_i -> rho_i - c`` (the
                            attachment points seen from the shifted centre of mass),
                            r = ``com_offset_range`` (attachment points on one line,
                            e.g. n = 2: the offset's part off the line is dropped)
link lengths ``l_i``        ``l_i (1 + U(-r, r))`` each, r = ``link_length_range``
quad masses ``m_i``         ``m_i (1 + U(-r, r))`` each, r = ``quad_mass_range``
thrust coefficient ``k_i``  ``1 + U(-r, r)`` each: the applied ``(f, M)`` of quad i is
                            ``k_i`` times the command, r = ``thrust_coeff_range``
motor time constant         ``motor_tau (1 + U(-r, r))`` each, r = ``motor_tau_range``
=========================== ================================================================

The physical ones go to the task through ``Task.set_system_params``, so the hover shares
``task.hover_f`` (what the ``normalized`` action map's zero means) follow each system's
TRUE parameters; the thrust coefficient and the motor constant are actuator errors the
action maps do not know. ``Task.params`` stays the NOMINAL ``SystemParams`` (what the
baselines use); ``Realism.true_params(b)`` is system b's true one.
"""

from __future__ import annotations

import numpy as np

#: the draws per system, in order (each block drawn only if its range is > 0)
FIELDS = ("payload_mass_range", "payload_inertia_range", "com_offset_range",
          "link_length_range", "quad_mass_range", "thrust_coeff_range", "motor_tau_range")


class DrawnParams:
    """One system's drawn physical parameters with ``SystemParams``' attributes (what
    ``Task.set_system_params``, ``packed_params`` and ``hover_thrusts`` read), valid by
    construction (positive scales of a valid system), so not validated again at every
    reset; ``to_system_params()`` gives the validated ``SystemParams``."""

    def __init__(self, nominal, m0, J0_scale, rho, l, m):
        self.n, self.g = nominal.n, nominal.g
        self.m0 = float(m0)
        self.J0 = np.asarray(nominal.J0) * J0_scale
        self.J0inv = np.asarray(nominal.J0inv) / J0_scale
        self.rho, self.l, self.m = rho, l, m
        self.J, self.Jinv = nominal.J, nominal.Jinv

    def to_system_params(self):
        from .params import SystemParams

        return SystemParams(m0=self.m0, J0=self.J0, rho=self.rho, m=self.m, J=self.J,
                            l=self.l, g=self.g)


def _in_hull_plane(xy: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The horizontal CoM offset ``c`` kept where a level hover exists: for attachment
    points that span only a line (n = 2, collinear layouts) its component off that line is
    dropped (a level payload cannot hang with its CoM off the line of its links)."""
    d = xy - xy.mean(axis=0)
    _, sv, vt = np.linalg.svd(d)
    if sv.size < 2 or sv[1] <= 1e-9 * max(sv[0], 1e-300):
        e = vt[0]
        return e * float(e @ c)
    return c


def draw(rc, nominal, rng) -> dict:
    """One system's draws from generator ``rng``: ``{"params": DrawnParams or None,
    "thrust_coeff": (n,), "motor_tau": (n,), "values": {name: value}}``."""
    n = nominal.n
    u = lambda r, size=None: rng.uniform(-r, r, size)  # noqa: E731
    vals = {}
    m0, s, rho = nominal.m0, 1.0, np.array(nominal.rho)
    l, m = np.array(nominal.l), np.array(nominal.m)
    if rc.payload_mass_range > 0:
        vals["payload_mass"] = m0 = m0 * (1.0 + u(rc.payload_mass_range))
    if rc.payload_inertia_range > 0:
        s = 1.0 + u(rc.payload_inertia_range)
        vals["payload_inertia_scale"] = s
    if rc.com_offset_range > 0:
        c = u(rc.com_offset_range, 3)
        c[:2] = _in_hull_plane(rho[:, :2], c[:2])
        vals["com_offset"] = c
        rho = rho - c
    if rc.link_length_range > 0:
        vals["link_length"] = l = l * (1.0 + u(rc.link_length_range, n))
    if rc.quad_mass_range > 0:
        vals["quad_mass"] = m = m * (1.0 + u(rc.quad_mass_range, n))
    k = np.ones(n)
    if rc.thrust_coeff_range > 0:
        vals["thrust_coeff"] = k = 1.0 + u(rc.thrust_coeff_range, n)
    tau = np.full(n, float(rc.motor_tau))
    if rc.motor_tau_range > 0:
        vals["motor_tau"] = tau = tau * (1.0 + u(rc.motor_tau_range, n))
    physical = any(f in vals for f in ("payload_mass", "payload_inertia_scale", "com_offset",
                                       "link_length", "quad_mass"))
    params = DrawnParams(nominal, m0, s, rho, l, m) if physical else None
    return {"params": params, "thrust_coeff": k, "motor_tau": tau, "values": vals}


def hover_thrusts_batch(params: list) -> np.ndarray:
    """``dynamics.hover_thrusts`` of many systems (len, n) at once: the minimum-norm
    tensions ``A^+ b`` where they solve ``A T = b`` and are all >= 0 (then they ARE the constrained
    minimum-norm solution), ``hover_thrusts`` itself for the others."""
    from .dynamics import hover_thrusts

    rho = np.stack([p.rho for p in params])
    k, n = rho.shape[:2]
    g = np.array([p.g for p in params])
    m = np.stack([np.asarray(p.m, dtype=np.float64) for p in params])
    A = np.stack([np.ones((k, n)), rho[..., 0], rho[..., 1]], axis=1)          # (k, 3, n)
    b = np.zeros((k, 3))
    b[:, 0] = np.array([p.m0 for p in params]) * g
    with np.errstate(all="ignore"):
        T = np.einsum("kij,kj->ki", np.linalg.pinv(A), b)       # minimum norm (any rank)
    scale = np.maximum(1.0, np.abs(b[:, 0]))
    res = np.max(np.abs(np.einsum("kij,kj->ki", A, T) - b), axis=1)
    ok = np.all(np.isfinite(T), axis=1) & (T.min(axis=1) >= -1e-12 * scale) & (res <= 1e-9 * scale)
    out = m * g[:, None] + np.maximum(T, 0.0)
    for j in np.flatnonzero(~ok):
        out[j] = hover_thrusts(params[j])
    return out
