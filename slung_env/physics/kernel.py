"""The compiled physics kernel: the one implementation of the equations of motion.

Pure functions over packed float64 arrays, compiled with numba. No environment logic.
``slung_env.physics.dynamics`` wraps them in a friendly API; the environments call the batched
entry points directly. Conventions, equations and state layout are documented in
``slung_env.physics.dynamics`` (spec: ``shared/spec/physics.md``).

Packed state row (length 18 + 18 n)::

    [x0(3) v0(3) R0(9, row-major) Omega0(3) | q_i(3) omega_i(3) R_i(9) Omega_i(3) for i < n]

Packed parameters (one float64 row per system, see ``pack_params``)::

    [m0, g, J0 (9), J0inv (9), link model | per quad: rho_i (3), m_i, l_i, J_i (9), J_i^-1 (9),
     k_i, c_i]

The link model (``LINK_MODELS``: 0 rigid, 1 cable) picks the equations at run time, one
branch per call (every system of a batch shares it); ``k_i`` (N/m) and ``c_i`` (N s/m) are
the cable's stiffness and damping, unused by rigid links.

The batched entry points take ``P`` as (Bp, LP): Bp = 1 (every system shares one row) or
Bp = B (one row per system, e.g. for domain randomisation).

Inputs ``U`` are (n, 4) per system: ``U[i] = (f_i, M_i1, M_i2, M_i3)``.

Optional per-system inputs of the batched entry points (1 row shared by all systems or B
rows; ``None`` = absent, and numba then compiles a version without them, so the plain
path is exactly the equations above):

* ``E`` (B, 6 + 6 n): external wrench (``slung_env.fields`` "wrench"): a force on the
  payload (inertial, N) and a torque on it (payload frame, N m), then per quad a force
  (inertial, N; it adds to the thrust force ``u_i``) and a torque (quad frame, N m; it
  adds to ``M_i``). Wind, drag and pushes enter here.
* ``A`` (B, n): 1.0 where quad i is attached to the payload, 0.0 where it has been
  released: a released quad no longer enters the payload's equations (its link carries no
  tension), its link state is frozen (``dq = domega = 0``) and only its attitude is still
  integrated.

Small vectors and matrices are numba tuples (3 and 9 numbers, row-major) so the inner loops
never touch the heap. The equations read and write arrays only through ``lanes.ld`` /
``lanes.st``, so the same source compiles for one packed row (float64 numbers) and for a
block of ``lanes.LANES`` systems (each number an LLVM ``<8 x double>``: SIMD across
systems); the batched steppers transpose rows into blocks, and give the same bits as the
row path. The 6x6 payload system is solved by block elimination with the
3x3 blocks (its matrix is symmetric positive definite). Re-projection onto SO(3) uses
Newton-Schulz iterations (no SVD); S^2 uses normalisation and removes ``q . omega``.
"""

from __future__ import annotations

import os

import numba
import numpy as np
from numba import njit, prange, types
from numba._dispatcher import compute_fingerprint
from numba.extending import overload

from .. import fields as _L
from .jit import BORROW, INNER, JIT, LINKED, call_job, inner, inner_jit, job_address, job_addresses
from .lanes import (LANES, block_to_rows, ld, ld2, pick, rows_to_block, st, st2,
                    transposable, vmax, vsqrt, where_positive, zero_like)

# numba's default OpenMP layer spins its worker threads; on a small shared machine they fight
# torch and other processes for the cores (measured on the 2-core CI machine under load:
# B = 1024 steps fell from ~650k/s with "workqueue" to ~130k/s with "omp"). Use the
# non-spinning workqueue layer unless the user chose one (NUMBA_THREADING_LAYER).
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

# The equations (``v3`` .. ``rk4_row``) only read and write the arrays they are handed: they
# are compiled as ``jit.BORROW``, without reference counting (same bits, no locked
# instructions in the inner loops). The batched entries below allocate, so they are ``JIT``.
#: Newton-Schulz iterations after each RK4 step (quadratic convergence: 2 take an
#: orthogonality error of 1e-6, far above what one RK4 step leaves, to machine precision).
NS_ITERS = 2
# The offsets below are int64 numbers, not Python ints: numba types a Python int constant
# handed to a compiled function as a literal (``Literal[int](15)``) and compiles that function
# once per value (``v3(s, OM0)``, ``v3(s, V0)``, ...); an int64 is one type for all offsets.
#: Offsets inside a packed row (from the one table, ``slung_env.fields``).
X0, V0, R0_, OM0 = (np.int64(_L.PAYLOAD_FIELDS[k][0]) for k in ("x0", "v0", "R0", "Omega0"))
Q, W, R_, OM = (np.int64(_L.QUAD_FIELDS[k][0]) for k in ("q", "omega", "R", "Omega"))
#: The cable model's per-quad offsets (its attitude fields are at R_ and OM too).
QX, QV = (np.int64(_L.CABLE_QUAD_FIELDS[k][0]) for k in ("x", "v"))
PAYLOAD, QUAD = np.int64(_L.PAYLOAD_DIM), np.int64(_L.QUAD_DIM)
#: Offsets inside an external-wrench row.
EF0, EM0 = (np.int64(_L.WRENCH_PAYLOAD_FIELDS[k][0]) for k in ("force", "torque"))
EQUADS, EQUAD = np.int64(_L.WRENCH_PAYLOAD_DIM), np.int64(_L.WRENCH_QUAD_DIM)
EF, EM = (np.int64(_L.WRENCH_QUAD_FIELDS[k][0]) for k in ("force", "torque"))


#: Offsets inside the packed parameters.
PM0, PG, PJ0, PJ0I, PLINK, PQUADS = (np.int64(o) for o in (0, 1, 2, 11, 20, 21))
PRHO, PM, PL, PJ, PJI, PK, PC, PQUAD = (np.int64(o) for o in (0, 3, 4, 5, 14, 23, 24, 25))
#: ``P[PLINK]``: the link model (``LINK_MODELS[code]``; one model per batch).
LINK_MODELS = ("rigid", "cable")
CABLE = LINK_MODELS.index("cable")
#: The ``cab`` argument of the functions whose equations depend on the link model: the
#: model as a compile-time choice. ``RIGID_LINKS`` (None) where every system of the call has
#: rigid links: a None argument is a type, so numba prunes the cable branches before typing
#: them, and a rigid-link step never compiles the cable equations. ``ANY_LINKS`` (True, the
#: entries' default) reads the model from ``P`` at run time (one branch per call), both
#: compiled. ``link_arg`` gives the one for a link model.
RIGID_LINKS = None
ANY_LINKS = True


def link_arg(link_model: str):
    """The ``cab`` argument for systems of ``link_model`` ("rigid" or "cable")."""
    return RIGID_LINKS if link_model == "rigid" else ANY_LINKS


_PLINK = int(PLINK)


def link_arg_of(P: np.ndarray):
    """The ``cab`` argument for packed parameters ``P`` (1 or B rows, one model)."""
    return ANY_LINKS if P.item(_PLINK) == CABLE else RIGID_LINKS


def pack_params(p) -> np.ndarray:
    """The kernel's packed parameter row (1-D) from a ``SystemParams``."""
    quads = np.concatenate([p.rho, p.m[:, None], p.l[:, None], p.J.reshape(-1, 9),
                            p.Jinv.reshape(-1, 9), p.cable_stiffness[:, None],
                            p.cable_damping[:, None]], axis=1)
    P = np.concatenate([[p.m0, p.g], p.J0.ravel(), p.J0inv.ravel(),
                        [LINK_MODELS.index(p.link_model)], quads.ravel()])
    P.setflags(write=False)
    return P


