"""Compiled row kernels of the realism pipeline (``slung_env.realism``): one control
period of physics with the models at the physics rate (``physics_rows``, the first job of
``Task.step``'s pass: the kernel's block loop with the models as its hook, ``Models``) and
the sensor measurement with its delay line (``sense_rows``). Each is the compiled form of a
numpy reference in ``tests/realism_reference`` (``advance_reference``, with the wind/drag/
push wrench of ``wind_row`` and ``drag_wrench``; ``measure``), which the tests compare it
with; both draw the same counter-based normals (``disturbances.noise``). Row kernels
``fn(lo, hi, args)`` over rows [lo, hi), run with ``slung_env.batch.run_jobs``.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, types
from numba.extending import overload

from ..physics import kernel as K
from ..physics.lanes import ld, st, vsqrt, zero_like
from .disturbances.noise import PUSH, SENSOR, WIND, base_hash, fill_normals, uniform_from
from ..physics.jit import INNER, JIT, inner, inner_jit

#: Offset 0 of a row as an int64, like ``kernel``'s offsets (a literal 0 would compile the
#: helper it is handed to once more).
_Z = np.int64(0)


@inner
def rodrigues9(p):
    """exp(hat(p)) (9-tuple, row-major) of rotation vector p: ``I + a H + c H^2`` with
    ``a = sin(th) / th``, ``c = (1 - cos th) / th^2``; for th < 0.01 (sensor noise) by
    their Taylor series to t^3 in t = th^2 (the next terms are below 3e-22, under the
    last bit), with no sqrt or trigonometric call."""
    t = K.dot(p, p)
    if t < 1e-4:
        a = 1.0 - t / 6.0 * (1.0 - t / 20.0 * (1.0 - t / 42.0))
        c = 0.5 - t / 24.0 * (1.0 - t / 30.0 * (1.0 - t / 56.0))
    else:
        th = math.sqrt(t)
        a = math.sin(th) / th
        c = (1.0 - math.cos(th)) / t
    H = K.hat(p)
    H2 = K.mm(H, H)
    return (1.0 + a * H[0] + c * H2[0], a * H[1] + c * H2[1], a * H[2] + c * H2[2],
            a * H[3] + c * H2[3], 1.0 + a * H[4] + c * H2[4], a * H[5] + c * H2[5],
            a * H[6] + c * H2[6], a * H[7] + c * H2[7], 1.0 + a * H[8] + c * H2[8])


@njit(inline="always", **JIT)
def _e3(sig, g, z, j, bias, jb):
    """sigma_g * normals j..j+2 + bias jb..jb+2."""
    s = sig[g, 0]
    return (s * z[j] + bias[jb], s * z[j + 1] + bias[jb + 1], s * z[j + 2] + bias[jb + 2])


@njit(inline="always", **JIT)
def _put(m, o, v):
    m[o], m[o + 1], m[o + 2] = v[0], v[1], v[2]


@inner_jit
def sense_rows(lo, hi, args):
    """Measured states of rows [lo, hi) (``tests/realism_reference.measure``: groups 0..5 = position,
    velocity, attitude, rate, link, link_rate; ``sig[g] = (noise std, on)``), through the
    k-step delay line ``buf`` (k + 1, B_all, D) at the systems' global rows, into ``Sm``
    (local rows) and ``Smg`` (global rows; ``same``: they are one array, every row), then
    the measured quad positions/velocities."""
    S, code, rows, t, keys, bias, sig, k, buf, Sm, Smg, same, P, Xm, Vm = args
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
        ok = True
        for j in range(D):
            if not np.isfinite(Sm[b, j]):
                ok = False
        if not same:
            for j in range(D):
                Smg[g, j] = Sm[b, j]
        if ok:
            K.quad_pos_vel_row(Sm[b], K.row(P, b), Xm[b], Vm[b])


@njit(inline="always", **JIT)
def wind_row(b, key, ctr, turb, Ad, G, C, x, wmean, heading, wind, xi):
    """System b's wind (m/s, inertial) at physics step ``ctr``: its mean plus, with
    ``turb``, the Dryden gust (filter state ``x[b]`` stepped once, normals of (key, ctr,
    WIND)) turned into the mean wind's heading; written to ``wind[b]`` and returned.
    ``xi`` (5,) is scratch."""
    w0, w1, w2 = wmean[b, 0], wmean[b, 1], wmean[b, 2]
    if turb:
        fill_normals(key, ctr, WIND, xi)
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
    return (w0, w1, w2)


@inner
def drag_wrench(s_, p, wv, pf, W0, coef, crot, Wo, X, V, cab=K.ANY_LINKS):
    """The wrench ``Wo`` (6 + 6 n) of state ``s_`` with parameters ``p`` in wind ``wv``
    (3-tuple, m/s): the task's own ``W0``, the push force ``pf`` (3-tuple, N) and the
    quadratic drag (``coef``: 1/2 rho C_d A per payload body axis) on the payload, the
    linear rotor drag ``crot`` (body x, y) on each quad. Written over the lanes DSL: a row
    (``Wo`` (W,), numbers) or a block of ``LANES`` systems (``Wo`` (W, LANES), Lanes), the
    same bits. ``X``, ``V`` (n, 3[, LANES]) are scratch; ``cab`` the link model
    (``kernel.link_arg``)."""
    n = K.n_quads(p)
    for j in range(Wo.shape[0]):
        st(Wo, j, ld(W0, j))
    for j in range(3):
        st(Wo, j, ld(Wo, j) + pf[j])
    if coef[0] > 0 or coef[1] > 0 or coef[2] > 0:
        R0 = K.m9(s_, K.R0_)
        vb = K.mtv(R0, K.sub(K.v3(s_, K.V0), wv))
        sp = vsqrt(K.dot(vb, vb))
        Fb = (-coef[0] * sp * vb[0], -coef[1] * sp * vb[1], -coef[2] * sp * vb[2])
        F = K.mv(R0, Fb)
        for j in range(3):
            st(Wo, j, ld(Wo, j) + F[j])
    if crot > 0:
        K.quad_pos_vel_row(s_, p, X, V, cab)
        for i in range(n):
            Ri = K.m9(s_, K.PAYLOAD + K.QUAD * i + K.R_)
            vb = K.mtv(Ri, K.sub(K.v3r(V, i), wv))
            F = K.mv(Ri, (-crot * vb[0], -crot * vb[1], zero_like(vb[0])))
            o = K.EQUADS + K.EQUAD * i + K.EF
            for j in range(3):
                st(Wo, o + j, ld(Wo, o + j) + F[j])


@njit(inline="always", **JIT)
def wind_at(b, s, w, xi):
    """System b's wind (``wind_row``) at physics step s of the period (``Wind``)."""
    return wind_row(b, w.keys[b], w.ctr0[b] + s, w.turb, w.Ad, w.G, w.C, w.x, w.wmean,
                    w.heading, w.wind, xi)


