"""Domain randomisation: each system's physical parameters drawn at every reset.

Uniform draws (relative half-widths from the ``realism`` config group; 0 = not drawn),
vectorised over the systems being reset (``draw_batch``): each system's uniforms come from
its episode key (``disturbances.noise``, stream ``RESET``, drawn from a child of the
system's own seed sequence in ``slung_env.realism``), one fixed column per value
(``COLUMNS``), so switching one range on or off leaves the other draws as they are:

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

The physical ones go to the task through ``Task.set_packed_params``, so the hover shares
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
        from ..params import SystemParams

        return SystemParams(m0=self.m0, J0=self.J0, rho=self.rho, m=self.m, J=self.J,
                            l=self.l, g=self.g)


def hull_line(xy: np.ndarray):
    """The unit direction of the line that attachment points ``xy`` (n, 2) span, or None
    where they span the plane."""
    d = xy - xy.mean(axis=0)
    _, sv, vt = np.linalg.svd(d)
    if sv.size < 2 or sv[1] <= 1e-9 * max(sv[0], 1e-300):
        return vt[0]
    return None


def physical(rc) -> bool:
    """Whether ``rc`` draws any physical parameter (the first five of ``FIELDS``)."""
    return any(getattr(rc, f) > 0 for f in FIELDS[:5])


def columns(n: int) -> dict:
    """Column slices of each drawn value in the uniforms of one system (``draw_batch``)."""
    sizes = (("payload_mass", 1), ("payload_inertia_scale", 1), ("com_offset", 3),
             ("link_length", n), ("quad_mass", n), ("thrust_coeff", n), ("motor_tau", n))
    out, o = {}, 0
    for name, k in sizes:
        out[name] = slice(o, o + k)
        o += k
    return out


def n_uniforms(n: int) -> int:
    """Uniforms per system that ``draw_batch`` reads."""
    return 5 + 4 * n


def draw_batch(rc, nominal, u: np.ndarray, line=False) -> dict:
    """The draws of k systems from their uniforms ``u`` (k, ``n_uniforms(n)``) in (0, 1):
    arrays ``m0`` (k,), ``J0_scale`` (k,), ``com_offset`` (k, 3), ``rho`` (k, n, 3),
    ``l``, ``m``, ``thrust_coeff``, ``motor_tau`` (k, n), and ``physical`` (whether any
    physical parameter is drawn). A value whose range is 0 is the nominal one. ``line``:
    the nominal layout's ``hull_line`` where the caller has it (False: computed here)."""
    n = nominal.n
    k = u.shape[0]
    col = columns(n)
    v = lambda name, r: 1.0 + r * (2.0 * u[:, col[name]] - 1.0)  # noqa: E731
    m0 = np.full(k, float(nominal.m0))
    s = np.ones(k)
    c = np.zeros((k, 3))
    rho = np.broadcast_to(np.asarray(nominal.rho, dtype=np.float64), (k, n, 3)).copy()
    l = np.broadcast_to(np.asarray(nominal.l, dtype=np.float64), (k, n)).copy()
    m = np.broadcast_to(np.asarray(nominal.m, dtype=np.float64), (k, n)).copy()
    if rc.payload_mass_range > 0:
        m0 = m0 * v("payload_mass", rc.payload_mass_range)[:, 0]
    if rc.payload_inertia_range > 0:
        s = v("payload_inertia_scale", rc.payload_inertia_range)[:, 0]
    if rc.com_offset_range > 0:
        c = rc.com_offset_range * (2.0 * u[:, col["com_offset"]] - 1.0)
        if line is False:
            line = hull_line(np.asarray(nominal.rho)[:, :2])
        if line is not None:
            c[:, :2] = np.outer(c[:, :2] @ line, line)
        rho = rho - c[:, None, :]
    if rc.link_length_range > 0:
        l = l * v("link_length", rc.link_length_range)
    if rc.quad_mass_range > 0:
        m = m * v("quad_mass", rc.quad_mass_range)
    kc = (v("thrust_coeff", rc.thrust_coeff_range) if rc.thrust_coeff_range > 0
          else np.ones((k, n)))
    tau = np.full((k, n), float(rc.motor_tau))
    if rc.motor_tau_range > 0:
        tau = tau * v("motor_tau", rc.motor_tau_range)
    return {"m0": m0, "J0_scale": s, "com_offset": c, "rho": rho, "l": l, "m": m,
            "thrust_coeff": kc, "motor_tau": tau, "physical": physical(rc)}