# ----------------------------------------------------------------------------- tuples
# ``ld``/``st`` read and write a number of a row, or a Lane of a block (``slung_env.physics.lanes``):
# every function below that reads arrays through them is one source for both.
@inner
def v3(a, o):
    return (ld(a, o), ld(a, o + 1), ld(a, o + 2))


@inner
def m9(a, o):
    return (ld(a, o), ld(a, o + 1), ld(a, o + 2), ld(a, o + 3), ld(a, o + 4), ld(a, o + 5),
            ld(a, o + 6), ld(a, o + 7), ld(a, o + 8))


@inner
def put3(a, o, x):
    """``a[o:o + 3] = x`` (``a`` an array or an RK4 stage, see ``emit``)."""
    for k in range(3):
        emit(a, o + k, x[k])


@inner
def put9(a, o, X):
    """``a[o:o + 9] = X`` (``a`` an array or an RK4 stage, see ``emit``)."""
    for k in range(9):
        emit(a, o + k, X[k])


#: RK4 stage kinds (``emit``): the first, the second and third, the last.
STAGE_FIRST, STAGE_MID, STAGE_LAST = 0, 1, 2


def emit(ds, j, d):
    """Write the derivative ``d`` of state entry j: ``ds[j] = d`` for an array ``ds``; for
    an RK4 stage ``ds = (kind, y, acc, s, c)`` (``rk4_row``) fold it into the step instead,
    without storing it: ``STAGE_FIRST``: acc = d, y = s + c d; ``STAGE_MID``: acc = acc + 2 d,
    y = s + c d; ``STAGE_LAST``: s = s + c (acc + d)."""


@overload(emit, jit_options=INNER)
def _emit(ds, j, d):
    if not isinstance(ds, types.BaseTuple):
        return lambda ds, j, d: st(ds, j, d)

    def impl(ds, j, d):
        kind, y, acc, s, c = ds
        if kind == STAGE_LAST:
            st(s, j, ld(s, j) + c * (ld(acc, j) + d))
            return
        if kind == STAGE_FIRST:
            st(acc, j, d)
        else:
            st(acc, j, ld(acc, j) + 2.0 * d)
        st(y, j, ld(s, j) + c * d)
    return impl


@inner
def v3r(a, i):
    """Row i of an (n, 3) array (or block) as a 3-tuple."""
    return (ld2(a, i, 0), ld2(a, i, 1), ld2(a, i, 2))


@inner
def put3r(a, i, x):
    """Row i of an (n, 3) array (or block) ``= x``."""
    for k in range(3):
        st2(a, i, k, x[k])


@inner
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@inner
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@inner
def scl(s, a):
    return (s * a[0], s * a[1], s * a[2])


@inner
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@inner
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@inner
def mv(A, x):
    """A x."""
    return (A[0] * x[0] + A[1] * x[1] + A[2] * x[2],
            A[3] * x[0] + A[4] * x[1] + A[5] * x[2],
            A[6] * x[0] + A[7] * x[1] + A[8] * x[2])


@inner
def mtv(A, x):
    """A^T x."""
    return (A[0] * x[0] + A[3] * x[1] + A[6] * x[2],
            A[1] * x[0] + A[4] * x[1] + A[7] * x[2],
            A[2] * x[0] + A[5] * x[1] + A[8] * x[2])


@inner
def mm(A, B):
    """A B."""
    return (A[0] * B[0] + A[1] * B[3] + A[2] * B[6], A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
            A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
            A[3] * B[0] + A[4] * B[3] + A[5] * B[6], A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
            A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
            A[6] * B[0] + A[7] * B[3] + A[8] * B[6], A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
            A[6] * B[2] + A[7] * B[5] + A[8] * B[8])


@inner
def mtm(A, B):
    """A^T B."""
    return (A[0] * B[0] + A[3] * B[3] + A[6] * B[6], A[0] * B[1] + A[3] * B[4] + A[6] * B[7],
            A[0] * B[2] + A[3] * B[5] + A[6] * B[8],
            A[1] * B[0] + A[4] * B[3] + A[7] * B[6], A[1] * B[1] + A[4] * B[4] + A[7] * B[7],
            A[1] * B[2] + A[4] * B[5] + A[7] * B[8],
            A[2] * B[0] + A[5] * B[3] + A[8] * B[6], A[2] * B[1] + A[5] * B[4] + A[8] * B[7],
            A[2] * B[2] + A[5] * B[5] + A[8] * B[8])


@inner
def madd(A, B, s):
    """A + s B."""
    return (A[0] + s * B[0], A[1] + s * B[1], A[2] + s * B[2], A[3] + s * B[3], A[4] + s * B[4],
            A[5] + s * B[5], A[6] + s * B[6], A[7] + s * B[7], A[8] + s * B[8])


@inner
def outer(a, b):
    return (a[0] * b[0], a[0] * b[1], a[0] * b[2], a[1] * b[0], a[1] * b[1], a[1] * b[2],
            a[2] * b[0], a[2] * b[1], a[2] * b[2])


@inner
def hat(a):
    return (0.0, -a[2], a[1], a[2], 0.0, -a[0], -a[1], a[0], 0.0)


@inner
def mhat(A, w):
    """A hat(w): row i is (row i of A) x w."""
    r0 = cross((A[0], A[1], A[2]), w)
    r1 = cross((A[3], A[4], A[5]), w)
    r2 = cross((A[6], A[7], A[8]), w)
    return (r0[0], r0[1], r0[2], r1[0], r1[1], r1[2], r2[0], r2[1], r2[2])


@inner
def inv3(A):
    """Inverse of a 3x3 (adjugate / determinant)."""
    c00 = A[4] * A[8] - A[5] * A[7]
    c01 = A[5] * A[6] - A[3] * A[8]
    c02 = A[3] * A[7] - A[4] * A[6]
    det = A[0] * c00 + A[1] * c01 + A[2] * c02
    s = 1.0 / det
    return (c00 * s, (A[2] * A[7] - A[1] * A[8]) * s, (A[1] * A[5] - A[2] * A[4]) * s,
            c01 * s, (A[0] * A[8] - A[2] * A[6]) * s, (A[2] * A[3] - A[0] * A[5]) * s,
            c02 * s, (A[1] * A[6] - A[0] * A[7]) * s, (A[0] * A[4] - A[1] * A[3]) * s)


# ----------------------------------------------------------------------------- parameters
@inner
def n_quads(P):
    return (P.shape[0] - PQUADS) // PQUAD


def is_cable(P):
    """Whether the parameter row (or block) ``P`` is of the cable model."""
    return P[PLINK] == CABLE


@overload(is_cable, jit_options=INNER)
def _is_cable(P):
    if P.ndim == 2:                     # a block: every lane has the batch's one model
        return lambda P: P[PLINK, 0] == CABLE
    return lambda P: P[PLINK] == CABLE


@inner
def quad_params(P, i):
    """(rho_i, m_i, l_i) of quad i."""
    o = PQUADS + PQUAD * i
    return v3(P, o + PRHO), ld(P, o + PM), ld(P, o + PL)


# ----------------------------------------------------------------------------- optional inputs
# The optional inputs (wrench row ``e``, attached flags ``att``) may be None. These helpers
# take them as arguments, so numba compiles the None case to nothing (dead-branch pruning)
# and the plain path is exactly the equations without them.
@inner
def is_attached(att, i):
    """Whether quad i is attached (``att`` the attached-flags row, None = all attached)."""
    if att is None:
        return True
    return att[i] != 0.0


