"""``hover``: hold the payload level and still at a target, from a perturbed hover.

The first task over the ``Task`` template (``slung_env.tasks.base``) and the parent of the
hover family: a task that only moves the target (or adds terms) subclasses it. Its
behaviour is the original hover env's, bit for bit (same seeds, same trajectories, same
returns). Target: ``config.target`` for every system (``task.target`` holds it per system,
and the observations, reward and termination read it from there).

Frames: the inertial frame has e3 DOWN; the target frame has the inertial axes and its
origin at ``config.target``. "Payload frame" is the payload body frame (``R0``).

Actions (per quad, ``Box(-1, 1, (4,))`` in "normalized" mode)
    ====== ============================================================================
    a[0]   thrust: -1 -> 0 N, 0 -> this quad's hover share ``hover_thrusts``, +1 -> the
           capability ``thrust_limit``; piecewise linear in between.
    a[1:4] body moments M = a[1:4] * ``moment_limits`` (N m, quad body frame).
    ====== ============================================================================
    Out-of-range actions are CLIPPED to the box (the Gymnasium convention); non-finite
    actions raise ``ValueError``. In "physical" mode an action is ``(f, M1, M2, M3)`` in N
    and N m, clipped to ``[0, thrust_limit]`` and ``[-moment_limits, moment_limits]``.

Observation of quad i (float32, ``obs_dim = 43 + 6 (n - 1)``)
    ========= ===================================================== =================
    index     quantity                                               frame / scale
    ========= ===================================================== =================
    0:3       payload position error ``x0 - target``                 target, / 1 m
    3:6       payload velocity ``v0``                                target, / 1 m/s
    6:15      payload attitude ``R0`` (row-major)                    target
    15:18     payload body rate ``Omega0``                           payload, / 1 rad/s
    18:21     own link direction ``R0^T q_i``                        payload
    21:24     own link rate ``R0^T omega_i``                         payload, / 1 rad/s
    24:33     own attitude ``R0^T R_i`` (row-major)                  payload
    33:36     own body rate ``Omega_i``                              quad body, / 5 rad/s
    36:39     own attachment point ``rho_i`` (its role)              payload, / 1 m
    39:43     own last action (normalized)                           -
    43+6k:    for the k-th other quad j = (i + 1 + k) mod n:         payload,
      +3        relative position ``R0^T (x_j - x_i)``               / 1 m
      +6        relative velocity ``R0^T (v_j - v_i)``               / 1 m/s
    ========= ===================================================== =================
    Only the payload's own attitude carries the world yaw (the target fixes the yaw it
    must hold); every per-quad quantity is in the payload frame.

    With ``neighbors=K`` (off by default; ``obs_dim = 43 + 5 + 7 K`` for every n) the
    ``43+6k`` block gives way to the team block and K neighbour slots
    (``slung_env.fields`` ``TEAM_FIELDS``, ``NEIGHBOR_FIELDS``):

    ========= ===================================================== =================
    index     quantity                                               frame / scale
    ========= ===================================================== =================
    43        payload mass (the config's, nominal)                   / 1 kg
    44:47     payload box ``dims`` (the config's)                    payload, / 1 m
    47        team size: the quads attached to the payload           / 1
    48+7k:    slot k: the k-th nearest other attached quad j         payload,
      +3        relative position ``R0^T (x_j - x_i)``               / 1 m
      +6        relative velocity ``R0^T (v_j - v_i)``               / 1 m/s
      +7        present: 1.0; an empty slot (fewer than K others)    -
                is all zeros
    ========= ===================================================== =================
    Nearest by distance ``|x_j - x_i|``, ties by index. A released quad (``engine_out``,
    ``release``) leaves the others' slots and the team size. With
    ``position_integral=True`` (off by default, any task) three more numbers follow, in
    the observation and in the global state: the clipped integral of the observed
    position error (m s; ``slung_env.tasks.base``, "position integral").

Global state (``state()``, float32, ``global_state_dim = 18 + 22 n``)
    ``x0 - target, v0, R0, Omega0`` (as above), then per quad ``q_i, omega_i, R_i, Omega_i``
    (inertial / quad body) and its last action.

Reward (one team reward, in (0, 1], 1 only at exact hover at the target with the quads
at the target heading; 0 on the step a state turns non-finite)
    ``r = (exp(-c) + p) / (1 + w_precision + w_precision_tilt)``. ``c`` is the sum of the
    weighted cost terms
    (each >= 0) and ``p`` the precision bonus (position and payload tilt inside the
    success bands); all are in ``info["reward_terms"]`` under the names ``REWARD_TERMS``
    (``RewardConfig``, defaults in brackets):

    ============ ========================================================= ==============
    term         cost                                                      weight
    ============ ========================================================= ==============
    position     ``|x0 - target|^2`` (m^2)                                  w_position 8
    attitude     ``(3 - tr R0) / 2`` (payload level, target yaw)           w_attitude 5
    velocity     ``|v0|^2``                                                w_velocity 0.5
    payload_rate ``|Omega0|^2``                                            w_payload_rate 0.1
    link_tilt    mean ``1 - q_i . e3``                                     w_link_tilt 1
    link_rate    mean ``|omega_i|^2``                                      w_link_rate 0.05
    quad_tilt    mean ``1 - e3 . R_i e3``                                  w_quad_tilt 0.5
    quad_rate    mean ``|Omega_i|^2``                                      w_quad_rate 0.1
    thrust       mean ``((f_i - f_hover_i) / f_hover_i)^2``                w_thrust 0.05
    moment       mean ``|M_i / moment_limits|^2``                          w_moment 0.02
    heading      mean ``1 - (R_i[0,0] + R_i[1,1]) / 2`` (target frame;     w_heading 5
                 ``1 - cos yaw_i`` for a level quad)
    precision    the bonus ``p`` (not a cost): ``w_precision exp(-|x0 -      w_precision 0.5,
                 target|^2 / precision_sigma^2) + w_precision_tilt exp(-(1   w_precision_tilt
                 - e3 . R0 e3) / (1 - cos precision_tilt_deg))``, widths    0 (off)
                 0.1 m and 5 deg
    ============ ========================================================= ==============
    "mean" is over the quads. The heading term holds every quad's yaw at the target's
    (quad yaw is otherwise unobservable in the payload's motion and drifts freely); the
    bonus makes the last centimetres and degrees inside the success bands (0.1 m, 5 deg) pay:
    the quadratic costs are flat there.

Termination (all quads together), checked after every step, first reason reported
    ``non_finite`` (state blew up: the step's observation is the last finite one),
    ``position_error`` (|x0 - target| > max_position_error), ``payload_tilt``,
    ``quad_tilt`` (angle of R e3 from e3 above its bound), ``quad_collision`` (two quads
    closer than ``collision_distance``), ``quad_payload_contact`` (an attached quad's
    sphere of ``quad_radius`` reaches the payload's box of ``dims``: a contact neither link
    model resolves), ``link_slack`` (rigid links: a tension below ``min_tension``, if
    ``terminate_on_slack``; a cable's slack is a state and ends nothing). The time limit is
    ``truncated`` (reason ``time_limit``).

Start (``reset``; seeded per system, ranges ``ResetConfig``)
    The hover at the target with uniform draws on it (``sample_perturbed``): the payload's
    offset, velocity, tilt and rate, and per quad its link's tilt and rate and its own tilt
    and body rate. Where two quads would start closer than ``start_clearance`` (crowded
    layouts: at the paper's, under 1 % of the starts at n = 4 and most from n = 7), every
    draw that moves quads relative to one another is scaled down together
    (``HoverTask._keep_quads_apart``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import types
from numba.extending import overload

from .. import fields as F
from ..physics import kernel as K
from ..physics.jit import INNER, inner, inner_jit
from .base import NON_FINITE, OK, Task

#: Termination codes of the hover family, in priority order (0: running).
REASONS = ("", "non_finite", "position_error", "payload_tilt", "quad_tilt", "quad_collision",
           "quad_payload_contact", "link_slack")
POSITION, PAYLOAD_TILT, QUAD_TILT, COLLISION, CONTACT, SLACK = range(2, 8)
#: The reward's cost terms, in the order of ``RewardConfig``'s weights.
REWARD_TERMS = ("position", "attitude", "velocity", "payload_rate", "link_tilt", "link_rate",
                "quad_tilt", "quad_rate", "thrust", "moment", "heading", "precision")
#: Observation scales (documented in the table above).
POS_SCALE, VEL_SCALE, RATE0_SCALE, QUAD_RATE_SCALE = 1.0, 1.0, 1.0, 5.0

# offsets from the one table (slung_env.fields), as int64 numbers: a Python int handed to a
# compiled helper is typed as a literal and compiles it once per value (``kernel``'s offsets)
_i = np.int64
_O = {k: _i(v[0]) for k, v in F.OBS_FIELDS.items()}
O_POS, O_VEL, O_ATT, O_RATE = _O["position_error"], _O["velocity"], _O["attitude"], _O["body_rate"]
O_LINK, O_LRATE, O_QATT, O_QRATE = _O["link"], _O["link_rate"], _O["quad_attitude"], _O["quad_rate"]
O_RHO, O_ACT, O_OTHERS, O_OTHER = _O["rho"], _O["last_action"], _i(F.OBS_OWN_DIM), _i(F.OTHER_DIM)
O_RELP, O_RELV = (_i(F.OTHER_FIELDS[k][0]) for k in ("relative_position", "relative_velocity"))
O_MASS, O_DIMS, O_TEAM = (_i(F.OBS_OWN_DIM + F.TEAM_FIELDS[k][0])
                          for k in ("payload_mass", "payload_dims", "team_size"))
O_SLOTS, O_SLOT = _i(F.OBS_OWN_DIM + F.TEAM_DIM), _i(F.NEIGHBOR_DIM)
N_RELP, N_RELV, N_PRESENT = (_i(F.NEIGHBOR_FIELDS[k][0])
                             for k in ("relative_position", "relative_velocity", "present"))
_G = {k: _i(v[0]) for k, v in F.GLOBAL_PAYLOAD_FIELDS.items()}
G_POS, G_VEL, G_ATT, G_RATE = _G["position_error"], _G["velocity"], _G["attitude"], _G["body_rate"]
_GQ = {k: _i(v[0]) for k, v in F.GLOBAL_QUAD_FIELDS.items()}
G_QUADS, G_QUAD = _i(F.GLOBAL_PAYLOAD_DIM), _i(F.GLOBAL_QUAD_DIM)
#: Offset 0 of a row (``K.v3(x[j], _Z)``), an int64 like the others.
_Z = _i(0)
G_LINK, G_LRATE, G_QATT, G_QRATE, G_ACT = (_GQ[k] for k in ("link", "link_rate", "attitude",
                                                             "rate", "last_action"))


# ----------------------------------------------------------------------------- kernels
@inner
def _put3(out, o, v, s):
    out[o], out[o + 1], out[o + 2] = v[0] * s, v[1] * s, v[2] * s


@inner
def observe_rows(lo, hi, args):
    """Per-quad observations and the global state of rows [lo, hi) (not NON_FINITE ones):
    the own part, then ``ring`` other quads in ring order (n - 1; 0 with ``neighbors``,
    whose block ``neighbor_rows`` writes)."""
    S, An, P, TGT, code, O, G, X, V, ring = args
    n = K.n_quads(P[0])
    for b in range(lo, hi):
        if code[b] == NON_FINITE:
            continue
        s, p, gst, x, v = S[b], P[K.ri(P, b)], G[b], X[b], V[b]
        ex = K.sub(K.v3(s, K.X0), K.v3(TGT[b], _Z))
        v0 = K.v3(s, K.V0)
        R0 = K.m9(s, K.R0_)
        Om0 = K.v3(s, K.OM0)
        _put3(gst, G_POS, ex, 1.0 / POS_SCALE)
        _put3(gst, G_VEL, v0, 1.0 / VEL_SCALE)
        K.put9(gst, G_ATT, R0)
        _put3(gst, G_RATE, Om0, 1.0 / RATE0_SCALE)
        for i in range(n):
            o = K.PAYLOAD + K.QUAD * i
            g = G_QUADS + G_QUAD * i
            qi, wi = K.link_row(s, p, i)
            _put3(gst, g + G_LINK, qi, 1.0)
            _put3(gst, g + G_LRATE, wi, 1.0 / RATE0_SCALE)
            K.put9(gst, g + G_QATT, K.m9(s, o + K.R_))
            _put3(gst, g + G_QRATE, K.v3(s, o + K.OM), 1.0 / QUAD_RATE_SCALE)
            for k in range(4):
                gst[g + G_ACT + k] = An[b, i, k]
        for i in range(n):
            ob = O[b, i]
            o = K.PAYLOAD + K.QUAD * i
            _put3(ob, O_POS, ex, 1.0 / POS_SCALE)
            _put3(ob, O_VEL, v0, 1.0 / VEL_SCALE)
            K.put9(ob, O_ATT, R0)
            _put3(ob, O_RATE, Om0, 1.0 / RATE0_SCALE)
            qi, wi = K.link_row(s, p, i)
            _put3(ob, O_LINK, K.mtv(R0, qi), 1.0)
            _put3(ob, O_LRATE, K.mtv(R0, wi), 1.0 / RATE0_SCALE)
            K.put9(ob, O_QATT, K.mtm(R0, K.m9(s, o + K.R_)))
            _put3(ob, O_QRATE, K.v3(s, o + K.OM), 1.0 / QUAD_RATE_SCALE)
            _put3(ob, O_RHO, K.v3(p, K.PQUADS + K.PQUAD * i + K.PRHO), 1.0 / POS_SCALE)
            for k in range(4):
                ob[O_ACT + k] = An[b, i, k]
            xi = K.v3(x[i], _Z)
            vi = K.v3(v[i], _Z)
            for k in range(ring):
                j = (i + 1 + k) % n
                oo = O_OTHERS + O_OTHER * k
                _put3(ob, oo + O_RELP, K.mtv(R0, K.sub(K.v3(x[j], _Z), xi)), 1.0 / POS_SCALE)
                _put3(ob, oo + O_RELV, K.mtv(R0, K.sub(K.v3(v[j], _Z), vi)), 1.0 / VEL_SCALE)


@inner_jit
def neighbor_rows(lo, hi, args):
    """The team block and the K neighbour slots of every quad's observation (rows [lo, hi),
    not NON_FINITE ones; module docstring, ``neighbors``): ``team`` = (payload mass, its
    3 dims), ``A`` the attached flags (None: all attached). The k-th slot holds the k-th
    nearest other attached quad, by (distance, index): each pass takes the least pair
    above the previous slot's, so nothing is allocated or sorted."""
    S, code, O, X, V, A, team, K_ = args
    n = X.shape[1]
    for b in range(lo, hi):
        if code[b] == NON_FINITE:
            continue
        att = K.row(A, b)
        R0 = K.m9(S[b], K.R0_)
        x, v = X[b], V[b]
        size = 0
        for j in range(n):
            if K.is_attached(att, j):
                size += 1
        for i in range(n):
            ob = O[b, i]
            ob[O_MASS] = team[0]
            for k in range(3):
                ob[O_DIMS + k] = team[1 + k]
            ob[O_TEAM] = size
            xi, vi = K.v3(x[i], _Z), K.v3(v[i], _Z)
            d_prev, j_prev = -1.0, -1
            for slot in range(K_):
                best, jb = math.inf, -1
                for j in range(n):
                    if j == i or not K.is_attached(att, j):
                        continue
                    dx = K.sub(K.v3(x[j], _Z), xi)
                    d = K.dot(dx, dx)
                    after = d > d_prev or (d == d_prev and j > j_prev)
                    if after and (d < best or (d == best and j < jb)):
                        best, jb = d, j
                oo = O_SLOTS + O_SLOT * slot
                if jb < 0:
                    for k in range(O_SLOT):
                        ob[oo + k] = 0.0
                    continue
                d_prev, j_prev = best, jb
                _put3(ob, oo + N_RELP, K.mtv(R0, K.sub(K.v3(x[jb], _Z), xi)), 1.0 / POS_SCALE)
                _put3(ob, oo + N_RELV, K.mtv(R0, K.sub(K.v3(v[jb], _Z), vi)), 1.0 / VEL_SCALE)
                ob[oo + N_PRESENT] = 1.0


