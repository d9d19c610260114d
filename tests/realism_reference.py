"""Numpy references of the realism models (test-only helpers): what the compiled passes of
``slung_env.realism.kernels`` are checked against.

* ``measure``: the sensor model (``slung_env.realism.sensors``' module docstring) of
  ``kernels.sense_rows``, without the delay line;
* ``psd``: the one-sided Dryden power spectral densities that
  ``slung_env.realism.disturbances.wind.Dryden`` is built to have, and ``dryden_step``, its
  filters stepped in numpy;
* ``advance_reference``: one control period of ``kernels.physics_rows`` in numpy with
  ``dynamics.advance`` (``command`` through the latency, ``push_force``, and per physics
  step the rate loop, the motor lag, the thrust coefficients and ``wrench_numpy``: the
  wind of ``wind_now``, ``payload_drag``, ``rotor_drag``); ``wrench`` is the same wrench
  from the compiled pieces of the physics pass.
"""

from __future__ import annotations

import math

import numpy as np

from numba import njit

from slung_env import fields as F
from slung_env.physics import kernel as K
from slung_env.physics.dynamics import advance
from slung_env.physics.jit import JIT
from slung_env.realism import sensors
from slung_env.realism.disturbances import noise
from slung_env.realism.kernels import drag_wrench, push_row, wind_row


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


# ----------------------------------------------------------------------------- one control period
def command(r) -> np.ndarray:
    """The command (B, n, 4, or 7 with an inner loop's body rates) that acts during this
    control period of Realism ``r``: the action map's, through the action latency (its
    ring ``r.delay.buf``, as ``kernels.command_row`` uses it)."""
    task = r.task
    cmd = task.inputs
    if r.inner:
        cmd = np.concatenate([cmd, task.action_map.rate_cmd], axis=-1)
    if r.delay is not None and r.delay.k > 0:
        k, buf, t = r.delay.k, r.delay.buf, task.t
        rows = np.arange(cmd.shape[0])
        buf[t % (k + 1), rows] = cmd
        return buf[(t - k) % (k + 1), rows].copy()
    return cmd.copy() if cmd is task.inputs else cmd


@njit(**JIT)
def _push_batch(keys, t, p_hit, force, out):
    d = np.empty(3)
    for b in range(keys.shape[0]):
        push_row(keys[b], t[b], p_hit, force, out[b], d)


def push_force(r) -> np.ndarray | None:
    """The push force (B, 3) of this control step (N, inertial; None: pushes off), from the
    compiled ``kernels.push_row``."""
    if not r.push_on:
        return None
    out = np.empty((r.B, 3))
    _push_batch(r.keys, np.ascontiguousarray(r.task.t, dtype=np.int64), *r._push_args(), out)
    return out


def dryden_step(d, keys: np.ndarray, counters: np.ndarray) -> np.ndarray:
    """Advance every system of ``Dryden`` ``d`` one step (normals of (keys, counters,
    WIND)); return the gusts (B, 3) in (u, v, w) axes."""
    xi = noise.normals(keys, counters, noise.WIND, 5)
    out = np.empty((d.x.shape[0], 3))
    for k, sl in enumerate(d._sl):
        Ad, G, C, _ = d.f[k]
        d.x[:, sl] = d.x[:, sl] @ Ad.T + xi[:, sl] @ G.T
        out[:, k] = d.x[:, sl] @ C
    return out


def wind_now(r, counters) -> np.ndarray:
    """The wind (B, 3) of Realism ``r`` at physics steps ``counters``: the mean plus the
    Dryden gust (stepped once) turned into the mean wind's heading; also ``r.wind``."""
    w = r.wind_mean.copy()
    if r.dryden is not None:
        g = dryden_step(r.dryden, r.keys, counters)
        c, s = np.cos(r.heading), np.sin(r.heading)
        mw = r.wind_mean[:, :2]
        nm = np.linalg.norm(mw, axis=1)
        c = np.where(nm > 0, mw[:, 0] / np.where(nm > 0, nm, 1.0), c)
        s = np.where(nm > 0, mw[:, 1] / np.where(nm > 0, nm, 1.0), s)
        w[:, 0] += c * g[:, 0] - s * g[:, 1]
        w[:, 1] += s * g[:, 0] + c * g[:, 1]
        w[:, 2] += g[:, 2]
    r.wind = w
    return w


def payload_drag(R0: np.ndarray, v0: np.ndarray, wind: np.ndarray, cd: float, areas,
                 rho_air: float) -> np.ndarray:
    """Inertial drag force (B, 3) on the payload (``disturbances.drag``)."""
    vb = np.einsum("bji,bj->bi", R0, v0 - wind)
    Fb = -0.5 * rho_air * cd * np.asarray(areas) * np.linalg.norm(vb, axis=1, keepdims=True) * vb
    return np.einsum("bij,bj->bi", R0, Fb)