@inner
def if_attached(att, i, x, y):
    """Number ``x`` where quad i is attached, ``y`` where it is released (lane by lane on
    a block; ``att`` None: ``x``)."""
    if att is None:
        return x
    return pick(ld(att, i), x, y)


@inner
def if_attached3(att, i, x, y):
    """3-tuple ``x`` where quad i is attached, ``y`` where it is released (lane by lane on
    a block; ``att`` None: ``x``)."""
    if att is None:
        return x
    f = ld(att, i)
    return (pick(f, x[0], y[0]), pick(f, x[1], y[1]), pick(f, x[2], y[2]))


@inner
def if_attached9(att, i, X, Y):
    """``if_attached3`` of 9-tuples."""
    if att is None:
        return X
    f = ld(att, i)
    return (pick(f, X[0], Y[0]), pick(f, X[1], Y[1]), pick(f, X[2], Y[2]), pick(f, X[3], Y[3]),
            pick(f, X[4], Y[4]), pick(f, X[5], Y[5]), pick(f, X[6], Y[6]), pick(f, X[7], Y[7]),
            pick(f, X[8], Y[8]))


@inner
def with_quad_force(ui, e, i):
    """``ui`` plus the external force on quad i (inertial), if any."""
    if e is None:
        return ui
    return add(ui, v3(e, EQUADS + EQUAD * i + EF))


@inner
def with_quad_torque(Mi, e, i):
    """``Mi`` plus the external torque on quad i (quad body frame), if any."""
    if e is None:
        return Mi
    return add(Mi, v3(e, EQUADS + EQUAD * i + EM))


@inner
def with_payload_force(r, e):
    """``r`` plus the external force on the payload (inertial), if any."""
    if e is None:
        return r
    return add(r, v3(e, EF0))


@inner
def with_payload_torque(r, e):
    """``r`` plus the external torque on the payload (payload frame), if any."""
    if e is None:
        return r
    return add(r, v3(e, EM0))


# ----------------------------------------------------------------------------- equations
# Written once over ``ld``/``st`` (``slung_env.physics.lanes``): ``s`` is a packed row (D,) or a
# block (D, LANES), ``U`` (n, 4) or (n, 4, LANES), ``P`` a parameter row or block, ``h``,
# ``u`` (n, 3) or (n, 3, LANES) scratch, ``e`` / ``att`` a row, a block or None.
@inner
def payload_accel(s, U, P, h, u, e, att):
    """Solve the 6x6 payload system: returns ``a = xdd0 - g e3`` and ``dOmega0``.

    Also fills the scratch rows ``h[i] = R0 hat(Omega0)^2 rho_i`` and ``u[i] = -f_i R_i e3``
    (plus the external force on quad i, if any) (n x 3 each) for the caller. ``e`` is the
    external-wrench row and ``att`` the attached flags (None: none / all attached); a
    released quad adds nothing to the payload system.
    """
    m0 = ld(P, PM0)
    J0 = m9(P, PJ0)
    R0 = m9(s, R0_)
    Om0 = v3(s, OM0)
    z0 = zero_like(Om0[0])
    A11 = (m0, z0, z0, z0, m0, z0, z0, z0, m0)
    A12 = (z0, z0, z0, z0, z0, z0, z0, z0, z0)
    A22 = J0
    r1 = (z0, z0, z0)
    r2 = scl(-1.0, cross(Om0, mv(J0, Om0)))
    for i in range(n_quads(P)):
        rh, mi, li = quad_params(P, i)
        o = PAYLOAD + QUAD * i
        q = v3(s, o + Q)
        w = v3(s, o + W)
        fi = ld2(U, i, 0)
        ui = (-fi * ld(s, o + R_ + 2), -fi * ld(s, o + R_ + 5), -fi * ld(s, o + R_ + 8))
        ui = with_quad_force(ui, e, i)
        hi = mv(R0, cross(Om0, cross(Om0, rh)))
        put3r(h, i, hi)
        put3r(u, i, ui)
        beta = dot(q, ui) - mi * li * dot(w, w) - mi * dot(q, hi)         # b_i = beta q_i
        z = cross(rh, mtv(R0, q))                                          # hat(rho_i) R0^T q_i
        # a released quad leaves the sums as they were
        A11 = if_attached9(att, i, madd(A11, outer(q, q), mi), A11)
        A12 = if_attached9(att, i, madd(A12, outer(q, z), mi), A12)
        A22 = if_attached9(att, i, madd(A22, outer(z, z), mi), A22)
        r1 = if_attached3(att, i, add(r1, scl(beta, q)), r1)
        r2 = if_attached3(att, i, add(r2, scl(beta, z)), r2)               # hat(rho_i) R0^T b_i
    r1 = with_payload_force(r1, e)
    r2 = with_payload_torque(r2, e)
    # block elimination: [A11 A12; A12^T A22] [a; dOm0] = [r1; r2]
    A11i = inv3(A11)
    Y = mm(A11i, A12)                                                      # A11^-1 A12
    S = madd(A22, mtm(A12, Y), -1.0)                                       # Schur complement
    ya = mv(A11i, r1)
    dOm0 = mv(inv3(S), sub(r2, mtv(A12, ya)))
    a = sub(ya, mv(Y, dOm0))
    return a, dOm0


@inner
def link_accel(s, P, i, a, dOm0, h):
    """``c_i = a + R0 hat(Omega0)^2 rho_i - R0 hat(rho_i) dOmega0`` (inertial)."""
    rh = v3(P, PQUADS + PQUAD * i + PRHO)
    return add(add(a, v3r(h, i)), scl(-1.0, mv(m9(s, R0_), cross(rh, dOm0))))


# ----------------------------------------------------------------------------- cables
# The cable model: payload and quads are free rigid bodies; cable i joins the attachment
# point p_i = x0 + R0 rho_i to quad i's centre of mass x_i. With r_i = x_i - p_i, d_i = |r_i|
# and its rate d'_i = r_i . (v_i - p'_i) / d_i, the tension is
#     T_i = max(0, k_i (d_i - l_i) + c_i d'_i) where d_i > l_i, else 0,
# pulling the quad towards p_i (force -T_i r_i / d_i) and the payload towards the quad
# (+T_i r_i / d_i at p_i). A slack cable (d_i <= l_i) carries nothing, so its direction is
# never needed: nothing divides by d_i there (the division is by max(d_i, l_i)).
@inner
def attachment(s, P, i):
    """Attachment point p_i = x0 + R0 rho_i (m, inertial) and its velocity (m/s)."""
    rh = v3(P, PQUADS + PQUAD * i + PRHO)
    R0 = m9(s, R0_)
    return (add(v3(s, X0), mv(R0, rh)),
            add(v3(s, V0), mv(R0, cross(v3(s, OM0), rh))))


@inner
def cable_force(s, P, i):
    """``(T_i, F_i)``: the tension (N, >= 0) of cable i and its force on the payload
    (N, inertial, at the attachment point; minus it acts on the quad). ``s`` a cable-model
    state."""
    o = PAYLOAD + QUAD * i
    op = PQUADS + PQUAD * i
    li = ld(P, op + PL)
    p, pd = attachment(s, P, i)
    r = sub(v3(s, o + QX), p)
    rd = sub(v3(s, o + QV), pd)
    d = vsqrt(dot(r, r))
    inv = 1.0 / vmax(d, li)                    # = 1 / d wherever the cable is taut
    stretch = d - li
    Tk = ld(P, op + PK) * stretch + ld(P, op + PC) * (dot(r, rd) * inv)
    T = where_positive(stretch, where_positive(Tk, Tk))
    return T, scl(T * inv, r)