@inner
def reward_rows(lo, hi, args):
    """The team reward and its named terms of rows [lo, hi) (``team_reward``; reward 0
    where NON_FINITE, terms kept)."""
    S, P, U, TGT, w, FH, MMAX, code, R, C = args
    n = U.shape[1]
    for b in range(lo, hi):
        if code[b] == NON_FINITE:
            R[b] = 0.0
            continue
        s, c = S[b], C[b]
        ex = K.sub(K.v3(s, K.X0), K.v3(TGT[b], _Z))
        c[0] = w[0] * K.dot(ex, ex)
        c[1] = w[1] * 0.5 * (3.0 - s[K.R0_] - s[K.R0_ + 4] - s[K.R0_ + 8])
        c[2] = w[2] * K.dot(K.v3(s, K.V0), K.v3(s, K.V0))
        c[3] = w[3] * K.dot(K.v3(s, K.OM0), K.v3(s, K.OM0))
        quad_terms(s, P[K.ri(P, b)], U[b], w, FH[K.ri(FH, b)], MMAX[K.ri(MMAX, b)], c, n,
                   1.0, 0.0)
        R[b] = team_reward(c, w, ex, s[K.R0_ + 8])


#: Indices (in ``REWARD_TERMS`` and in ``RewardConfig.weights()``) of the heading cost,
#: the precision bonus and (weights only) the bonus widths in position and tilt.
HEADING, PRECISION = 10, 11
PRECISION_TILT, SIGMA, SIGMA_TILT = 12, 13, 14         # weights only