def values(rc, d: dict, j: int) -> dict:
    """System j's drawn values ``{name: value}`` of a ``draw_batch`` result (only those
    whose range is > 0)."""
    out = {}
    for f, name, key in (("payload_mass_range", "payload_mass", "m0"),
                         ("payload_inertia_range", "payload_inertia_scale", "J0_scale"),
                         ("com_offset_range", "com_offset", "com_offset"),
                         ("link_length_range", "link_length", "l"),
                         ("quad_mass_range", "quad_mass", "m"),
                         ("thrust_coeff_range", "thrust_coeff", "thrust_coeff"),
                         ("motor_tau_range", "motor_tau", "motor_tau")):
        if getattr(rc, f) > 0:
            x = d[key][j]
            out[name] = float(x) if np.ndim(x) == 0 else np.array(x)
    return out


def packed_rows(P0: np.ndarray, nominal, d: dict) -> np.ndarray:
    """The kernel's packed parameter rows (k, LP) of ``draw_batch``'s systems, from the
    nominal row ``P0`` (``kernel.pack_params`` layout: the inertias scale, the rest is
    replaced)."""
    from ..physics import kernel as K

    k, n = d["l"].shape
    P = np.repeat(np.asarray(P0, dtype=np.float64)[None], k, axis=0)
    P[:, K.PM0] = d["m0"]
    P[:, K.PJ0:K.PJ0 + 9] *= d["J0_scale"][:, None]
    P[:, K.PJ0I:K.PJ0I + 9] /= d["J0_scale"][:, None]
    Q = P[:, K.PQUADS:].reshape(k, n, K.PQUAD)
    Q[..., K.PRHO:K.PRHO + 3] = d["rho"]
    Q[..., K.PM] = d["m"]
    Q[..., K.PL] = d["l"]
    return P


def params_of(nominal, d: dict, j: int) -> DrawnParams:
    """System j's ``DrawnParams`` of a ``draw_batch`` result."""
    return DrawnParams(nominal, d["m0"][j], d["J0_scale"][j], d["rho"][j].copy(),
                       d["l"][j].copy(), d["m"][j].copy())


def hover_thrusts_arrays(m0, rho, m, g, fallback=None) -> np.ndarray:
    """``dynamics.hover_thrusts`` of k systems (k, n) at once from arrays: the
    minimum-norm tensions ``A^+ b`` where they solve ``A T = b`` and are all >= 0 (then
    they ARE the constrained minimum-norm solution); ``fallback(j)`` (the exact solver)
    for the others."""
    k, n = rho.shape[:2]
    g = np.broadcast_to(np.asarray(g, dtype=np.float64), (k,))
    A = np.stack([np.ones((k, n)), rho[..., 0], rho[..., 1]], axis=1)          # (k, 3, n)
    b = np.zeros((k, 3))
    b[:, 0] = m0 * g
    with np.errstate(all="ignore"):
        try:                            # full row rank: T = A^T (A A^T)^-1 b, the minimum norm
            y = np.linalg.solve(np.einsum("kij,klj->kil", A, A), b[..., None])[..., 0]
            T = np.einsum("kji,kj->ki", A, y)
        except np.linalg.LinAlgError:   # some layout spans only a line (n = 2, collinear)
            T = np.einsum("kij,kj->ki", np.linalg.pinv(A), b)   # minimum norm (any rank)
    scale = np.maximum(1.0, np.abs(b[:, 0]))
    res = np.max(np.abs(np.einsum("kij,kj->ki", A, T) - b), axis=1)
    ok = np.all(np.isfinite(T), axis=1) & (T.min(axis=1) >= -1e-12 * scale) & (res <= 1e-9 * scale)
    out = m * g[:, None] + np.maximum(T, 0.0)
    for j in np.flatnonzero(~ok):
        out[j] = fallback(j)
    return out
