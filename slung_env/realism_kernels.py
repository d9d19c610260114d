"""Compiled row kernels of the realism pipeline (``slung_env.realism``): the sensor
measurement with its delay line, and the wind/drag/push wrench. Each is the compiled form
of a numpy reference (``sensors.measure``, ``disturbances.Dryden`` / ``drag``), which the
tests compare it with; both draw the same counter-based normals (``disturbances.noise``).
Row kernels ``fn(lo, hi, args)`` over rows [lo, hi), run with ``tasks.base.run_jobs``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import kernel as K
from .disturbances.noise import SENSOR, WIND, _uniform, fill_normals

_JIT = dict(cache=True, fastmath={"contract"}, error_model="numpy")


@njit(**_JIT)
def normal_j(key, counter, stream, j):
    """The j-th normal of (key, counter, stream), as ``noise.normals`` draws it."""
    jj = j - (j % 2)
    u1 = _uniform(key, counter, stream, jj)
    u2 = _uniform(key, counter, stream, jj + 1)
    r = math.sqrt(-2.0 * math.log(u1))
    if j % 2 == 0:
        return r * math.cos(2.0 * math.pi * u2)
    return r * math.sin(2.0 * math.pi * u2)


@njit(**_JIT)
def rodrigues9(p):
    th = math.sqrt(K.dot(p, p))
    if th > 1e-12:
        a = math.sin(th) / th
        c = (1.0 - math.cos(th)) / (th * th)
    else:
        a, c = 1.0, 0.5
    H = K.hat(p)
    H2 = K.mm(H, H)
    return (1.0 + a * H[0] + c * H2[0], a * H[1] + c * H2[1], a * H[2] + c * H2[2],
            a * H[3] + c * H2[3], 1.0 + a * H[4] + c * H2[4], a * H[5] + c * H2[5],
            a * H[6] + c * H2[6], a * H[7] + c * H2[7], 1.0 + a * H[8] + c * H2[8])


@njit(**_JIT)
def _e3(sig, g, z, j, bias, jb):
    """sigma_g * normals j..j+2 + bias jb..jb+2."""
    s = sig[g, 0]
    return (s * z[j] + bias[jb], s * z[j + 1] + bias[jb + 1], s * z[j + 2] + bias[jb + 2])


@njit(**_JIT)
def _put(m, o, v):
    m[o], m[o + 1], m[o + 2] = v[0], v[1], v[2]


@njit(**_JIT)
def sense_rows(lo, hi, args):
    """Measured states of rows [lo, hi) (``sensors.measure``: groups 0..5 = position,
    velocity, attitude, rate, link, link_rate; ``sig[g] = (noise std, on)``), through the
    k-step delay line ``buf`` (k + 1, B_all, D) at the systems' global rows, into ``Sm``
    (local rows) and ``Smg`` (global rows), then the measured quad positions/velocities."""
    S, code, rows, t, keys, bias, sig, k, buf, Sm, Smg, P, Xm, Vm = args
    n = K.n_quads(P[0])
    D = S.shape[1]
    noisy = False
    for gi in range(sig.shape[0]):
        if sig[gi, 0] > 0:
            noisy = True
    m = np.empty(D)
    z = np.empty(12 + 12 * n)
    for b in range(lo, hi):
        if code[b] == 1:
            continue
        g = rows[b]
        s = S[b]
        ctr, bb = t[b], bias[g]
        if noisy:
            fill_normals(keys[g], ctr, SENSOR, z)
        else:
            z[:] = 0.0
        for j in range(D):
            m[j] = s[j]
        if sig[0, 1] > 0:
            _put(m, K.X0, K.add(K.v3(s, K.X0), _e3(sig, 0, z, 0, bb, 0)))
        if sig[1, 1] > 0:
            _put(m, K.V0, K.add(K.v3(s, K.V0), _e3(sig, 1, z, 3, bb, 3)))
        if sig[2, 1] > 0:
            K.put9(m, K.R0_, K.mm(K.m9(s, K.R0_), rodrigues9(_e3(sig, 2, z, 6, bb, 6))))
        if sig[3, 1] > 0:
            _put(m, K.OM0, K.add(K.v3(s, K.OM0), _e3(sig, 3, z, 9, bb, 9)))
        for i in range(n):
            o = K.PAYLOAD + K.QUAD * i
            j = 12 + 12 * i
            if sig[2, 1] > 0:
                K.put9(m, o + K.R_, K.mm(K.m9(s, o + K.R_),
                                        rodrigues9(_e3(sig, 2, z, j + 6, bb, j + 6))))
            if sig[3, 1] > 0:
                _put(m, o + K.OM, K.add(K.v3(s, o + K.OM), _e3(sig, 3, z, j + 9, bb, j + 9)))
            if sig[4, 1] > 0:
                _put(m, o + K.Q, K.mv(rodrigues9(_e3(sig, 4, z, j, bb, j)), K.v3(s, o + K.Q)))
            if sig[5, 1] > 0:
                q = K.v3(m, o + K.Q)
                w = K.add(K.v3(s, o + K.W), _e3(sig, 5, z, j + 3, bb, j + 3))
                _put(m, o + K.W, K.sub(w, K.scl(K.dot(w, q), q)))
        if k == 0:
            for j in range(D):
                Sm[b, j] = m[j]
        else:
            slot = ctr % (k + 1)
            if ctr == 0:
                for sl in range(k + 1):
                    for j in range(D):
                        buf[sl, g, j] = m[j]
            else:
                for j in range(D):
                    buf[slot, g, j] = m[j]
            src = (ctr - k) % (k + 1)
            for j in range(D):
                Sm[b, j] = buf[src, g, j]
        for j in range(D):
            Smg[g, j] = Sm[b, j]
        ok = True
        for j in range(D):
            if not np.isfinite(Sm[b, j]):
                ok = False
        if ok:
            K.quad_pos_vel_row(Sm[b], K.row(P, b), Xm[b], Vm[b])


@njit(**_JIT)
def wrench_rows(lo, hi, args):
    """Wind (mean + Dryden, stepped once per call at the systems' counters), drag and
    push of rows [lo, hi) into ``W`` (B, 6 + 6 n), plus the task's own wrench ``W0``
    (1 or B rows) and the wind into ``wind``. ``dry``: (on, Ad (3, 2, 2), G (3, 2, 2),
    C (3, 2)) packed; ``coef``: 1/2 rho C_d A per payload axis; ``crot``: rotor drag."""
    (S, P, keys, ctr, turb, Ad, G, C, x, wmean, heading, W0, push, coef, crot, W, wind) = args
    n = K.n_quads(P[0])
    X = np.empty((n, 3))
    V = np.empty((n, 3))
    xi = np.empty(5)
    for b in range(lo, hi):
        w0, w1, w2 = wmean[b, 0], wmean[b, 1], wmean[b, 2]
        if turb:
            fill_normals(keys[b], ctr[b], WIND, xi)
            xu = Ad[0, 0, 0] * x[b, 0] + G[0, 0, 0] * xi[0]
            x[b, 0] = xu
            gu = C[0, 0] * xu
            gvw = (0.0, 0.0)
            for a in range(1, 3):
                o = 1 + 2 * (a - 1)
                y0 = Ad[a, 0, 0] * x[b, o] + Ad[a, 0, 1] * x[b, o + 1]
                y1 = Ad[a, 1, 0] * x[b, o] + Ad[a, 1, 1] * x[b, o + 1]
                y0 += G[a, 0, 0] * xi[o] + G[a, 0, 1] * xi[o + 1]
                y1 += G[a, 1, 0] * xi[o] + G[a, 1, 1] * xi[o + 1]
                x[b, o], x[b, o + 1] = y0, y1
                ga = C[a, 0] * y0 + C[a, 1] * y1
                gvw = (ga, gvw[1]) if a == 1 else (gvw[0], ga)
            nm = math.sqrt(w0 * w0 + w1 * w1)
            if nm > 0:
                c, s = w0 / nm, w1 / nm
            else:
                c, s = math.cos(heading[b]), math.sin(heading[b])
            w0 += c * gu - s * gvw[0]
            w1 += s * gu + c * gvw[0]
            w2 += gvw[1]
        wind[b, 0], wind[b, 1], wind[b, 2] = w0, w1, w2
        wv = (w0, w1, w2)
        base = K.row(W0, b)
        pb = K.row(push, b)
        for j in range(W.shape[1]):
            W[b, j] = base[j]
        for j in range(3):
            W[b, j] += pb[j]
        s_ = S[b]
        if coef[0] > 0 or coef[1] > 0 or coef[2] > 0:
            R0 = K.m9(s_, K.R0_)
            vb = K.mtv(R0, K.sub(K.v3(s_, K.V0), wv))
            sp = math.sqrt(K.dot(vb, vb))
            Fb = (-coef[0] * sp * vb[0], -coef[1] * sp * vb[1], -coef[2] * sp * vb[2])
            F = K.mv(R0, Fb)
            for j in range(3):
                W[b, j] += F[j]
        if crot > 0:
            p = K.row(P, b)
            K.quad_pos_vel_row(s_, p, X, V)
            for i in range(n):
                Ri = K.m9(s_, K.PAYLOAD + K.QUAD * i + K.R_)
                vb = K.mtv(Ri, K.sub(K.v3(V[i], 0), wv))
                F = K.mv(Ri, (-crot * vb[0], -crot * vb[1], 0.0))
                o = K.EQUADS + K.EQUAD * i + K.EF
                for j in range(3):
                    W[b, o + j] += F[j]