@inner
def quad_terms(s, p, Ub, w, fhb, mmb, c, n, cy, sy):
    """The per-quad cost terms ``c[4:11]`` (link tilt and rate, quad tilt and rate, thrust
    and moment effort, heading), each averaged over the n quads. The heading cost of quad
    i is ``1 - h_i``, ``h_i = (tr_2 (Rz(psi)^T R_i)) / 2`` the mean of the first two diagonal
    entries of its attitude relative to the yaw ``psi`` of the target (``cy, sy`` = cos psi,
    sin psi; hover: psi = 0): ``1 - cos(yaw_i - psi)`` for a level quad, 0 at the target
    heading, 2 (at most) facing the opposite way. The link terms read ``kernel.link_row``
    (``p`` the system's parameter row), so cables pay for their direction and swing too."""
    for k in range(4, 11):
        c[k] = 0.0
    for i in range(n):
        o = K.PAYLOAD + K.QUAD * i
        qi, wi = K.link_row(s, p, i)
        Om = K.v3(s, o + K.OM)
        fh = fhb[i]
        de = (Ub[i, 0] - fh) / fh
        mn = 0.0
        for k in range(3):
            mn += (Ub[i, 1 + k] / mmb[i, k]) ** 2
        r = o + K.R_
        h = 0.5 * (cy * (s[r] + s[r + 4]) + sy * (s[r + 3] - s[r + 1]))
        c[4] += w[4] * (1.0 - qi[2]) / n
        c[5] += w[5] * K.dot(wi, wi) / n
        c[6] += w[6] * (1.0 - s[r + 8]) / n
        c[7] += w[7] * K.dot(Om, Om) / n
        c[8] += w[8] * de * de / n
        c[9] += w[9] * mn / n
        c[HEADING] += w[HEADING] * (1.0 - h) / n