@inner
def cable_derivatives(s, U, P, ds, e, att):
    """``derivatives_row`` of the cable model: Newton-Euler for the payload and for each
    quad under gravity, thrust, the external wrench ``e`` and the cable forces (a released
    quad's cable carries nothing). Returns (a, dOmega0) as the rigid model does."""
    g = ld(P, PG)
    R0 = m9(s, R0_)
    Om0 = v3(s, OM0)
    z0 = zero_like(Om0[0])
    F = (z0, z0, z0)                                   # cable forces on the payload, inertial
    tau = (z0, z0, z0)                                 # their torque, payload frame
    for i in range(n_quads(P)):
        rh, mi, _ = quad_params(P, i)
        o = PAYLOAD + QUAD * i
        op = PQUADS + PQUAD * i
        _, Fi = cable_force(s, P, i)
        Fi = if_attached3(att, i, Fi, (z0, z0, z0))
        F = add(F, Fi)
        tau = add(tau, cross(rh, mtv(R0, Fi)))
        fi = ld2(U, i, 0)
        ui = (-fi * ld(s, o + R_ + 2), -fi * ld(s, o + R_ + 5), -fi * ld(s, o + R_ + 8))
        ui = with_quad_force(ui, e, i)
        acc = scl(1.0 / mi, sub(ui, Fi))
        Om = v3(s, o + OM)
        Mi = with_quad_torque((ld2(U, i, 1), ld2(U, i, 2), ld2(U, i, 3)), e, i)
        put3(ds, o + QX, v3(s, o + QV))
        put3(ds, o + QV, (acc[0], acc[1], acc[2] + g))
        put9(ds, o + R_, mhat(m9(s, o + R_), Om))
        put3(ds, o + OM, mv(m9(P, op + PJI), sub(Mi, cross(Om, mv(m9(P, op + PJ), Om)))))
    F = with_payload_force(F, e)
    tau = with_payload_torque(tau, e)
    J0 = m9(P, PJ0)
    a = scl(1.0 / ld(P, PM0), F)
    dOm0 = mv(m9(P, PJ0I), sub(tau, cross(Om0, mv(J0, Om0))))
    put3(ds, X0, v3(s, V0))
    put3(ds, V0, (a[0], a[1], a[2] + g))
    put9(ds, R0_, mhat(R0, Om0))
    put3(ds, OM0, dOm0)
    return a, dOm0


@inner
def link_row(s, P, i, cab=ANY_LINKS):
    """Link i as the observations and controllers see it, for either model:
    ``(q_i, omega_i)`` (inertial). Rigid links: the state's unit direction and angular
    velocity. Cables: the quad-to-attachment vector in units of the rest length,
    ``q_i = (p_i - x_i) / l_i`` (unit when the cable is just taut, shorter when slack;
    finite everywhere, also at ``x_i = p_i``), and ``omega_i = q_i x dq_i/dt`` (the
    angular velocity of a taut cable). ``cab``: ``RIGID_LINKS`` or ``ANY_LINKS``."""
    o = PAYLOAD + QUAD * i
    if cab is None or not is_cable(P):
        return v3(s, o + Q), v3(s, o + W)
    il = 1.0 / ld(P, PQUADS + PQUAD * i + PL)
    p, pd = attachment(s, P, i)
    q = scl(il, sub(p, v3(s, o + QX)))
    dq = scl(il, sub(pd, v3(s, o + QV)))
    return q, cross(q, dq)


@inner
def derivatives_row(s, U, P, ds, h, u, e, att, cab):
    """Write the time derivative of packed state ``s`` into ``ds``; return (a, dOmega0).

    ``h`` and ``u`` are (n, 3) scratch arrays; ``e``, ``att`` as in ``payload_accel``.
    The cable model (``is_cable(P)``, unless ``cab`` is ``RIGID_LINKS``):
    ``cable_derivatives``.
    """
    if cab is not None and is_cable(P):
        return cable_derivatives(s, U, P, ds, e, att)
    a, dOm0 = payload_accel(s, U, P, h, u, e, att)
    put3(ds, X0, v3(s, V0))
    put3(ds, V0, (a[0], a[1], a[2] + ld(P, PG)))
    put9(ds, R0_, mhat(m9(s, R0_), v3(s, OM0)))
    put3(ds, OM0, dOm0)
    for i in range(n_quads(P)):
        _, mi, li = quad_params(P, i)
        o = PAYLOAD + QUAD * i
        op = PQUADS + PQUAD * i
        q = v3(s, o + Q)
        w = v3(s, o + W)
        Om = v3(s, o + OM)
        z0 = zero_like(q[0])
        c = link_accel(s, P, i, a, dOm0, h)
        dq = cross(w, q)
        dw = sub(scl(1.0 / li, cross(q, c)), scl(1.0 / (mi * li), cross(q, v3r(u, i))))
        Mi = (ld2(U, i, 1), ld2(U, i, 2), ld2(U, i, 3))
        Mi = with_quad_torque(Mi, e, i)
        dOm = mv(m9(P, op + PJI), sub(Mi, cross(Om, mv(m9(P, op + PJ), Om))))
        zero = (z0, z0, z0)
        put3(ds, o + Q, if_attached3(att, i, dq, zero))    # released: the link state is frozen
        put3(ds, o + W, if_attached3(att, i, dw, zero))
        put9(ds, o + R_, mhat(m9(s, o + R_), Om))
        put3(ds, o + OM, dOm)
    return a, dOm0


@njit(**BORROW)
def tensions_row(s, U, P, T, h, u, e, att, cab=ANY_LINKS):
    """Link tensions T_i (N, positive = pulling) at state s under inputs U (0 for a
    released quad). A cable's tension is a function of the state alone. ``cab``:
    ``RIGID_LINKS`` or ``ANY_LINKS``."""
    if cab is not None and is_cable(P):
        for i in range(n_quads(P)):
            Ti, _ = cable_force(s, P, i)
            st(T, i, if_attached(att, i, Ti, zero_like(Ti)))
        return
    a, dOm0 = payload_accel(s, U, P, h, u, e, att)
    for i in range(n_quads(P)):
        _, mi, li = quad_params(P, i)
        o = PAYLOAD + QUAD * i
        q = v3(s, o + Q)
        w = v3(s, o + W)
        c = link_accel(s, P, i, a, dOm0, h)
        Ti = mi * dot(q, c) + mi * li * dot(w, w) - dot(q, v3r(u, i))
        st(T, i, if_attached(att, i, Ti, zero_like(Ti)))


@inner
def quad_pos_vel_row(s, P, x, v, cab=ANY_LINKS):
    """Quad positions ``x_i = x0 + R0 rho_i - l_i q_i`` and velocities (inertial); the
    cable model's are states. ``cab``: ``RIGID_LINKS`` or ``ANY_LINKS``."""
    if cab is not None and is_cable(P):
        for i in range(n_quads(P)):
            o = PAYLOAD + QUAD * i
            put3r(x, i, v3(s, o + QX))
            put3r(v, i, v3(s, o + QV))
        return
    x0 = v3(s, X0)
    v0 = v3(s, V0)
    R0 = m9(s, R0_)
    Om0 = v3(s, OM0)
    for i in range(n_quads(P)):
        rh, _, li = quad_params(P, i)
        o = PAYLOAD + QUAD * i
        q = v3(s, o + Q)
        w = v3(s, o + W)
        put3r(x, i, sub(add(x0, mv(R0, rh)), scl(li, q)))
        put3r(v, i, sub(add(v0, mv(R0, cross(Om0, rh))), scl(li, cross(w, q))))


