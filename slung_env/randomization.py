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
                            r = ``com_offset_range``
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


def draw(rc, nominal, rng) -> dict:
    """One system's draws from generator ``rng``: ``{"params": SystemParams or None,
    "thrust_coeff": (n,), "motor_tau": (n,), "values": {name: value}}``."""
    n = nominal.n
    u = lambda r, size=None: rng.uniform(-r, r, size)  # noqa: E731
    vals = {}
    m0, J0, rho = nominal.m0, np.array(nominal.J0), np.array(nominal.rho)
    l, m = np.array(nominal.l), np.array(nominal.m)
    if rc.payload_mass_range > 0:
        vals["payload_mass"] = m0 = m0 * (1.0 + u(rc.payload_mass_range))
    if rc.payload_inertia_range > 0:
        s = 1.0 + u(rc.payload_inertia_range)
        vals["payload_inertia_scale"] = s
        J0 = J0 * s
    if rc.com_offset_range > 0:
        c = u(rc.com_offset_range, 3)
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
    params = nominal.replace(m0=m0, J0=J0, rho=rho, l=l, m=m) if physical else None
    return {"params": params, "thrust_coeff": k, "motor_tau": tau, "values": vals}