@inner
def team_reward(c, w, ex, r22):
    """``r = (exp(-cost) + bonus) / (1 + w_precision + w_precision_tilt)`` in (0, 1]:
    ``cost`` the sum of the cost terms ``c[:PRECISION]``; ``bonus = w_precision
    exp(-|ex|^2 / precision_sigma^2) + w_precision_tilt exp(-(1 - r22) / (1 - cos
    precision_tilt_deg))`` (stored as ``c[PRECISION]``), ``ex`` the payload position error
    (m), ``r22 = e3 . R0 e3`` the cosine of the payload's tilt: each part is 1/e of its peak
    at the edge of its success band, and each pays on its own (a product would hide the
    tilt's gradient while the position is off)."""
    cost = 0.0
    for k in range(PRECISION):
        cost += c[k]
    sig = w[SIGMA]
    c[PRECISION] = w[PRECISION] * math.exp(-K.dot(ex, ex) / (sig * sig))
    if w[PRECISION_TILT] > 0.0:                 # off by default: no work on the hot path
        tilt = 1.0 - math.cos(math.radians(w[SIGMA_TILT]))
        c[PRECISION] += w[PRECISION_TILT] * math.exp(-(1.0 - r22) / tilt)
    return (math.exp(-cost) + c[PRECISION]) / (1.0 + w[PRECISION] + w[PRECISION_TILT])