@inner
def push_row(key, t, p_hit, force, out, d):
    """The push of control step t into ``out`` (3,): with probability ``p_hit`` a force of
    magnitude ``force`` (N) in a uniformly random direction, else zero; ``d`` (3,) is
    scratch."""
    u = uniform_from(base_hash(key, t, PUSH), 0)
    fill_normals(key, t, PUSH + 100, d)
    nd = max(math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]), 1e-12)
    for j in range(3):
        out[j] = d[j] / nd * force if u < p_hit else 0.0


@njit(inline="always", **JIT)
def inputs_row(b, s_, cmd, Uo, inner, act, u):
    """System b's inputs ``Uo`` (n, 4) applied during one physics step (``actuators``): the
    command ``cmd`` (n, 7: thrust, moments or the body-rate command of an inner loop), its rate
    loop (``inner``: ``actions.ctbr``, with ``act.J`` the nominal inertias, moments clipped
    to ``act.Mmax`` and ``act.mcap`` on the true state ``s_``), the motor lag (``act.lag``)
    and the thrust coefficient ``act.kc`` (``Actuators``). Flags and empty stand-ins, not
    None: the function is inlined, and numba drops None branches only in calls. ``u`` (4,)
    is scratch."""
    J, gain, Mmax, mcap, lag, Uact, alpha, kc = act
    n = Uo.shape[0]
    for i in range(n):
        c = cmd[i]
        for k in range(4):
            u[k] = c[k]
        if inner:
            Om = K.v3(s_, K.PAYLOAD + K.QUAD * i + K.OM)
            Ji = K.m9(J[i], _Z)
            e = (gain[0] * (c[4] - Om[0]), gain[1] * (c[5] - Om[1]), gain[2] * (c[6] - Om[2]))
            M = K.add(K.mv(Ji, e), K.cross(Om, K.mv(Ji, Om)))
            lim = Mmax[K.ri(Mmax, b)]
            for k in range(3):
                lk = lim[i, k]
                if mcap.shape[0] > 0:
                    lk = min(lk, mcap[b, i, k])
                u[1 + k] = min(max(M[k], -lk), lk)
        if lag:
            for k in range(4):
                Uact[b, i, k] += alpha[b, i, 0] * (u[k] - Uact[b, i, k])
                u[k] = Uact[b, i, k]
        if kc.shape[0] > 0:
            for k in range(4):
                Uo[i, k] = u[k] * kc[b, i]
        else:
            for k in range(4):
                Uo[i, k] = u[k]