@inner
def energy_row(s, P, x, v, cab=ANY_LINKS):
    """Total energy (J); ``x``, ``v`` are (n, 3) scratch arrays. Cables add their
    elastic energy ``k_i (d_i - l_i)^2 / 2`` where taut."""
    g = P[PG]
    m0 = P[PM0]
    quad_pos_vel_row(s, P, x, v, cab)
    v0 = v3(s, V0)
    Om0 = v3(s, OM0)
    E = 0.5 * m0 * dot(v0, v0) + 0.5 * dot(Om0, mv(m9(P, PJ0), Om0)) - g * m0 * s[X0 + 2]
    for i in range(n_quads(P)):
        _, mi, _ = quad_params(P, i)
        o = PAYLOAD + QUAD * i
        Om = v3(s, o + OM)
        vi = v3(v[i], 0)
        Ji = m9(P, PQUADS + PQUAD * i + PJ)
        E += 0.5 * mi * dot(vi, vi) + 0.5 * dot(Om, mv(Ji, Om)) - g * mi * x[i, 2]
    if cab is not None and is_cable(P):
        for i in range(n_quads(P)):
            op = PQUADS + PQUAD * i
            p, _ = attachment(s, P, i)
            r = sub(v3(s, PAYLOAD + QUAD * i + QX), p)
            stretch = max(vsqrt(dot(r, r)) - P[op + PL], 0.0)
            E += 0.5 * P[op + PK] * stretch * stretch
    return E


@inner
def project_rotation(s, o):
    """Newton-Schulz polar iterations X <- X (3 I - X^T X) / 2 on the 3x3 at offset o."""
    X = m9(s, o)
    for _ in range(NS_ITERS):
        Y = mm(X, mtm(X, X))
        X = (1.5 * X[0] - 0.5 * Y[0], 1.5 * X[1] - 0.5 * Y[1], 1.5 * X[2] - 0.5 * Y[2],
             1.5 * X[3] - 0.5 * Y[3], 1.5 * X[4] - 0.5 * Y[4], 1.5 * X[5] - 0.5 * Y[5],
             1.5 * X[6] - 0.5 * Y[6], 1.5 * X[7] - 0.5 * Y[7], 1.5 * X[8] - 0.5 * Y[8])
    put9(s, o, X)


@njit(**BORROW)
def project_row(s, P, cab=ANY_LINKS):
    """Put a packed state back on SO(3) x (TS^2 x SO(3))^n (rigid links) or
    SO(3) x (R^6 x SO(3))^n (cables: only the attitudes)."""
    project_rotation(s, R0_)
    n = n_quads(P)
    if cab is not None and is_cable(P):
        for i in range(n):
            project_rotation(s, PAYLOAD + QUAD * i + R_)
        return
    for i in range(n):
        o = PAYLOAD + QUAD * i
        q = v3(s, o + Q)
        q = scl(1.0 / vsqrt(dot(q, q)), q)
        w = v3(s, o + W)
        w = sub(w, scl(dot(q, w), q))
        put3(s, o + Q, q)
        put3(s, o + W, w)
        project_rotation(s, o + R_)


@inner
def fold(stage, k):
    """``emit`` every entry of a stored derivative ``k`` into an RK4 stage."""
    for j in range(k.shape[0]):
        emit(stage, j, ld(k, j))


def rk4_row(s, U, P, dt, work, h, u, e, att, cab):
    """One RK4 step of length dt followed by re-projection, in place on row ``s``.

    ``work`` is a (4, D) scratch array (a block: (3, D, LANES)), ``h`` and ``u`` are
    (n, 3); ``e``, ``att`` as in ``payload_accel`` (held over the step), ``cab`` the link
    model (``RIGID_LINKS`` or ``ANY_LINKS``). The stages
    (``emit``) alternate y between two rows and sum acc = k1 + 2 k2 + 2 k3; the last one
    writes s + dt/6 (acc + k4).

    A block (``s`` 2-D) folds each stage's derivative into the step as it is written
    (``emit``), which saves storing and reloading k; a row stores k in ``work[3]`` and folds
    it in a loop (``fold``), which LLVM vectorises over the entries. The same arithmetic
    either way, so the same bits. The choice is made by type at compile time (a constant
    branch, pruned before typing), so a row never compiles the block's version.
    """


@overload(rk4_row, jit_options=INNER)
def _rk4_row(s, U, P, dt, work, h, u, e, att, cab):
    fused = s.ndim == 2

    def impl(s, U, P, dt, work, h, u, e, att, cab):
        y1, y2, acc = work[0], work[1], work[2]
        stage1 = (STAGE_FIRST, y1, acc, s, 0.5 * dt)   # acc = k1, y1 = s + dt/2 k1
        stage2 = (STAGE_MID, y2, acc, s, 0.5 * dt)     # acc += 2 k2, y2 = s + dt/2 k2
        stage3 = (STAGE_MID, y1, acc, s, dt)           # acc += 2 k3, y1 = s + dt k3
        stage4 = (STAGE_LAST, y1, acc, s, dt / 6.0)    # s += dt/6 (acc + k4)
        if fused:
            derivatives_row(s, U, P, stage1, h, u, e, att, cab)
            derivatives_row(y1, U, P, stage2, h, u, e, att, cab)
            derivatives_row(y2, U, P, stage3, h, u, e, att, cab)
            derivatives_row(y1, U, P, stage4, h, u, e, att, cab)
        else:
            k = work[3]
            derivatives_row(s, U, P, k, h, u, e, att, cab)
            fold(stage1, k)
            derivatives_row(y1, U, P, k, h, u, e, att, cab)
            fold(stage2, k)
            derivatives_row(y2, U, P, k, h, u, e, att, cab)
            fold(stage3, k)
            derivatives_row(y1, U, P, k, h, u, e, att, cab)
            fold(stage4, k)
        project_row(s, P, cab)
    return impl


# ----------------------------------------------------------------------------- batched
# Every batched entry takes P as (Bp, LP), E as (Be, 6 + 6 n) and A as (Ba, n), each with
# 1 row (shared by all systems) or B rows; E and A may be None (absent).
def row(X, b):
    """Row b of a per-system array, or its only row when it has one; None stays None."""
    if X is None:
        return None
    return X[0] if X.shape[0] == 1 else X[b]


@overload(row, jit_options=LINKED)
def _row(X, b):
    # chosen by type at compile time: a plain ``if X is None`` inside one njit function would
    # make the result Optional for arrays too, and every use of the row would pay for it
    if isinstance(X, types.NoneType):
        return lambda X, b: None
    return lambda X, b: X[ri(X, b)]


@inner
def ri(X, b):
    """The index of the row of per-system array X (1 or B rows) that system b reads: a
    ``BORROW`` function (``slung_env.physics.jit``) takes the row as ``X[ri(X, b)]``, since it may
    not take a view from ``row``."""
    return 0 if X.shape[0] == 1 else b


# ----------------------------------------------------------------------------- blocks
# The stepping entries run the equations on blocks of LANES systems: rows b0 .. b0 + cnt
# are transposed into (..., LANES) scratch (the last block of a range is padded with
# copies of its last row, whose results are dropped), stepped, and transposed back. A whole
# batch of at most ROW_TAIL systems (B = 1, say) is stepped row by row instead, by entries
# of its own (``rows_only``). Both are the same equations and give the same bits
# (tests/test_kernel_lanes.py), so a system's result does not depend on B, the chunking or
# the thread count.
def new_block(X):
    """A (m, LANES) scratch block for the per-system array X (B or 1, m); None stays
    None."""
    if X is None:
        return None
    return np.empty((X.shape[1], LANES))