def _healthy(H, b, i):
    """Whether quad i of system b counts for the tilt, collision and slack checks (H: None,
    every quad; else (B, n) health with 0 = failed)."""
    return H is None or H[b, i] > 0.0


@overload(_healthy, jit_options=INNER)
def _healthy_impl(H, b, i):
    if isinstance(H, types.NoneType):
        return lambda H, b, i: True
    return lambda H, b, i: H[b, i] > 0.0


@inner
def box_distance2(R0, r, half):
    """Squared distance (m^2) from the point at ``r`` (inertial, relative to the payload's
    centre) to the payload's box of half-sides ``half`` (payload frame); 0 inside."""
    y = K.mtv(R0, r)
    d2 = 0.0
    for k in range(3):
        e = abs(y[k]) - half[k]
        if e > 0.0:
            d2 += e * e
    return d2


@inner_jit
def terminate_rows(lo, hi, args):
    """Termination codes of rows [lo, hi), first reason in priority order. ``H``: None, or
    per-quad health (B, n): a failed quad (health 0) skips the tilt, collision and slack
    checks (``engine_out``), not the payload contact. ``lim`` is ``HoverTask._limits``."""
    S, TGT, lim, X, T, A, H, code = args
    n = X.shape[1]
    maxpos, cospt, cosqt, mind, slack, mint = lim[0], lim[1], lim[2], lim[3], lim[4], lim[5]
    rq, half = lim[6], (lim[7], lim[8], lim[9])
    for b in range(lo, hi):
        if code[b] != OK:
            continue
        s, x = S[b], X[b]
        att = K.row(A, b)
        ex = K.sub(K.v3(s, K.X0), K.v3(TGT[b], _Z))
        c = OK
        if K.dot(ex, ex) > maxpos * maxpos:
            c = POSITION
        elif s[K.R0_ + 8] < cospt:
            c = PAYLOAD_TILT
        for i in range(n):
            if c == OK and s[K.PAYLOAD + K.QUAD * i + K.R_ + 8] < cosqt:
                if _healthy(H, b, i):
                    c = QUAD_TILT
        if c == OK:
            d2 = mind * mind
            for i in range(n):
                for j in range(i + 1, n):
                    dx = (x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2])
                    if K.dot(dx, dx) < d2:
                        if (K.is_attached(att, i) and K.is_attached(att, j)
                                and _healthy(H, b, i) and _healthy(H, b, j)):
                            c = COLLISION
        if c == OK:
            R0 = K.m9(s, K.R0_)
            for i in range(n):
                if K.is_attached(att, i) and box_distance2(R0, K.sub(K.v3(x[i], _Z),
                                                                 K.v3(s, K.X0)), half) < rq * rq:
                    c = CONTACT
        if c == OK and slack > 0.0:
            for i in range(n):
                if T[b, i] < mint:
                    if K.is_attached(att, i) and _healthy(H, b, i):
                        c = SLACK
        code[b] = c