@njit(inline="always", **JIT)
def command_row(b, t, src, cmd, c):
    """System b's command for control step t into ``c`` (n, 7): the action map's
    ``src[b]`` (n, 4) and, with an inner loop (``cmd.inner``), its body rates
    ``cmd.rate[b]`` (n, 3), through the action latency of ``cmd.dk`` steps
    (``actuators.CommandDelay``: ring ``cmd.dbuf`` (dk + 1, B, n, 7), written at slot t, read
    at slot t - dk) (``Command``)."""
    inner, rate, dk, dbuf = cmd
    n = src.shape[1]
    for i in range(n):
        for k in range(4):
            c[i, k] = src[b, i, k]
        for k in range(3):
            c[i, 4 + k] = rate[b, i, k] if inner else 0.0
    if dk > 0:
        w = dbuf.shape[3]
        slot, back = t % (dk + 1), (t - dk) % (dk + 1)
        for i in range(n):
            for k in range(w):
                dbuf[slot, b, i, k] = c[i, k]
            for k in range(w):
                c[i, k] = dbuf[back, b, i, k]


#: The realism job's arguments (``Realism.physics_job``), grouped by concern and read by name.
#: The systems and the period: states ``S`` (B, D), parameters ``P``, attached flags ``A``,
#: inputs ``U`` (B, n, 4: the action map's on entry, the last physics step's after), the
#: wrench ``E`` the physics reads (the job's ``Wc`` where one is computed, else the task's),
#: the physics step ``dt`` and ``substeps`` per period, ``per`` (models re-evaluated every
#: physics step), the control step ``t`` (B,) and ``cab``, the link model
#: (``kernel.link_arg``).
Period = namedtuple("Period", "S P A U E dt substeps per t cab")
#: The command: ``inner`` (a body-rate inner loop, ``actions.ctbr``), its rate commands
#: ``rate`` (B, n, 3), the action latency ``dk`` steps and its ring ``dbuf``.
Command = namedtuple("Command", "inner rate dk dbuf")
#: The actuators (``inputs_row``): nominal inertias ``J`` (n, 9) and ``gain`` (3,) of the
#: rate loop, moment limits ``Mmax`` (1|B, n, 3) and caps ``mcap`` (B, n, 3, or 0 rows),
#: the motor lag (``lag`` on, state ``Uact`` (B, n, 4), ``alpha`` (B, n, 1)) and the thrust
#: coefficient ``kc`` (B, n, or 0 rows).
Actuators = namedtuple("Actuators", "J gain Mmax mcap lag Uact alpha kc")
#: The wind (``wind_row``): per-system ``keys`` and noise counters ``ctr0``, the Dryden
#: filter (``turb`` on, ``Ad``, ``G``, ``C``, state ``x``), the mean wind ``wmean`` and its
#: ``heading``, and ``wind`` (B, 3), written with the wind.
Wind = namedtuple("Wind", "keys ctr0 turb Ad G C x wmean heading wind")
#: The loads (``drag_wrench``, ``push_row``): the task's own wrench ``W0`` (1|B, W), a
#: push's probability per control step ``p_hit`` and force ``push_force`` (N), the payload
#: drag ``coef`` (1/2 rho C_d A per axis) and the rotor drag ``crot``.
Loads = namedtuple("Loads", "W0 p_hit push_force coef crot")