@overload(new_block, jit_options=LINKED)
def _new_block(X):
    if isinstance(X, types.NoneType):
        return lambda X: None
    return lambda X: np.empty((X.shape[1], LANES))


def gather(X, Xb, b0, cnt, first):
    """Fill block ``Xb`` (m, LANES) from rows b0 .. b0 + cnt of X (B or 1, m) (padded with
    the last row). A 1-row X is broadcast once, when ``first``; None: nothing."""


@overload(gather, jit_options=LINKED)
def _gather(X, Xb, b0, cnt, first):
    if isinstance(X, types.NoneType):
        return lambda X, Xb, b0, cnt, first: None
    fast = transposable(X, Xb)                          # a full block: 4 x 4 transposes

    def impl(X, Xb, b0, cnt, first):
        if X.shape[0] == 1:
            if first:
                for j in range(X.shape[1]):
                    for ln in range(LANES):
                        Xb[j, ln] = X[0, j]
            return
        if fast and cnt == LANES:
            rows_to_block(X, b0, Xb)
            return
        for ln in range(LANES):
            r = X[b0 + min(ln, cnt - 1)]
            for j in range(X.shape[1]):
                Xb[j, ln] = r[j]
    return impl


def scatter(X, Xb, b0, cnt):
    """Rows b0 .. b0 + cnt of X (B, m) = the first ``cnt`` lanes of block ``Xb`` (m, LANES)
    (``gather``'s way back)."""


@overload(scatter, jit_options=LINKED)
def _scatter(X, Xb, b0, cnt):
    fast = transposable(X, Xb)

    def impl(X, Xb, b0, cnt):
        if fast and cnt == LANES:
            block_to_rows(X, b0, Xb)
            return
        for ln in range(cnt):
            r = X[b0 + ln]
            for j in range(X.shape[1]):
                r[j] = Xb[j, ln]
    return impl


def as_lanes(like, X):
    """A row's result array (``like`` 1-D) with a last axis of one lane; a block's as it
    is."""
    return X if like.ndim == 2 else X[..., None]


@overload(as_lanes, jit_options=LINKED)
def _as_lanes(like, X):
    if like.ndim == 2:
        return lambda like, X: X
    if X.ndim == 1:
        return lambda like, X: X.reshape((X.shape[0], 1))
    return lambda like, X: X.reshape((X.shape[0], X.shape[1], 1))


def measure(s, U, p, e, att, M, S, b0, cnt, h, u, ms, cab):
    """After a step of row or block ``s`` (rows b0 .. b0 + cnt of S): the tensions and
    quad positions/velocities, written to ``M = (code, T, X, V)`` (see ``step_measure``);
    ``M`` None: nothing. ``h``, ``u`` are the step's scratch (free after it), ``ms`` the
    row's or block's measurement scratch (``row_scratch`` / ``block_scratch``)."""


@overload(measure, jit_options=LINKED)
def _measure(s, U, p, e, att, M, S, b0, cnt, h, u, ms, cab):
    if isinstance(M, types.NoneType):
        return lambda s, U, p, e, att, M, S, b0, cnt, h, u, ms, cab: None

    def impl(s, U, p, e, att, M, S, b0, cnt, h, u, ms, cab):
        code, T, X, V = M
        n = T.shape[1]
        Ts, xs, vs = ms
        tensions_row(s, U, p, Ts, h, u, e, att, cab)
        quad_pos_vel_row(s, p, xs, vs, cab)
        Tb, xb, vb = as_lanes(s, Ts), as_lanes(s, xs), as_lanes(s, vs)
        for ln in range(cnt):
            b = b0 + ln
            ok = True
            for j in range(S.shape[1]):
                if not np.isfinite(S[b, j]):
                    ok = False
                    break
            for i in range(n):
                if not np.isfinite(Tb[i, ln]):
                    ok = False
            code[b] = 0 if ok else 1                 # tasks.base OK / NON_FINITE
            if ok:
                for i in range(n):
                    T[b, i] = Tb[i, ln]
                    for k in range(3):
                        X[b, i, k] = xb[i, k, ln]
                        V[b, i, k] = vb[i, k, ln]
    return impl


#: The first row of a whole batch, as an int64: a literal ``0`` handed to a compiled callee
#: would compile it once more, for the type ``Literal[int](0)``.
FIRST = np.int64(0)

#: A batch of at most this many systems is stepped row by row (the scalar instantiation
#: of the same equations, bitwise equal; ``rows_only``): cheaper than a block of LANES
#: mostly padding. In a larger batch a last block this small is padded as any other, so
#: the block entries compile no row path (a cost only where B is one or two systems past
#: a multiple of LANES).
ROW_TAIL = 2


@njit(**JIT)
def block_scratch(S, U, P, E, A):
    """The scratch arrays of ``step_range`` for these arrays (allocate once, reuse): the
    block's ``sb, ub, pb, eb, ab, work, h, u, ms`` (``ms`` the measurement's tensions,
    quad positions and velocities)."""
    n = n_quads(P[0])
    D = S.shape[1]
    ms = (np.empty((n, LANES)), np.empty((n, 3, LANES)), np.empty((n, 3, LANES)))
    return (np.empty((D, LANES)), np.empty((n, 4, LANES)), np.empty((P.shape[1], LANES)),
            new_block(E), new_block(A), np.empty((3, D, LANES)), np.empty((n, 3, LANES)),
            np.empty((n, 3, LANES)), ms)


@njit(**JIT)
def row_scratch(S, P):
    """The scratch arrays of ``step_rows``: ``work1`` (4, D), ``h1``, ``u1`` (n, 3) and
    the measurement's ``ms1`` ((n,), (n, 3), (n, 3))."""
    n = n_quads(P[0])
    return (np.empty((4, S.shape[1])), np.empty((n, 3)), np.empty((n, 3)),
            (np.empty(n), np.empty((n, 3)), np.empty((n, 3))))


# ----------------------------------------------------------------------------- the block loop
# One loop over blocks (``step_range``) and rows (``step_rows``) runs every stepper: the plain
# physics and the realism pipeline's control period (``slung_env.realism.kernels``). They
# differ only in where the inputs U and the wrench E of a physics step come from, which a
# **hook** ``hk`` supplies through the five ``hook_*`` functions below, chosen by its type
# at compile time (overloads): None (the plain path) holds U and E as they are; another
# type (the realism models) registers its own overloads. Per block of rows [b0, b0 + cnt):
# ``hook_begin``, then (a block of LANES) ``hook_gather`` with the state and parameters,
# ``calls`` times ``hook_block`` and ``steps`` RK4 steps, and ``hook_end`` after the state
# is scattered back, before the measurement; (a row, ``step_rows``) ``calls`` times ``hook_row``
# and ``steps`` RK4 steps, then the measurement. The hook functions are ``jit.BORROW``
# (called per block and per call, they take no reference of the hook's arrays).
def hook_begin(hk, b0, cnt):
    """Before block [b0, b0 + cnt) (any size, rows or lanes)."""


@overload(hook_begin, jit_options=INNER)
def _hook_begin(hk, b0, cnt):
    if isinstance(hk, types.NoneType):
        return lambda hk, b0, cnt: None


def hook_gather(hk, U, E, ub, eb, b0, cnt, first):
    """Fill the block's inputs ``ub`` and wrench ``eb`` for rows [b0, b0 + cnt) (padded
    with the last row; ``first``: the block of a range, see ``gather``). None: from U and
    E."""