# ----------------------------------------------------------------------------- reset sampling
def _rodrigues(ang: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Rotations (E, 3, 3) by angles ``ang`` (rad) about the horizontal unit axes
    ``(cos phi, sin phi, 0)`` (a reset's tilts: angle ``max_deg d`` and azimuth ``2 pi d'``
    from uniform draws d, d'); elementwise, so one call over stacked rows gives each row
    exactly what a call of its own would."""
    Kx = np.zeros((ang.shape[0], 3, 3))       # hat of the unit axis (cos phi, sin phi, 0)
    c, s = np.cos(phi), np.sin(phi)
    Kx[:, 0, 2], Kx[:, 1, 2], Kx[:, 2, 0], Kx[:, 2, 1] = s, -c, -s, c
    return (np.eye(3) + np.sin(ang)[:, None, None] * Kx
            + (1.0 - np.cos(ang))[:, None, None] * (Kx @ Kx))


def draws_per_reset(n: int) -> int:
    """Uniform draws per system of one perturbed reset: payload 11, then 10 per quad."""
    return 11 + 10 * n


def perturbation_draws(rngs, n: int) -> np.ndarray:
    """The uniform draws of one perturbed reset, (E, ``draws_per_reset(n)``): one row per
    generator in ``rngs``, each advanced by that many doubles."""
    out = np.empty((len(rngs), draws_per_reset(n)))
    for row, rng in zip(out, rngs):
        rng.random(out=row)                    # the same doubles as rng.random(size)
    return out


def sample_perturbed(ranges, S: np.ndarray, rngs) -> np.ndarray:
    """Perturb the packed start states S (E, D) (hover configurations) in place with
    seeded uniform draws, one system per generator in ``rngs``; returns S.

    ``ranges`` is a ``ResetConfig``. Each system draws ``11 + 10 n`` doubles from its own
    generator, in a fixed order: payload offset (3), velocity (3), tilt angle and axis (2),
    rate (3); then per quad: link tilt angle and axis (2), link rate (3, made
    perpendicular to the link), quad tilt angle and axis (2), body rate (3). Tilts are
    about a uniformly random horizontal axis by an angle uniform in [0, max].
    """
    n = (S.shape[1] - F.PAYLOAD_DIM) // F.QUAD_DIM
    return perturbed_from(ranges, S, perturbation_draws(rngs, n))


def perturbed_from(ranges, S: np.ndarray, d: np.ndarray, relative_scale: float = 1.0) -> np.ndarray:
    """``sample_perturbed`` from its draws ``d`` (E, draws_per_reset(n)), in place on S;
    ``relative_scale`` (a number, or one per row) multiplies the ranges of the draws that
    move quads relative to one another: the payload's tilt and rate, each link's tilt and
    rate, each quad's tilt and body rate (``HoverTask._keep_quads_apart``). The payload
    offset and velocity, the whole team's motion, keep their ranges."""
    c = ranges
    E = S.shape[0]
    n = (S.shape[1] - F.PAYLOAD_DIM) // F.QUAD_DIM
    sc = np.broadcast_to(np.asarray(relative_scale, dtype=np.float64), (E,))
    u = lambda scale, k: scale * (2.0 * d[:, k:k + 3] - 1.0)  # noqa: E731  (U[-scale, scale])
    S[:, K.X0:K.X0 + 3] += u(c.payload_offset, 0)
    S[:, K.V0:K.V0 + 3] = u(c.payload_velocity, 3)
    # every tilt of the reset in one call: the payload's, then per quad its link's and its own
    j = 11 + 10 * np.arange(n)
    ang = np.concatenate([np.radians(c.payload_tilt_deg * sc) * d[:, 6],
                          (np.radians(c.link_tilt_deg * sc)[:, None] * d[:, j]).T.ravel(),
                          (np.radians(c.quad_tilt_deg * sc)[:, None] * d[:, j + 5]).T.ravel()])
    phi = 2.0 * math.pi * np.concatenate([d[:, 7], d[:, j + 1].T.ravel(), d[:, j + 6].T.ravel()])
    rot = _rodrigues(ang, phi)
    links, quads = rot[E:E + n * E].reshape(n, E, 3, 3), rot[E + n * E:].reshape(n, E, 3, 3)
    S[:, K.R0_:K.R0_ + 9] = rot[:E].reshape(E, 9)
    S[:, K.OM0:K.OM0 + 3] = u(c.payload_rate * sc[:, None], 8)
    for i in range(n):
        o, j = K.PAYLOAD + K.QUAD * i, 11 + 10 * i
        q = links[i][:, :, 2]
        w = u(c.link_rate * sc[:, None], j + 2)
        S[:, o + K.Q:o + K.Q + 3] = q
        S[:, o + K.W:o + K.W + 3] = w - np.sum(w * q, axis=1, keepdims=True) * q
        S[:, o + K.R_:o + K.R_ + 9] = quads[i].reshape(E, 9)
        S[:, o + K.OM:o + K.OM + 3] = u(c.quad_rate * sc[:, None], j + 7)
    return S


def about_hover(S: np.ndarray, hover) -> np.ndarray:
    """Move perturbations drawn about the vertical hover (``sample_perturbed``) to the hover
    equilibrium ``hover`` (a ``SlungState``, e.g. tilted links): per quad, the link
    direction and rate are rotated by ``Q_i``, the least rotation taking e3 to the hover's
    ``q_i`` (so ``q`` is tilted from ``q_i`` by the drawn angle, about a random axis normal
    to it, and ``omega`` stays normal to ``q``), and the attitude becomes ``R_i^hover R``
    (the drawn tilt, applied in the hover attitude's body frame: the thrust axis leaves
    ``R_i^hover e3`` by the drawn angle). In place on S (E, D); returns S."""
    for i in range(hover.n):
        o = K.PAYLOAD + K.QUAD * i
        Q = _least_rotation(hover.q[i])
        S[:, o + K.Q:o + K.Q + 3] = S[:, o + K.Q:o + K.Q + 3] @ Q.T
        S[:, o + K.W:o + K.W + 3] = S[:, o + K.W:o + K.W + 3] @ Q.T
        R = S[:, o + K.R_:o + K.R_ + 9].reshape(-1, 3, 3)
        S[:, o + K.R_:o + K.R_ + 9] = (hover.R[i] @ R).reshape(-1, 9)
    return S


def _least_rotation(v: np.ndarray) -> np.ndarray:
    """The least rotation taking e3 to the unit vector v (v_z > -1), by Rodrigues."""
    k = np.array([-v[1], v[0], 0.0])                 # e3 x v
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + Kx + (Kx @ Kx) / (1.0 + v[2])


@functools.lru_cache(maxsize=None)
def _pairs(n: int) -> tuple:
    """The index pairs i < j of n quads (``np.triu_indices(n, 1)``, built once per n)."""
    return np.triu_indices(n, 1)


def quad_clearance(S: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Closest distance (m) between two quads of each packed state S (E, D) (``P`` the
    packed parameters, 1 or E rows); inf for n = 1."""
    n = (S.shape[1] - F.PAYLOAD_DIM) // F.QUAD_DIM
    if n < 2:
        return np.full(S.shape[0], np.inf)
    X = np.empty((S.shape[0], n, 3))
    K.quad_pos_vel_batch(S, P, X, np.empty_like(X), K.link_arg_of(P))  # rigid: no cable code
    i, j = _pairs(n)
    return np.min(np.linalg.norm(X[:, i] - X[:, j], axis=-1), axis=1)


# ----------------------------------------------------------------------------- the task
class HoverTask(Task):
    """B independent systems of the hover task (see the module docstring for the tables)."""

    name = "hover"
    REASONS = REASONS
    REWARD_TERMS = REWARD_TERMS

    @classmethod
    def observation_dim(cls, n: int, neighbors: int | None = None) -> int:
        return F.obs_dim(n, neighbors)

    @classmethod
    def observation_structure(cls, n: int, neighbors: int | None = None) -> dict:
        return F.observation_structure(n, neighbors)

    def _layout(self) -> tuple:
        n, k = self.n, self.neighbors
        return (self.observation_dim(n, k), self.global_state_dim(n),
                self.observation_structure(n, k), self.global_state_structure(n))

    @property
    def neighbors(self) -> int | None:
        """The config's ``neighbors`` (None: the ring of every other quad)."""
        return self.config.options.neighbors

    @property
    def hover_obs_dim(self) -> int:
        """Length of the hover fields of this instance's observation (where a subclass's
        own fields start)."""
        return F.obs_dim(self.n, self.neighbors)

    def __init__(self, config, num_envs: int = 1):
        super().__init__(config, num_envs)
        term = config.termination
        self._weights = config.reward.weights()
        slack = term.terminate_on_slack and not self.params.cable
        self._limits = np.array([
            term.max_position_error, math.cos(math.radians(term.max_payload_tilt_deg)),
            math.cos(math.radians(term.max_quad_tilt_deg)), term.collision_distance,
            1.0 if slack else 0.0, term.min_tension, term.quad_radius,
            *(0.5 * np.asarray(config.system.dims, dtype=np.float64))])
        # the payload as the task knows it (``neighbors``): nominal mass (kg), dims (m)
        self._team = np.array([config.system.payload_mass, *config.system.dims],
                              dtype=np.float64)

    #: Extra distance (m) over ``collision_distance`` that a perturbed start keeps between
    #: every two quads (at most half the hover's own slack): closer starts are scaled down.
    START_MARGIN = 0.05
    #: Factor by which such a start's perturbation is shrunk per try (``_keep_quads_apart``).
    START_SHRINK = 0.9
    #: Tries of ``_keep_quads_apart`` computed together (one batched call per pass).
    START_TRIES_PER_PASS = 8

    # --- hooks
    def sample_state(self, idx):
        d = perturbation_draws([self.rngs[b] for b in idx], self.n)
        S = self._perturbed_start(idx, d)
        return self._keep_quads_apart(idx, S, d)

    def _perturbed_start(self, idx, d, scale: float = 1.0):
        """Perturbed hover starts of systems ``idx`` from their draws ``d``
        (``perturbation_draws``; ``sample_perturbed``), about the tilted hover
        (``about_hover``) where the config tilts the links; ``scale`` multiplies the ranges
        of the draws that move quads relative to one another (``perturbed_from``)."""
        S = perturbed_from(self.reset_ranges, self.hover_start(idx, rigid=True), d, scale)
        if self.config.system.link_tilt:
            about_hover(S, self.rigid_hover())
        return self.to_link_model(S)

    def _keep_quads_apart(self, idx, S, d):
        """Scale down the starts in which two quads are closer than ``start_clearance``
        (``collision_distance + min(START_MARGIN, slack / 2)``, slack = the hover spacing
        minus the collision distance): the SAME draws ``d`` with the ranges of every draw
        that moves quads relative to one another (tilts and rates of the payload, links and
        quads; ``perturbed_from``) times ``START_SHRINK**k``, the payload offset and
        velocity unchanged, for the least k >= 1 that clears; after 60 tries the team
        starts in its hover geometry (spacing >= the clearance), offset and moving as drawn.
        The thrust tilts and rates shrink with the link tilts: a quad tilted 5 deg towards a
        neighbour 3 cm away closes that gap in about 0.2 s, faster than a controller turns
        its thrust. The streams themselves advance as for one draw, so seeded resets
        repeat. It never triggers where no draw comes that close (the paper's n = 3 start
        stays >= 0.45 m apart)."""
        need = self.start_clearance
        P = self.P if self.P.shape[0] == 1 else self.P[idx]
        bad = np.flatnonzero(quad_clearance(S, P) < need)
        scales = [self.START_SHRINK ** k for k in range(1, 61)] + [0.0]
        for k0 in range(0, len(scales), self.START_TRIES_PER_PASS):
            if not bad.size:
                break
            ks = np.asarray(scales[k0:k0 + self.START_TRIES_PER_PASS])
            m, K_ = bad.size, ks.size
            rows = np.repeat(bad, K_)                   # (m K): row r's tries k0 + 1, ...
            cand = self._perturbed_start(idx[rows], d[rows], np.tile(ks, m))
            ok = (quad_clearance(cand, P if P.shape[0] == 1 else P[rows]) >= need).reshape(m, K_)
            first = np.argmax(ok, axis=1)               # the least clearing try of the pass
            done = ok[np.arange(m), first]
            last = k0 + K_ >= len(scales)               # after the last try: keep it
            take = done | last
            pick = np.where(done, first, K_ - 1)[take]
            S[bad[take]] = cand.reshape(m, K_, -1)[np.flatnonzero(take), pick]
            bad = bad[~take]
        return S

    @property
    def start_clearance(self) -> float:
        """Least quad distance (m) of a perturbed start (see ``_keep_quads_apart``)."""
        c = self.__dict__.get("_clearance")
        if c is None:
            d = self.config.collision_distance
            slack = self.config.hover_spacing - d if self.n > 1 else 0.0
            c = self._clearance = d + min(self.START_MARGIN, 0.5 * slack)
        return c

    def observe(self, v):
        k = self.neighbors
        jobs = ((observe_rows, (v.S, v.last_action, v.P, v.target, v.code, v.obs,
                                v.global_state, v.quad_pos, v.quad_vel,
                                self.n - 1 if k is None else 0)),)
        if k is None:
            return jobs
        return (*jobs, (neighbor_rows, (v.S, v.code, v.obs, v.quad_pos, v.quad_vel,
                                        v.attached, self._team, k)))

    def compute_reward(self, v):
        return ((reward_rows, (v.S, v.P, v.inputs, v.target, self._weights, v.hover_f, v.M_max,
                               v.code, v.reward, v.reward_terms)),)

    def terminate(self, v):
        return ((terminate_rows, (v.S, v.target, self._limits, v.quad_pos, v.tensions,
                                  v.attached, None, v.code)),)