#: The realism models as a hook of ``kernel.step_range`` (this module's overloads of its
#: ``hook_*`` functions): the control steps ``t`` (B,), the action map's inputs ``src``
#: (B, n, 4; read at a block's start, before its rows hold the applied inputs), the
#: ``Command``, ``Actuators``, ``Wind`` and ``Loads``, the wrench ``Wc`` the models compute
#: (None: none, the physics reads the task's), and scratch: the block's commands ``c``
#: (LANES, n, 7), pushes ``pushes`` and winds ``wl`` (3, LANES), the gathered ``W0`` block
#: ``w0b``, ``Xb``, ``Vb`` (n, 3, LANES), ``Xs``, ``Vs`` (n, 3), ``xi`` (5,), ``us`` (4,),
#: ``d3`` (3,), and the link model ``cab`` (``Period.cab``). The overloads are ``jit.BORROW`` functions: they only read and write the
#: hook's arrays, so a call takes no reference of each (``slung_env.physics.jit``).
Models = namedtuple("Models",
                    "t src cmd act wind loads Wc c pushes wl w0b Xb Vb Xs Vs xi us d3 cab")


def _models(hk):
    """None where numba type ``hk`` is not a ``Models`` hook (the overload does not apply);
    else whether it computes the wrench (``Wc`` not None), a constant of the compiled
    version."""
    if not (isinstance(hk, types.BaseNamedTuple) and hk.instance_class is Models):
        return None
    return not isinstance(hk.types[Models._fields.index("Wc")], types.NoneType)


@overload(K.hook_begin, jit_options=INNER)
def _begin(hk, b0, cnt):
    """Each system's command (``command_row``) and push (``push_row``; the padding lanes
    copy the last system's), both held over the period."""
    if _models(hk) is None:
        return None

    def impl(hk, b0, cnt):
        for b in range(b0, b0 + cnt):
            command_row(b, hk.t[b], hk.src, hk.cmd, hk.c[b - b0])
        loads, pushes = hk.loads, hk.pushes
        if loads.p_hit > 0:
            for ln in range(K.LANES):
                if ln < cnt:
                    push_row(hk.wind.keys[b0 + ln], hk.t[b0 + ln], loads.p_hit,
                             loads.push_force, pushes[:, ln], hk.d3)
                else:
                    for j in range(3):
                        pushes[j, ln] = pushes[j, cnt - 1]
    return impl


@overload(K.hook_gather, jit_options=INNER)
def _gather(hk, U, E, ub, eb, b0, cnt, first):
    """The task's own wrench ``W0`` where the models add theirs to it (``hook_block``),
    else the wrench E; the inputs are the models' (``hook_block``)."""
    wrench = _models(hk)
    if wrench is None:
        return None

    def impl(hk, U, E, ub, eb, b0, cnt, first):
        if wrench:
            K.gather(hk.loads.W0, hk.w0b, b0, cnt, first)
        else:
            K.gather(E, eb, b0, cnt, first)
    return impl


@overload(K.hook_block, jit_options=INNER)
def _block(hk, c, sb, ub, pb, eb, b0, cnt):
    """Physics step c's inputs of each system (``inputs_row``) and, with the wrench, its
    wind (``wind_row``) and the block's wind/drag/push wrench (``drag_wrench`` over the
    lanes) from its current state; the padding lanes copy the last system's."""
    wrench = _models(hk)
    if wrench is None:
        return None

    def impl(hk, c, sb, ub, pb, eb, b0, cnt):
        n, wl = ub.shape[0], hk.wl
        for ln in range(K.LANES):
            if ln >= cnt:                       # padding: a copy of the last system
                for i in range(n):
                    for k in range(4):
                        ub[i, k, ln] = ub[i, k, cnt - 1]
                for j in range(3):
                    wl[j, ln] = wl[j, cnt - 1]
                continue
            b = b0 + ln
            inputs_row(b, sb[:, ln], hk.c[ln], ub[:, :, ln], hk.cmd.inner, hk.act, hk.us)
            if wrench:
                w = wind_at(b, c, hk.wind, hk.xi)
                wl[0, ln], wl[1, ln], wl[2, ln] = w[0], w[1], w[2]
        if wrench:
            loads = hk.loads
            drag_wrench(sb, pb, K.v3(wl, _Z), K.v3(hk.pushes, _Z), hk.w0b, loads.coef,
                        loads.crot, eb, hk.Xb, hk.Vb, hk.cab)
    return impl