def rotor_drag(R: np.ndarray, v: np.ndarray, wind: np.ndarray, c: float) -> np.ndarray:
    """Inertial rotor-drag forces (B, n, 3) on the quads (``disturbances.drag``)."""
    vb = np.einsum("bnji,bnj->bni", R, v - wind[:, None, :])
    vb[..., 2] = 0.0
    return -c * np.einsum("bnij,bnj->bni", R, vb)


@njit(**JIT)
def _wrench_rows(S, P, keys, ctr, turb, Ad, G, C, x, wmean, heading, W0, push, coef, crot, W,
                 wind):
    n = K.n_quads(P[0])
    X, V, xi = np.empty((n, 3)), np.empty((n, 3)), np.empty(5)
    for b in range(S.shape[0]):
        wv = wind_row(b, keys[b], ctr[b], turb, Ad, G, C, x, wmean, heading, wind, xi)
        pb = K.row(push, b)
        drag_wrench(S[b], K.row(P, b), wv, (pb[0], pb[1], pb[2]), K.row(W0, b), coef, crot,
                    W[b], X, V)


def wrench(r, base, push, counters):
    """The wind/drag/push wrench (B, W) of one physics step of Realism ``r`` from the
    compiled pieces of the physics pass (``kernels.wind_row``, ``kernels.drag_wrench``),
    plus ``base`` (the task's own, None: none); the Dryden filter stepped at ``counters``
    (None: no turbulence, counters 0). ``base`` itself where no model adds to it."""
    if not (r.drag_on or push is not None):
        return base
    W = np.empty((r.B, F.wrench_dim(r.n)))
    ctr = np.zeros(r.B, dtype=np.int64) if counters is None else counters
    _wrench_rows(r.task.S, r.task.P, r.keys, ctr, r.dryden is not None and counters is not None,
                 r._Ad, r._G, r._C, r._x, r.wind_mean, r.heading,
                 r._W0 if base is None else base, np.zeros((1, 3)) if push is None else push,
                 r._coef, float(r.rc.rotor_drag), W, r.wind)
    return W


def wrench_numpy(r, base, push, counters):
    """``wrench`` in numpy (``wind_now``, ``payload_drag``, ``rotor_drag``)."""
    if not (r.drag_on or push is not None):
        return base
    W = np.zeros((r.B, F.wrench_dim(r.n))) if base is None else np.array(
        np.broadcast_to(base, (r.B, base.shape[1])))
    if push is not None:
        W[:, 0:3] += push
    if r.drag_on:
        task = r.task
        wind = wind_now(r, counters) if r.wind_on else np.zeros((r.B, 3))
        S = task.S
        if r.rc.payload_drag > 0:
            R0 = S[:, K.R0_:K.R0_ + 9].reshape(r.B, 3, 3)
            W[:, 0:3] += payload_drag(R0, S[:, K.V0:K.V0 + 3], wind, r.rc.payload_drag,
                                      r.areas, r.rc.air_density)
        if r.rc.rotor_drag > 0:
            X = np.empty((r.B, r.n, 3))
            V = np.empty((r.B, r.n, 3))
            K.quad_pos_vel_batch(S, task.P, X, V)
            R = F.quad_field(S, "R", r.n).reshape(r.B, r.n, 3, 3)
            Wq = W[:, F.WRENCH_PAYLOAD_DIM:].reshape(r.B, r.n, F.WRENCH_QUAD_DIM)
            Wq[..., 0:3] += rotor_drag(R, V, wind, r.rc.rotor_drag)
    return W


def advance_reference(r) -> None:
    """One control period of Realism ``r`` with numpy and ``dynamics.advance``: the
    definition the compiled ``Realism.physics_job`` is tested against (the command through
    the latency, the push, then per physics step the rate loop, the motor lag, the thrust
    coefficients and the wrench; one ``advance`` of every substep where no per-substep
    model is on). Leaves ``task.inputs`` and ``r.applied_wrench`` as the job does."""
    task = r.task
    cmd = command(r)
    base = task.wrench
    push = push_force(r)
    k = None if r.thrust_coeff is None else r.thrust_coeff[..., None]
    if not r.per_substep:
        U = np.ascontiguousarray(cmd[..., :4])
        if k is not None:
            U = U * k
        W = wrench(r, base, push, None)
        advance(task.S, U, task.P, r.dt, r.substeps, W, task.attached)
    else:
        for s in range(r.substeps):
            U = np.array(cmd[..., :4])
            if r.inner:
                U[..., 1:] = task.action_map.rate_loop(task.S, cmd[..., 4:7], task)
            if r.lag:
                r.U_act += r._alpha * (U - r.U_act)
                U = r.U_act.copy()
            if k is not None:
                U *= k
            W = wrench_numpy(r, base, push, task.t * r.substeps + s)
            advance(task.S, U, task.P, r.dt, 1, W, task.attached)
    task.inputs[:] = U
    r.applied_wrench = W