@overload(hook_gather, jit_options=INNER)
def _hook_gather(hk, U, E, ub, eb, b0, cnt, first):
    if not isinstance(hk, types.NoneType):
        return None

    def impl(hk, U, E, ub, eb, b0, cnt, first):
        n = U.shape[1]
        for ln in range(LANES):
            Ur = U[b0 + min(ln, cnt - 1)]
            for i in range(n):
                for k in range(4):
                    ub[i, k, ln] = Ur[i, k]
        gather(E, eb, b0, cnt, first)
    return impl


def hook_block(hk, c, sb, ub, pb, eb, b0, cnt):
    """Before call c's RK4 steps of block ``sb``: its inputs ``ub`` and wrench ``eb``.
    None: nothing (held)."""


@overload(hook_block, jit_options=INNER)
def _hook_block(hk, c, sb, ub, pb, eb, b0, cnt):
    if isinstance(hk, types.NoneType):
        return lambda hk, c, sb, ub, pb, eb, b0, cnt: None


def hook_end(hk, U, ub, eb, b0, cnt):
    """After block [b0, b0 + cnt) is stepped and its state scattered back. None: nothing."""


@overload(hook_end, jit_options=INNER)
def _hook_end(hk, U, ub, eb, b0, cnt):
    if isinstance(hk, types.NoneType):
        return lambda hk, U, ub, eb, b0, cnt: None


def hook_row(hk, b, ln, c, s, Ub, p, e):
    """Before call c's RK4 steps of row b (``ln``-th of its block): its inputs ``Ub`` and
    wrench row ``e`` (``row(E, b)``), state ``s`` and parameters ``p``. None: nothing."""


@overload(hook_row, jit_options=INNER)
def _hook_row(hk, b, ln, c, s, Ub, p, e):
    if isinstance(hk, types.NoneType):
        return lambda hk, b, ln, c, s, Ub, p, e: None


@njit(inline="always", **JIT)
def step_rows(S, U, P, dt, calls, steps, E, A, lo, hi, M, hk, cab, scr1):
    """``step_range`` row by row (the scalar instantiation): rows [lo, hi) as one block of
    the hook (``hook_begin``; with a hook, at most ``LANES`` rows), with the row scratch
    ``scr1`` (``row_scratch``). Inlined into its callers (numba's ``inline``): a layer of
    its own would be compiled again with all it calls, for each of them."""
    work1, h1, u1, ms1 = scr1
    hook_begin(hk, lo, hi - lo)
    for b in range(lo, hi):
        p, e, att = row(P, b), row(E, b), row(A, b)
        for c in range(calls):
            hook_row(hk, b, b - lo, c, S[b], U[b], p, e)
            for _ in range(steps):
                rk4_row(S[b], U[b], p, dt, work1, h1, u1, e, att, cab)
        measure(S[b], U[b], p, e, att, M, S, b, 1, h1, u1, ms1, cab)


@njit(inline="always", **JIT)
def step_range(S, U, P, dt, calls, steps, E, A, lo, hi, M, hk, cab, scr):
    """``calls`` times the hook's inputs and ``steps`` RK4 steps (the plain path: one call
    of every substep) of rows [lo, hi) (block-aligned ``lo``) under hook ``hk`` (see
    above), then ``measure`` (``M`` None: no measurement), for link model ``cab``
    (``RIGID_LINKS`` or ``ANY_LINKS``); ``scr`` from ``block_scratch``. Inlined into its
    callers (numba's ``inline``), as ``step_rows`` is: no two callers share a signature
    (the measurement and the hook differ), so a layer of its own was optimised and emitted
    once more for each, about 1.7 s of a block step's first compile."""
    sb, ub, pb, eb, ab, work, h, u, ms = scr
    first = True
    for b0 in range(lo, hi, LANES):
        cnt = min(LANES, hi - b0)
        hook_begin(hk, b0, cnt)
        gather(S, sb, b0, cnt, True)
        gather(P, pb, b0, cnt, first)
        gather(A, ab, b0, cnt, first)
        hook_gather(hk, U, E, ub, eb, b0, cnt, first)
        first = False
        for c in range(calls):
            hook_block(hk, c, sb, ub, pb, eb, b0, cnt)
            for _ in range(steps):
                rk4_row(sb, ub, pb, dt, work, h, u, eb, ab, cab)
        scatter(S, sb, b0, cnt)
        hook_end(hk, U, ub, eb, b0, cnt)
        measure(sb, ub, pb, eb, ab, M, S, b0, cnt, h, u, ms, cab)


#: One call of every substep (the plain path's ``calls``), an int64 as ``FIRST`` is.
ONE = np.int64(1)


@njit(inline="always", **JIT)
def _step_blocks(S, U, P, dt, substeps, E, A, lo, hi, M, cab):
    """Rows [lo, hi) in blocks (``step_range``), inlined into its callers as
    ``step_rows`` is."""
    step_range(S, U, P, dt, ONE, substeps, E, A, lo, hi, M, None, cab,
               block_scratch(S, U, P, E, A))


# Each batched stepping entry has a ``_rows`` twin that steps row by row only: the same
# bits (``ROW_TAIL``), for callers whose whole batch is at most ``ROW_TAIL`` systems
# (``rows_only``), which then never compile the block instantiation. The entries call
# ``step_rows`` / ``step_range`` directly: every compiled layer between an entry and the
# equations is compiled again with all it calls (LLVM optimises and emits each layer's
# whole call tree).
def rows_only(B: int) -> bool:
    """Whether a batch of B systems takes the ``_rows`` entries."""
    return B <= ROW_TAIL


@inner_jit
def step_measure(lo, hi, args):
    """Step rows [lo, hi) and measure them in the same pass over each block (a row job,
    ``slung_env.batch.run_jobs``): ``args = (S, U, P, dt, substeps, E, A, code, T, X,
    V, cab)``. After ``substeps`` RK4 steps (``step_serial``), ``code[b]`` is 0 where the
    state and its tensions are finite (and then ``T`` (B, n) N, ``X``, ``V`` (B, n, 3) hold
    the tensions and quad positions / velocities), 1 where not (those rows of T, X, V keep
    their last values). ``cab``: ``link_arg`` of the systems' link model. A job is called
    by its compiled runner only (``jit.inner_jit``): from Python, ``batch.run_rows``."""
    S, U, P, dt, substeps, E, A, code, T, X, V, cab = args
    _step_blocks(S, U, P, dt, substeps, E, A, lo, hi, (code, T, X, V), cab)


@inner_jit
def step_measure_rows(lo, hi, args):
    """``step_measure`` row by row (``rows_only``)."""
    S, U, P, dt, substeps, E, A, code, T, X, V, cab = args
    step_rows(S, U, P, dt, ONE, substeps, E, A, lo, hi, (code, T, X, V), None, cab,
              row_scratch(S, P))


@inner_jit
def step_job(lo, hi, args):
    """``substeps`` RK4 steps of dt of rows [lo, hi), inputs held (a row job, called by
    address: ``jit.call_job``): ``args = (S, U, P, dt, substeps, E, A, cab)``. A job of
    its own rather than ``step_measure`` with a measurement of no rows: with the
    measurement's code beside it, the step with attached flags ran 5 % slower (one
    process, alternating rounds)."""
    S, U, P, dt, substeps, E, A, cab = args
    _step_blocks(S, U, P, dt, substeps, E, A, lo, hi, None, cab)