@overload(K.hook_end, jit_options=INNER)
def _end(hk, U, ub, eb, b0, cnt):
    """The last physics step's inputs (and wrench) back to the systems' rows."""
    wrench = _models(hk)
    if wrench is None:
        return None

    def impl(hk, U, ub, eb, b0, cnt):
        for ln in range(cnt):
            b = b0 + ln
            for i in range(U.shape[1]):
                for k in range(4):
                    U[b, i, k] = ub[i, k, ln]
            if wrench:
                for j in range(eb.shape[0]):
                    hk.Wc[b, j] = eb[j, ln]
    return impl


@overload(K.hook_row, jit_options=INNER)
def _row(hk, b, ln, c, s, Ub, p, e):
    """``hook_block`` of one row: its inputs into ``Ub`` and, with the wrench, its wrench
    into ``e`` (its row of ``Wc``)."""
    wrench = _models(hk)
    if wrench is None:
        return None

    def impl(hk, b, ln, c, s, Ub, p, e):
        inputs_row(b, s, hk.c[ln], Ub, hk.cmd.inner, hk.act, hk.us)
        if wrench:
            loads, pushes = hk.loads, hk.pushes
            wv = wind_at(b, c, hk.wind, hk.xi)
            drag_wrench(s, p, wv, (pushes[0, ln], pushes[1, ln], pushes[2, ln]),
                        loads.W0[K.ri(loads.W0, b)], loads.coef, loads.crot, e, hk.Xs, hk.Vs,
                        hk.cab)
    return impl


@njit(inline="always", **JIT)
def _hook_of(per, cmd, act, wind, loads, Wc):
    """The ``Models`` hook of a physics job's arguments, with its block scratch, and its
    ``(calls, steps)``: ``per.per`` False (nothing changes within the period) runs the
    inputs once, then every substep."""
    n = K.n_quads(per.P[0])
    hk = Models(per.t, per.U, cmd, act, wind, loads, Wc, np.empty((K.LANES, n, 7)),
                np.zeros((3, K.LANES)), np.empty((3, K.LANES)), K.new_block(loads.W0),
                np.empty((n, 3, K.LANES)), np.empty((n, 3, K.LANES)), np.empty((n, 3)),
                np.empty((n, 3)), np.empty(5), np.empty(4), np.empty(3), per.cab)
    return hk, (per.substeps if per.per else 1), (1 if per.per else per.substeps)


@inner_jit
def physics_rows(lo, hi, args):
    """One control period of rows [lo, hi) with the realism models at the physics rate,
    then the measurement (a row job: the first job of ``Task.step``'s pass): ``args =
    (Period, Command, Actuators, Wind, Loads, Wc, (code, T, X, V))``, ``Wc`` None or (B, W)
    (written with the wind/drag/push wrench; then ``Period.E`` is ``Wc``). The kernel's
    block loop (``kernel.step_range``) with the models as its hook (``Models``): per block
    of ``LANES`` systems each system's command and push, then per physics step its inputs
    (``inputs_row``) and wind/drag/push wrench from its current state, and one RK4 step of
    the block. ``per.per`` False (nothing changes within the period): the inputs once, then
    every substep. Afterwards ``per.U`` and ``Wc`` hold the last physics step's inputs
    and wrench, and ``M = (code, T, X, V)`` the measurement."""
    per, cmd, act, wind, loads, Wc, M = args
    hk, calls, steps = _hook_of(per, cmd, act, wind, loads, Wc)
    S, U, P, E, A = per.S, per.U, per.P, per.E, per.A
    K.step_range(S, U, P, per.dt, calls, steps, E, A, lo, hi, M, hk, per.cab,
                 K.block_scratch(S, U, P, E, A))


@inner_jit
def physics_rows_only(lo, hi, args):
    """``physics_rows`` of a batch of at most ``kernel.ROW_TAIL`` systems
    (``kernel.rows_only``): ``kernel.step_rows`` (the same bits as ``kernel.step_range``'s
    blocks), without compiling the SIMD block path."""
    per, cmd, act, wind, loads, Wc, M = args
    hk, calls, steps = _hook_of(per, cmd, act, wind, loads, Wc)
    K.step_rows(per.S, per.U, per.P, per.dt, calls, steps, per.E, per.A, lo, hi, M, hk,
                per.cab, K.row_scratch(per.S, per.P))
