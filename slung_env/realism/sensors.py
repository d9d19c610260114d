"""Sensor models: what the policy (observation) and the baselines (``task.S_measured``)
see instead of the true state, when ``realism`` switches them on.

A measurement is a packed state (``slung_env.fields`` layout) built from the true one,
per group (std ``noise_<group>``, per-episode constant bias of std ``bias_<group>``):

============ ======================================== ===================================
group        fields                                   model
============ ======================================== ===================================
position     payload ``x0``                           ``x0 + b + n``
velocity     payload ``v0``                           ``v0 + b + n``
attitude     ``R0``, every ``R_i``                    ``R exp(hat(b + n))`` (body frame)
rate         ``Omega0``, every ``Omega_i``            ``Omega + b + n``
link         every ``q_i``                            ``exp(hat(b + n)) q_i`` (inertial)
link_rate    every ``omega_i``                        ``omega + b + n``, then made
                                                      perpendicular to the measured q_i
============ ======================================== ===================================

Each group with a zero noise and zero bias is copied exactly (so with everything zero the
measurement IS the state, bit for bit). Noise: counter-based normals (stream ``SENSOR``,
counter = control step since reset; ``disturbances.noise``), biases drawn at reset from
the system's realism stream. The quad positions and velocities in the observation follow
from the measured state (``quad_pos_vel_rows``), so every field is consistent.

**Latency** of k control steps (``obs_latency``): the observation after step t is built
from the measurement of step t - k. First-step behaviour: at reset the whole delay line
is filled with the reset's measurement, so the first k observations after a reset repeat
the reset's observation (``obs[t] = obs[0]`` for t <= k, then ``obs[t] = obs'[t - k]``
where ``obs'`` is the undelayed stream). The last-action part of the observation is not
delayed (the policy knows what it sent). The global state is built from the same
measurement (the critic sees what the actors see).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .. import fields as F
from ..physics import kernel as K
from .disturbances import noise
from ..physics.jit import JIT

GROUPS = ("position", "velocity", "attitude", "rate", "link", "link_rate")


def noise_dim(n: int) -> int:
    """Normals per measurement: 12 payload + 12 per quad."""
    return 12 + 12 * n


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


def _sigmas(rc) -> dict:
    return {g: (getattr(rc, f"noise_{g}"), getattr(rc, f"bias_{g}")) for g in GROUPS}


def measure(S: np.ndarray, n: int, rc, keys, counters, bias: np.ndarray) -> np.ndarray:
    """Measured packed states (B, D) of true ``S`` (B, D): noise of (keys, counters) plus
    ``bias`` (B, 12 + 12 n) (already scaled)."""
    out = S.copy()
    sig = _sigmas(rc)
    if not any(a > 0 or b > 0 for a, b in sig.values()):
        return out
    B = S.shape[0]
    xi = noise.normals(keys, counters, noise.SENSOR, noise_dim(n))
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


def draw_biases(keys: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The constant biases (k, 12 + 12 n) of the systems with episode keys ``keys``:
    normals of (key, 0, ``noise.BIAS``) scaled by ``bias_<group>`` (``scale``:
    ``bias_scale(rc, n)``)."""
    return noise.normals(keys, np.zeros(len(keys), dtype=np.int64), noise.BIAS,
                         scale.shape[0]) * scale


def bias_scale(rc, n: int) -> np.ndarray:
    """The bias std of every measured component (12 + 12 n)."""
    sig = _sigmas(rc)
    scale = np.empty(noise_dim(n))
    payload = ("position", "velocity", "attitude", "rate")
    for k, g in enumerate(payload):
        scale[3 * k:3 * k + 3] = sig[g][1]
    per = ("link", "link_rate", "attitude", "rate")
    for i in range(n):
        for k, g in enumerate(per):
            scale[12 + 12 * i + 3 * k:12 + 12 * i + 3 * k + 3] = sig[g][1]
    return scale


class DelayLine:
    """k-step delay of measured states (B, D): ``push`` the newest, read the delayed."""

    def __init__(self, k: int, B: int, D: int):
        self.k = int(k)
        self.buf = np.zeros((self.k + 1, B, D))

    def put(self, rows, t: np.ndarray, Sm: np.ndarray) -> np.ndarray:
        """Store the measurements ``Sm`` of systems ``rows`` at their steps ``t``; rows with
        t == 0 fill the whole line. Returns their delayed measurements."""
        if self.k == 0:
            return Sm
        fresh = t == 0
        slot = t % (self.k + 1)
        if rows is None:
            rows = np.arange(Sm.shape[0])
        self.buf[slot, rows] = Sm
        if np.any(fresh):
            self.buf[:, rows[fresh]] = Sm[fresh][None]
        return self.buf[(t - self.k) % (self.k + 1), rows]


@njit(**JIT)
def quad_pos_vel_rows(lo, hi, args):
    """Quad positions and velocities of the measured states (a job after the measurement, ``Task._measure_job``;
    rows already NON_FINITE are skipped)."""
    Sm, P, code, X, V = args
    for b in range(lo, hi):
        if code[b] == 1:
            continue
        ok = True
        for j in range(Sm.shape[1]):
            if not np.isfinite(Sm[b, j]):
                ok = False
        if ok:
            K.quad_pos_vel_row(Sm[b], K.row(P, b), X[b], V[b])