# The block-path stepping entries below run ``step_job``, compiled once per signature,
# through its address: an entry compiles its own few lines, not the equations again (a
# compiled caller that called the job directly would link, optimise and emit the job's
# whole code once more). The one-system entries (``step_serial_rows``, ``step_copy1``) step
# the row path themselves: at B = 1 a call's fixed cost counts.
def _step_args(S, U, P, dt, substeps, E, A, cab) -> tuple:
    return (S, U, P, float(dt), int(substeps), E, A, cab)


@njit(nogil=True, **JIT)
def _call_at(job, lo, hi, args):
    call_job(job, lo, hi, args)


def step_serial(S, U, P, dt, substeps, E=None, A=None, cab=ANY_LINKS):
    """``substeps`` RK4 steps of dt with inputs U (B, n, 4) held, in place on rows of S;
    E (wrench) and A (attached flags) optional (None: absent); ``cab`` the link model
    (``link_arg``; the default reads it from P). In this thread."""
    args = _step_args(S, U, P, dt, substeps, E, A, cab)
    _call_at(job_addresses((step_job,), (args,))[0], FIRST, S.shape[0], args)


@njit(**JIT)
def step_serial_rows(S, U, P, dt, substeps, E=None, A=None, cab=ANY_LINKS):
    """``step_serial`` row by row (``rows_only``): a compiled entry of its own, the B = 1
    path of ``dynamics.advance``, where a call's fixed cost counts."""
    step_rows(S, U, P, dt, ONE, substeps, E, A, FIRST, S.shape[0], None, None, cab,
              row_scratch(S, P))


@njit(**JIT)
def all_finite(a):
    """Whether every entry of the C-contiguous array ``a`` (any shape) is finite."""
    for x in a.ravel():
        if not np.isfinite(x):
            return False
    return True


@njit(**JIT)
def check_step_inputs(s0, f, M):
    """``ValueError`` where the state, the thrusts or the moments of a public ``step`` are
    not finite (one pass over them per call, before any step)."""
    if not all_finite(s0):
        raise ValueError("step: the state must be finite")
    if not all_finite(f):
        raise ValueError("step: f (thrusts, N) must be finite")
    if not all_finite(M):
        raise ValueError("step: M (body moments, N m) must be finite")


@njit(**JIT)
def pack_inputs(f, M):
    """Inputs U (B, n, 4) from thrusts f (B, n) and moments M (B, n, 3)."""
    B, n = f.shape
    U = np.empty((B, n, 4))
    for b in range(B):
        for i in range(n):
            U[b, i, 0] = f[b, i]
            for k in range(3):
                U[b, i, 1 + k] = M[b, i, k]
    return U


@njit(**JIT)
def step_copy1(s0, f, M, P, dt, substeps, cab=ANY_LINKS):
    """``step_copy`` of one unbatched system: s0 (D,), f (n,), M (n, 3); returns the new
    (D,) state (the public ``dynamics.step`` of an unbatched ``SlungState``: a compiled
    entry of its own, where a call's fixed cost counts). Non-finite inputs raise
    ``ValueError`` (``check_step_inputs``)."""
    check_step_inputs(s0, f, M)
    S = s0.copy().reshape((1, s0.shape[0]))
    U = pack_inputs(f.reshape((1, f.shape[0])), M.reshape((1, M.shape[0], 3)))
    step_rows(S, U, P, dt, ONE, substeps, None, None, FIRST, S.shape[0], None, None, cab,
              row_scratch(S, P))
    return S[0]


@njit(**JIT)
def _step_copy_at(job, S0, f, M, P, dt, substeps, cab):
    check_step_inputs(S0, f, M)
    S = S0.copy()
    U = pack_inputs(f, M)
    call_job(job, FIRST, S.shape[0], (S, U, P, dt, substeps, None, None, cab))
    return S


#: (job, P's type fingerprint, cab) -> the job's address for a fresh copy's arguments.
_COPY_JOBS: dict = {}


def _copy_job(job, P, cab) -> int:
    """The address of ``job`` for ``(S, U, P, dt, substeps, None, None, cab)`` with S, U
    the fresh C-contiguous float64 copies ``_step_copy_at`` makes."""
    key = job, compute_fingerprint(P), cab
    address = _COPY_JOBS.get(key)
    if address is None:
        proto = (np.empty((1, 1)), np.empty((1, 1, 1)), P, 0.0, 1, None, None, cab)
        address = _COPY_JOBS[key] = job_address(job, proto)
    return address


def step_copy(S0, f, M, P, dt, substeps, cab=ANY_LINKS):
    """``step_serial`` of a copy of S0 (B, D) with inputs packed from thrusts f (B, n) and
    moments M (B, n, 3) (the public ``dynamics.step`` in one call); returns the copy.
    Non-finite inputs raise ``ValueError`` (``check_step_inputs``)."""
    return _step_copy_at(_copy_job(step_job, P, cab), S0, f, M, P, float(dt),
                         int(substeps), cab)


@njit(parallel=True, **JIT)
def _step_parallel_at(job, S, U, P, dt, substeps, nchunks, E, A, cab):
    nb = (S.shape[0] + LANES - 1) // LANES
    for c in prange(nchunks):
        lo = min(S.shape[0], LANES * ((c * nb) // nchunks))
        hi = min(S.shape[0], LANES * (((c + 1) * nb) // nchunks))
        call_job(job, lo, hi, (S, U, P, dt, substeps, E, A, cab))


def step_parallel(S, U, P, dt, substeps, nchunks, E=None, A=None, cab=ANY_LINKS):
    """Same as ``step_serial``, rows split in ``nchunks`` chunks over numba's threads
    (chunk bounds on whole blocks of LANES systems)."""
    args = _step_args(S, U, P, dt, substeps, E, A, cab)
    _step_parallel_at(job_addresses((step_job,), (args,))[0], *args[:5], int(nchunks),
                      *args[5:])


@njit(**JIT)
def derivatives_batch(S, U, P, dS, E, A, cab=ANY_LINKS):
    n = n_quads(P[0])
    h = np.empty((n, 3))
    u = np.empty((n, 3))
    for b in range(S.shape[0]):
        derivatives_row(S[b], U[b], row(P, b), dS[b], h, u, row(E, b), row(A, b), cab)


@njit(**JIT)
def tensions_batch(S, U, P, T, E, A, cab=ANY_LINKS):
    n = n_quads(P[0])
    h = np.empty((n, 3))
    u = np.empty((n, 3))
    for b in range(S.shape[0]):
        tensions_row(S[b], U[b], row(P, b), T[b], h, u, row(E, b), row(A, b), cab)


@njit(**JIT)
def quad_pos_vel_batch(S, P, X, V, cab=ANY_LINKS):
    for b in range(S.shape[0]):
        quad_pos_vel_row(S[b], row(P, b), X[b], V[b], cab)


@njit(**JIT)
def links_batch(S, P, Q_, W_, cab=ANY_LINKS):
    """``link_row`` of every quad of every row: Q_, W_ (B, n, 3)."""
    for b in range(S.shape[0]):
        p = row(P, b)
        for i in range(n_quads(p)):
            q, w = link_row(S[b], p, i, cab)
            for k in range(3):
                Q_[b, i, k] = q[k]
                W_[b, i, k] = w[k]


@njit(**JIT)
def energy_batch(S, P, out, cab=ANY_LINKS):
    n = n_quads(P[0])
    x = np.empty((n, 3))
    v = np.empty((n, 3))
    for b in range(S.shape[0]):
        out[b] = energy_row(S[b], row(P, b), x, v, cab)
