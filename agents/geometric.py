"""Hierarchical geometric controller: the strong classical baseline.

After T. Lee, K. Sreenath, V. Kumar, "Geometric control of cooperating multiple quadrotor
UAVs with a suspended payload" (CDC 2013) and T. Lee, "Geometric control of quadrotor UAVs
transporting a cable-suspended rigid body" (TCST 2018), for n quadrotors on rigid links
carrying a rigid-body payload, with thrust/moment inputs. Conventions are the simulator's
(``shared/spec/physics.md``): e3 points DOWN (gravity ``+g e3``), ``q_i`` is the unit vector
FROM quad i TO its attachment point, the thrust force is ``u_i = -f_i R_i e3`` and link i
pulls the payload with ``-T_i q_i``.

The chain (evaluated for all B systems and n quads at once with numpy)
---------------------------------------------------------------------
1. **Payload loop** (PD on position, PD on SO(3) for the attitude, with feed-forward)::

       a_c = a_d - kx (x0 - x_d) - kv (v0 - v_d)        (then saturated, see below)
       F_d = m0 (a_c - g e3)                             (inertial; -m0 g e3 at hover)
       M_d = J0 (-kR0 e_R0 - kW0 Omega0) + Omega0 x J0 Omega0     (payload body frame)

   ``e_R0 = vee(R0d^T R0 - R0^T R0d) / 2`` with ``R0d = I`` (the target frame holds the
   yaw). The gains are per unit mass / inertia (accelerations), so they carry over to other
   masses. Gravity compensation of the quads is done by the quads themselves (step 3).
   Saturation: the horizontal part of ``a_c`` is capped at ``max_horizontal_accel`` (so
   the links never tilt far), its vertical part to ``[-max_up_accel, max_down_accel]``
   (e3 down: the links always carry at least ``(1 - max_down_accel / g) m0 g``).
2. **Allocation** (``allocate``): desired link forces ``mu_i`` on the payload (inertial)
   from the wrench map of Lee 2013, in the payload frame ``nu_i = R0^T mu_i``::

       sum_i nu_i = R0^T F_d,    sum_i hat(rho_i) nu_i = M_d,
       P = [I ... I; hat(rho_1) ... hat(rho_n)]  (6 x 3n)

   solved by the minimum-norm solution with **force priority**: ``nu = G_F R0^T F + G_M M``
   with constant matrices ``G_F, G_M`` precomputed from ``rho`` once. Where the wrench is
   feasible (``P`` has rank 6, which needs n >= 3 non-collinear points) this IS the
   minimum-norm solution ``P^+ w`` and reproduces the wrench exactly; where ``P`` is rank
   deficient (n = 2, or collinear points) the force is still exact and the moment is the
   least-squares best within the force's null space (e.g. for n = 2 the moment about the
   line through the two points is unreachable and left to the payload's passive pendulum
   stability). Positivity: min-norm can ask a link to push when the moment command is
   large; with ``min_lift`` the moment part is scaled down (one factor ``s`` in [0, 1] per
   system, force kept) until every link carries at least ``min_lift`` N upwards
   (``-mu_i . e3 >= min_lift``), so every desired link direction ``q_d = -mu/|mu|`` points
   down from its quad. This is the documented behaviour when infeasible: force first, then
   as much moment as keeps the links taut; ``feasible`` is False where even ``s = 0``
   fails (only if ``F`` itself does not point up enough).
   **Tilted links** (``hover_link_tilt_deg > 0``, ``docs/tilted_links.md``): the
   min-norm solution of the hover wrench is ``nu_i = F / n``, vertical links, which would
   pull the spread quads together. The allocation adds, as a constant feed-forward, the
   null-space part of the static tilted link forces, ``nu_N = (I - P^+ P) nu*`` with
   ``nu*_i = -T_i q_i`` (the tilted hover's tensions and directions, payload frame):
   ``P nu_N = 0``, so the wrench is unchanged, and at hover ``nu = nu*`` exactly (the
   links' desired directions are the tilted ones). ``allocate(..., internal=nu_N)``.
3. **Link loop** (PD on S^2 for each link, as in Lee 2013)::

       q_d = -mu_i / |mu_i|,  e_q = q_d x q_i,  e_w = omega_i + hat(q_i)^2 omega_d
       a_i = F_d / m0 + R0 (Omega0 x (Omega0 x rho_i) + dOmega0_d x rho_i)   (attachment
             point's desired acceleration minus g e3)
       u_par  = q q^T (mu_i + m_i a_i) + m_i l_i |omega_i|^2 q_i
       u_perp = m_i l_i q_i x (-kq e_q - kw e_w) + m_i (I - q q^T) a_i
       u_i = u_par + u_perp

   ``u_par`` makes the tension equal the desired one projected on the current link,
   ``-mu_i . q_i`` (it carries the quad's own weight and acceleration too), and ``u_perp``
   turns the link dynamics into ``domega = -kq e_q - kw e_w`` (exactly, in the model).
   ``omega_d`` is the rate of the REFERENCE's link direction ``-(a_d - g e3)/|.|`` (a
   backward difference over one control period, capped at ``max_link_rate_ff``): zero for
   a setpoint, the planned swing for a trajectory. (Differentiating the full ``q_d``, with
   its feedback part, was measured to slow the transients; it is not done.)
4. **Quad attitude loop** (Lee, Leok & McClamroch 2010) tracks ``b3_d = -u_i / |u_i|``
   with the heading ``b1_d`` = the payload x-axis ``R0 e1`` projected onto the plane
   normal to ``b3_d``::

       f_i = -u_i . (R_i e3)
       M_i = J_i (-kR e_R - kW e_W - Omega x R^T R_d Omega_d) + Omega_i x J_i Omega_i,
       e_W = Omega_i - R^T R_d Omega_d

   written in cascade form ``M = J (-kW (Omega - Omega_c) - ...)`` with the rate command
   ``Omega_c = R^T R_d Omega_d - (kR / kW) e_R``, whose feedback part is capped per body
   axis at ``rate_cap_margin * (moment_limit / J_kk) * kW / kR``: below the cap it is
   exactly the PD above; the cap keeps the rate low enough that the saturated moment can
   still brake along the PD's sliding line (without it, kR = 400, the gain from 40 Hz
   on, runs into a growing saturated oscillation with these moment limits).
   ``Omega_d`` is a backward difference of
   ``R_d`` over one control period (zero on the first step after a reset); ``dOmega_d`` is
   neglected. Time-scale separation: attitude 12.5-20 rad/s, links 3.5-5 rad/s, payload
   1.4 rad/s (the first two sized from the control rate, ``GeometricGains.for_rate``).

Saturation (physical): ``f_i`` is clipped to ``[0, thrust_limit]``; the roll/pitch moment
pair is scaled down together (direction kept) so both are within ``moment_limits[:2]``,
and the yaw moment is clipped to ``moment_limits[2]`` on its own (roll/pitch have
priority: yaw never takes from them, it has its own limit). Non-finite states (a
terminated system the evaluation keeps stepping) get the hover action, so the env never
sees a non-finite action.

Simplifications (vs the papers): no integral terms (the model is exact); ``domega_d`` and
``dOmega_d`` neglected, ``omega_d`` / ``Omega_d`` by finite differences (so the controller
keeps one step of history per system; ``reset`` clears it, and a jump in ``task.t`` is
detected); the attachment-point acceleration uses the DESIRED payload acceleration; the
payload attitude setpoint is the identity (the target frame); tension positivity is
enforced by scaling the moment command, not by a QP; there is no explicit quad collision
avoidance (the layout's spacing and the link loop keep the quads apart).

Targets: the task's per-system target ``task.target`` (B, 3) by default (the config's
target for ``hover``; a task may draw or move it), a fixed setpoint (``set_setpoint``, e.g.
a step) or a trajectory ``trajectory(t) -> (x_d, v_d, a_d)`` with ``t`` the time since
reset in seconds (a float; called once per distinct time in the batch), each a (3,) array
(inertial, m, m/s, m/s^2). The env's reward and termination measure the error from
``task.target``.

Tasks the controller reads by itself (no constructor arguments):

* a moving reference (``track``: ``task.ref_vel``, ``task.ref_acc``, ``task.ref_yaw``,
  ``task.ref_yaw_rate``, with ``task.target`` the reference position now) is tracked with
  its velocity and acceleration as feed-forward (and the reference's link swing, as for a
  ``trajectory``), and the payload attitude set-point becomes ``R0d = Rz(psi)`` with the
  yaw rate fed forward (``_yaw_tracking``);
* a failure (``engine_out``: ``task.health``, ``task.failure_mode``) re-solves the
  allocation of the failed systems over their surviving quads (``_failure_allocation``):
  a dead quad's predicted link force is carried by the others, a released quad is
  absent, a partial one gets a share weighted by its spare lift, and tension positivity
  is kept by an active set (a failure's moment must be balanced, not scaled away). The
  failed quad is commanded nothing.

Tasks without these attributes (``hover`` and its family) take exactly the code path of
before, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Optional

import numpy as np

from slung_env.actions import physical_to_normalized
from slung_env.physics.dynamics import SlungState

from .base import Policy

E3 = np.array([0.0, 0.0, 1.0])


# ----------------------------------------------------------------------------- gains
#: The gains ``GeometricGains.for_rate`` sizes from the control rate where they are None.
RATE_SIZED_GAINS = ("kq", "kw", "kR", "kW")
#: Control rates (Hz) the link and attitude loops were tuned at, and their natural
#: frequencies there (rad/s, zeta 0.9); ``for_rate`` interpolates linearly in between and
#: keeps the last beyond (docs/geometric.md, ``experiments/geometric_rates.py``).
RATE_ANCHORS_HZ = (0.0, 25.0, 40.0)
LINK_OMEGA_AT_ANCHORS = (0.0, 3.5, 5.0)
ATTITUDE_OMEGA_AT_ANCHORS = (0.0, 12.5, 20.0)


@dataclass(frozen=True)
class GeometricGains:
    """Gains of the hierarchical geometric controller (tuned for the paper's example).

    All per unit mass or inertia (accelerations per error), so they carry across masses:

    * payload position ``kx`` (1/s^2), ``kv`` (1/s): omega_n ~ 1.4 rad/s, zeta ~ 0.9;
    * payload attitude ``kR0`` (1/s^2), ``kW0`` (1/s);
    * link direction ``kq`` (1/s^2), ``kw`` (1/s) and quad attitude ``kR`` (1/s^2),
      ``kW`` (1/s): ``None`` (the default) sizes them from the control rate
      (``for_rate``): zeta = 0.9 and omega_n 3.5 rad/s (links) and 12.5 rad/s (attitude)
      at the default 25 Hz (kq 12.25, kw 6.3, kR 156.25, kW 22.5), 5 and 20 rad/s from
      40 Hz on (kq 25, kw 9, kR 400, kW 36, the 100 Hz defaults of old), linear in the
      rate in between and below: the zero-order hold of each action for a control period
      limits the bandwidth (the 40 Hz gains lose the hover at 25 Hz; docs/geometric.md).
      A number given here is used as it is, at any rate.

    Saturations: ``max_horizontal_accel`` (m/s^2) on the commanded payload acceleration,
    ``max_up_accel`` / ``max_down_accel`` (m/s^2; up = -e3), ``min_lift_ratio`` (fraction of
    the equal share ``m0 g / n`` of the payload weight that every link must at least carry
    upward; the allocation scales the moment command to keep it), ``rate_cap_margin``
    (fraction of the moment-limited angular acceleration the attitude rate command is
    sized for; 0 disables the cap).

    Feed-forwards and options: ``rate_feedforward`` (Omega_d of the quad attitude by a
    backward difference of R_d), ``link_feedforward`` (omega_d of the reference's link
    direction, trajectories only), ``max_link_rate_ff`` (rad/s cap on it),
    ``force_priority`` (allocation: force exact first; False: plain P^+; the same where P
    has rank 6).
    """

    kx: float = 2.0
    kv: float = 2.6
    kR0: float = 4.0
    kW0: float = 3.5
    kq: Optional[float] = None
    kw: Optional[float] = None
    kR: Optional[float] = None
    kW: Optional[float] = None
    max_horizontal_accel: float = 3.0
    max_up_accel: float = 4.0
    max_down_accel: float = 4.0
    min_lift_ratio: float = 0.2
    rate_feedforward: bool = True
    link_feedforward: bool = True
    max_link_rate_ff: float = 2.0
    force_priority: bool = True
    rate_cap_margin: float = 0.8
    #: integral of the payload position error (1/s^3; 0 = off, the default) and the cap
    #: on the integrated error (m s per axis); for unmodelled forces (wind, mass errors)
    ki: float = 0.0
    max_integral: float = 2.0
    #: integral of the payload attitude error (1/s^3; 0 = off): for unmodelled torques (CoM
    #: offset, unequal thrust coefficients); capped at ``max_integral`` rad s per axis
    ki_att: float = 0.0

    def __post_init__(self):
        for name, v in self.__dict__.items():
            if v is None and name in RATE_SIZED_GAINS:
                continue
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"GeometricGains.{name} must be a finite number >= 0, got {v!r}")
        if self.max_down_accel >= 9.81:
            raise ValueError("GeometricGains.max_down_accel must be below g (the links must "
                             f"keep carrying the payload), got {self.max_down_accel!r}")

    def for_rate(self, control_hz: float) -> "GeometricGains":
        """These gains with every ``None`` of ``kq, kw, kR, kW`` sized for ``control_hz``
        (actions per second; see the class docstring): the link and attitude loops'
        natural frequencies interpolated between the tuned rates (``RATE_ANCHORS_HZ``)."""
        if not (np.isfinite(control_hz) and control_hz > 0):
            raise ValueError(f"control_hz must be a finite number > 0, got {control_hz!r}")
        hz = float(control_hz)
        w_link = float(np.interp(hz, RATE_ANCHORS_HZ, LINK_OMEGA_AT_ANCHORS))
        w_att = float(np.interp(hz, RATE_ANCHORS_HZ, ATTITUDE_OMEGA_AT_ANCHORS))
        sized = {"kq": w_link ** 2, "kw": 2 * 0.9 * w_link,
                 "kR": w_att ** 2, "kW": 2 * 0.9 * w_att}
        return replace(self, **{k: v for k, v in sized.items() if getattr(self, k) is None})


# ----------------------------------------------------------------------------- SO(3) helpers
def hat(v: np.ndarray) -> np.ndarray:
    """hat(v) w = v x w, batched over leading axes."""
    v = np.asarray(v, dtype=np.float64)
    H = np.zeros(v.shape[:-1] + (3, 3))
    H[..., 0, 1], H[..., 0, 2] = -v[..., 2], v[..., 1]
    H[..., 1, 0], H[..., 1, 2] = v[..., 2], -v[..., 0]
    H[..., 2, 0], H[..., 2, 1] = -v[..., 1], v[..., 0]
    return H


def vee(H: np.ndarray) -> np.ndarray:
    return np.stack([H[..., 2, 1], H[..., 0, 2], H[..., 1, 0]], axis=-1)


def _attitude_error(R: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    """e_R = vee(Rd^T R - R^T Rd) / 2."""
    E = np.swapaxes(Rd, -1, -2) @ R
    return 0.5 * vee(E - np.swapaxes(E, -1, -2))


# ----------------------------------------------------------------------------- allocation
@dataclass(frozen=True)
class Allocation:
    """Result of ``allocate``: link forces ``mu`` (..., n, 3) on the payload (inertial, N),
    ``tensions`` |mu_i| (N; the tension of link i once aligned with ``q_d``), ``lift``
    ``-mu_i . e3`` (N), the moment scale ``scale`` (...,) in [0, 1] applied to keep every
    lift >= min_lift (1 where no scaling was needed), and ``feasible`` (...,): every lift
    >= min_lift after scaling (without ``min_lift``: every lift > 0)."""

    mu: np.ndarray
    tensions: np.ndarray
    lift: np.ndarray
    scale: np.ndarray
    feasible: np.ndarray


def allocation_matrix(rho: np.ndarray) -> np.ndarray:
    """P = [I ... I; hat(rho_1) ... hat(rho_n)] (6 x 3n): payload-frame wrench of the
    payload-frame link forces ``nu`` stacked as (3n,)."""
    rho = np.asarray(rho, dtype=np.float64)
    n = rho.shape[0]
    P = np.zeros((6, 3 * n))
    for i in range(n):
        P[0:3, 3 * i:3 * i + 3] = np.eye(3)
        P[3:6, 3 * i:3 * i + 3] = hat(rho[i])
    return P


def allocation_gains(rho: np.ndarray, rcond: float = 1e-10, force_priority: bool = True):
    """Constant matrices ``G_F, G_M`` (3n x 3 each) with ``nu = G_F F_b + G_M M``: the
    minimum-norm solution of ``P nu = (F_b, M)`` with the force equations given priority
    (exact always; the moment in the least-squares sense within their null space).
    ``force_priority=False``: plain ``P^+`` (the same where P has rank 6)."""
    P = allocation_matrix(rho)
    if not force_priority:
        Pp = np.linalg.pinv(P, rcond=rcond)
        return Pp[:, :3], Pp[:, 3:]
    PF, PM = P[:3], P[3:]
    AF = np.linalg.pinv(PF, rcond=rcond)                     # (1/n) [I; ...; I]
    N = np.eye(P.shape[1]) - AF @ PF                         # null-space projector of PF
    BM = np.linalg.pinv(PM @ N, rcond=rcond)
    BM = N @ BM
    GF = AF - BM @ PM @ AF
    return GF, BM


def internal_forces(rho, nu) -> np.ndarray:
    """The null-space part ``(I - P^+ P) nu`` (n, 3) of payload-frame link forces ``nu``
    (n, 3): the internal forces, which add no wrench (``P`` = ``allocation_matrix``)."""
    P = allocation_matrix(rho)
    v = np.asarray(nu, dtype=np.float64).reshape(-1)
    return (v - np.linalg.pinv(P) @ (P @ v)).reshape(-1, 3)


def tilted_internal_forces(params, link_tilt: float) -> Optional[np.ndarray]:
    """The allocation's feed-forward for links tilted by ``link_tilt`` (rad): the internal
    part of the static tilted link forces ``-T_i q_i`` (payload frame, R0 = I); None for
    vertical links."""
    if not link_tilt:
        return None
    from slung_env.physics.dynamics import hover_state, hover_tensions

    q = hover_state(params.replace(link_model="rigid"), link_tilt=link_tilt).q
    T = hover_tensions(params, link_tilt=link_tilt)
    return internal_forces(params.rho, -T[:, None] * q)


def allocate(rho, R0, F, M, min_lift: Optional[float] = None, gains=None,
             internal=None) -> Allocation:
    """Desired link forces on the payload from the desired payload wrench.

    ``rho`` (n, 3) attachment points (payload frame), ``R0`` (..., 3, 3) payload attitude,
    ``F`` (..., 3) total link force on the payload (INERTIAL, N), ``M`` (..., 3) moment
    about its centre of mass (PAYLOAD frame, N m). Returns an ``Allocation`` whose ``mu``
    satisfies ``sum mu_i = F`` and ``sum hat(rho_i) R0^T mu_i = M`` exactly where the
    wrench is reachable (rank-6 P; see the module docstring for the other cases).

    ``min_lift`` (N): if given, the moment command is scaled by the largest ``s`` in
    [0, 1] keeping ``-mu_i . e3 >= min_lift`` for every link (force kept exact).
    ``gains``: precomputed ``allocation_gains(rho)`` (for speed). ``internal`` (n, 3):
    payload-frame internal forces (``internal_forces``: no wrench) added to the force part,
    e.g. the spread of tilted links (``tilted_internal_forces``).
    """
    rho = np.asarray(rho, dtype=np.float64)
    n = rho.shape[0]
    GF, GM = allocation_gains(rho) if gains is None else gains
    R0 = np.asarray(R0, dtype=np.float64)
    F = np.asarray(F, dtype=np.float64)
    M = np.asarray(M, dtype=np.float64)
    Fb = np.einsum("...ji,...j->...i", R0, F)                # R0^T F
    nuF = (Fb @ GF.T).reshape(Fb.shape[:-1] + (n, 3))
    if internal is not None:
        nuF = nuF + internal
    nuM = (M @ GM.T).reshape(M.shape[:-1] + (n, 3))
    muF = np.einsum("...ij,...nj->...ni", R0, nuF)
    muM = np.einsum("...ij,...nj->...ni", R0, nuM)
    liftF, liftM = -muF[..., 2], -muM[..., 2]
    batch = np.broadcast_shapes(liftF.shape[:-1], liftM.shape[:-1])
    scale = np.ones(batch)
    if min_lift is not None:
        # lift(s) = liftF + s liftM >= min_lift; binding where liftM < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            lim = np.where(liftM < 0, (liftF - min_lift) / np.where(liftM < 0, -liftM, 1.0),
                           np.inf)
        scale = np.clip(np.min(lim, axis=-1), 0.0, 1.0)
    mu = muF + scale[..., None, None] * muM
    lift = -mu[..., 2]
    if min_lift is None:
        feasible = np.all(lift > 0.0, axis=-1)
    else:
        feasible = np.all(lift >= min_lift - 1e-12 * (1.0 + abs(min_lift)), axis=-1)
    return Allocation(mu, np.linalg.norm(mu, axis=-1), lift, scale, feasible)


# ----------------------------------------------------------------------------- failures
# The failure-aware path. A task with a failure (``engine_out``) exposes
# ``health`` (B, n): 1 healthy, 0 dead or released, a fraction for a partial failure, from
# the failure step on; ``failure_mode``; and ``attached``. Only systems with a failure are
# re-allocated, so every other system (and every task without failures) is computed
# by the plain path, bit for bit.
def failure_of(task):
    """``(rows, health)`` of the systems of ``task`` that have a failed quad now (rows a
    (B,) mask), or None (no failure anywhere, or a task without failures)."""
    health = getattr(task, "health", None)
    if health is None:
        return None
    rows = np.any(health < 1.0, axis=1)
    if not np.any(rows):
        return None
    return rows, health


def weighted_allocation_gains(rho, weights, rcond: float = 1e-10, force_priority: bool = True):
    """``allocation_gains`` with per-quad weights ``w_i >= 0``: the link forces minimise
    ``sum |nu_i|^2 / w_i`` (the same two-stage force-priority solution), so a quad of
    weight 0 is given no force and a weaker one a share proportional to its weight
    (``nu = S (P S)^+ w`` with ``S = diag(sqrt w_i) (x) I_3``)."""
    w = np.sqrt(np.maximum(np.asarray(weights, dtype=np.float64), 0.0))
    Sd = np.repeat(w, 3)
    P = allocation_matrix(rho) * Sd[None, :]
    if not force_priority:
        Pp = np.linalg.pinv(P, rcond=rcond)
        return Sd[:, None] * Pp[:, :3], Sd[:, None] * Pp[:, 3:]
    PF, PM = P[:3], P[3:]
    AF = np.linalg.pinv(PF, rcond=rcond)
    N = np.eye(P.shape[1]) - AF @ PF
    BM = N @ np.linalg.pinv(PM @ N, rcond=rcond)
    GF = AF - BM @ PM @ AF
    return Sd[:, None] * GF, Sd[:, None] * BM


def failure_weights(task, health: np.ndarray, c: dict) -> np.ndarray:
    """Allocation weights (B, n) from the health flags: 0 for a dead or released quad; for
    a partial one its spare lift ``h f_max - m g`` over a healthy quad's ``f_max - m g``."""
    fmax = float(task.config.thrust_limit)
    wg = c["m"] * c["g"]
    spare = np.clip((health * fmax - wg[None]) / (fmax - wg[None]), 0.0, 1.0)
    return np.where(health >= 1.0, 1.0, np.where(health <= 0.0, 0.0, spare))


def _failure_allocation(ctrl, task, c, failure, R0, Fd, Md, al):
    """The allocation of the failed systems, re-solved over their surviving quads: the
    dead quad's link force ``-T_k q_k`` (T_k predicted from the state at the desired
    payload motion: no thrust, its weight, swing and the payload's acceleration) is
    carried by the others (force and moment), a released quad is absent, a partial one
    gets its weighted share (``failure_weights``). Tension positivity by an active set
    instead of moment scaling (a failure's moment must be balanced, not dropped): a
    survivor whose lift would fall below ``min_lift`` is fixed at ``min_lift`` (upward)
    and the rest re-solved, until all lifts are >= ``min_lift``; only if fewer than 3
    quads stay free does it fall back to ``allocate``'s moment scaling. Returns
    ``(Allocation, off)`` with ``off`` (B, n) the quads to command nothing (dead or
    released)."""
    rows, health = failure
    B, n = health.shape
    W = failure_weights(task, health, c)
    off = np.zeros((B, n), dtype=bool)
    off[rows] = health[rows] <= 0.0
    mu, scale = al.mu.copy(), al.scale.copy()
    modes = getattr(task, "failure_modes", None)        # (B,): per system ("either")
    if modes is None:
        modes = np.full(B, getattr(task, "failure_mode", "dead_weight"), dtype=object)
    q, w_links = _links_seen(task, task.S)
    rho, lmin = c["rho"], c["min_lift"]
    cache = ctrl._cache.setdefault("failure_gains", {})

    def gains_for(w):
        key = w.tobytes()
        gn = cache.get(key)
        if gn is None:
            gn = cache[key] = weighted_allocation_gains(
                rho, w, force_priority=ctrl.gains.force_priority)
        return gn

    up = -lmin * E3
    for b in np.flatnonzero(rows):
        F, M = Fd[b].copy(), Md[b].copy()
        if modes[b] == "dead_weight":
            st = SlungState.from_array(task.S[b])
            for k in np.flatnonzero(off[b]):
                # the dead link's tension with no thrust, at the desired payload motion:
                # T_k = m_k q_k . (F_d / m0 + R0 Omega0 x (Omega0 x rho_k)) + m_k l_k |w_k|^2
                acc = Fd[b] / c["m0"] + R0[b] @ np.cross(st.Omega0, np.cross(st.Omega0, rho[k]))
                wk = w_links[b, k]
                Tk = c["m"][k] * (q[b, k] @ acc) + c["m"][k] * c["l"][k] * (wk @ wk)
                Fk = -Tk * q[b, k]                                   # on the payload
                F -= Fk
                M -= np.cross(rho[k], R0[b].T @ Fk)
        w = W[b].copy()
        fixed = np.zeros(n, dtype=bool)
        m_b, s_b = None, 1.0
        for _ in range(n):
            Ff = F - up * fixed.sum()
            Mf = M - np.cross(rho[fixed], R0[b].T @ up).sum(axis=0)
            a = allocate(rho, R0[b], Ff, Mf, gains=gains_for(w))
            free = w > 0
            low = free & (a.lift < lmin)
            if not low.any():
                m_b = a.mu.copy()
                m_b[fixed] = up
                break
            if free.sum() - low.sum() < 3:
                break
            worst = np.flatnonzero(low)[np.argmin(a.lift[low])]
            fixed[worst], w[worst] = True, 0.0
        if m_b is None:                                             # fallback: moment scaling
            a = allocate(rho, R0[b], F, M, min_lift=lmin, gains=gains_for(W[b]))
            m_b, s_b = a.mu.copy(), float(a.scale)
        m_b[off[b]] = up                                            # placeholder: not commanded
        mu[b], scale[b] = m_b, s_b
    return Allocation(mu, np.linalg.norm(mu, axis=-1), -mu[..., 2], scale, al.feasible), off


# ----------------------------------------------------------------------------- task references
# A task with a moving reference (``track``) exposes ``target`` (the reference position at
# the current time), ``ref_vel``, ``ref_acc`` (B, 3) and ``ref_yaw``, ``ref_yaw_rate`` (B,).
# The controller then tracks it with feed-forward (reference velocity and acceleration, the
# reference's link swing, the yaw rate); tasks without one are untouched.
def task_reference(task):
    """(x_d, v_d, a_d, ...) of a task with a moving reference, or None."""
    if getattr(task, "ref_acc", None) is None:
        return None
    return task.target, task.ref_vel, task.ref_acc


def task_yaw_reference(task):
    """(psi, dpsi) (B,) of a task with a yaw reference, or None."""
    if getattr(task, "ref_yaw", None) is None:
        return None
    return task.ref_yaw, task.ref_yaw_rate


def _yaw_tracking(k, R0, Om0, psi, dpsi):
    """The payload angular acceleration command for ``R0d = Rz(psi)``, ``Omega0d = dpsi e3``
    (body of R0d): ``-kR0 e_R - kW0 (Omega0 - R0^T R0d Omega0d)``."""
    c, s = np.cos(psi), np.sin(psi)
    Rd = np.zeros(R0.shape)
    Rd[:, 0, 0], Rd[:, 0, 1], Rd[:, 1, 0], Rd[:, 1, 1], Rd[:, 2, 2] = c, -s, s, c, 1.0
    eR0 = _attitude_error(R0, Rd)
    Omd = np.zeros((R0.shape[0], 3))
    Omd[:, 2] = dpsi
    Omd_b = np.einsum("bji,bjk,bk->bi", R0, Rd, Omd)            # R0^T R0d Omega0d
    return -k.kR0 * eR0 - k.kW0 * (Om0 - Omd_b)


# ----------------------------------------------------------------------------- controller
class GeometricController(Policy):
    """Hierarchical geometric controller for the hover family of tasks (see the module
    docstring).

    ``GeometricController(config, gains=None, setpoint=None, trajectory=None)``: ``gains``
    None picks the gains that fit ``config`` (``realistic_gains()`` where a realism model is
    on, else the defaults), sized for its control rate;
    ``setpoint`` (3,) or (B, 3) payload position (m, inertial; default: the task's
    per-system ``task.target``, which a task may draw or move),
    ``trajectory(t) -> (x_d, v_d, a_d)`` overrides it (t in s since reset).
    ``act_task(task)`` returns (B, n, 4) actions in ``task.config.action_mode``;
    ``physical_inputs(task)`` the saturated physical ``(f, M1, M2, M3)``.
    """

    name = "geometric"

    def __init__(self, config, gains: Optional[GeometricGains] = None, setpoint=None,
                 trajectory: Optional[Callable] = None):
        self.config = config
        if gains is None:           # the gains that fit the config: with realism, the tuned set
            realism = getattr(config, "realism", None)
            tuned = realism is not None and realism.active
            gains = realistic_gains() if tuned else GeometricGains()
        given = gains
        if not isinstance(given, GeometricGains):
            raise TypeError(f"gains must be a GeometricGains, got {type(given).__name__}")
        self._given = given
        #: the gains in use, sized for the control rate (``GeometricGains.for_rate``)
        self.gains = given.for_rate(config.control_hz)
        self.trajectory = trajectory
        self.setpoint = None
        if setpoint is not None:
            self.set_setpoint(setpoint)
        self._cache = {}
        self._mem = None

    # ------------------------------------------------------------------ targets
    def set_setpoint(self, x) -> None:
        """Move the payload position setpoint (m, inertial; (3,) or (B, 3))."""
        x = np.array(x, dtype=np.float64)
        if x.shape[-1:] != (3,) or x.ndim > 2 or not np.all(np.isfinite(x)):
            raise ValueError(f"setpoint must be 3 finite numbers (or (B, 3)), got {x!r}")
        self.setpoint = x

    def reference(self, task):
        """(x_d, v_d, a_d), each (B, 3), at the task's current times."""
        B = task.B
        if self.trajectory is None and self.setpoint is None:
            ref = task_reference(task)
            if ref is not None:
                return ref[:3]
        if self.trajectory is None:
            xd = task.target if self.setpoint is None else np.broadcast_to(self.setpoint, (B, 3))
            return xd, np.zeros((B, 3)), np.zeros((B, 3))
        t = np.asarray(task.t) / task.config.control_hz
        xd, vd, ad = (np.empty((B, 3)) for _ in range(3))
        for tt in np.unique(t):
            rows = t == tt
            x, v, a = self.trajectory(float(tt))
            xd[rows], vd[rows], ad[rows] = x, v, a
        return xd, vd, ad

    # ------------------------------------------------------------------ constants
    def _constants(self, task):
        key = (id(task.params), id(task.config))
        c = self._cache.get(key)
        if c is None or c["params"] is not task.params or c["config"] is not task.config:
            p = task.params
            self.gains = self._given.for_rate(task.config.control_hz)
            c = {"params": p, "config": task.config, "rho": np.array(p.rho),
                 "m": np.array(p.m), "l": np.array(p.l), "J": np.array(p.J),
                 "J0": np.array(p.J0), "J0inv": np.linalg.inv(p.J0), "m0": float(p.m0),
                 "g": float(p.g),
                 "alloc": allocation_gains(p.rho, force_priority=self.gains.force_priority),
                 "internal": tilted_internal_forces(p, task.config.system.link_tilt),
                 "min_lift": self.gains.min_lift_ratio * p.m0 * p.g / p.n}
            k = self.gains
            if k.rate_cap_margin > 0 and k.kR > 0:
                # largest angular acceleration per body axis at the moment limits
                lim = getattr(task.action_map, "controller_moment_limits", None)
                lim = task.config.moment_limits if lim is None else lim
                acc = np.asarray(lim) / np.diagonal(p.J, axis1=1, axis2=2)
                c["rate_cap"] = (k.rate_cap_margin * acc * k.kW / k.kR)[None]   # (1, n, 3)
            else:
                c["rate_cap"] = None
            self._cache = {key: c}
        return c

    # ------------------------------------------------------------------ the chain
    def physical_inputs(self, task) -> np.ndarray:
        """Saturated physical inputs (B, n, 4): ``(f, M1, M2, M3)`` in N and N m."""
        with np.errstate(all="ignore"):                # non-finite rows are replaced below
            return self._physical_inputs(task)

    def _physical_inputs(self, task) -> np.ndarray:
        c = self._constants(task)
        k = self.gains
        cfg = task.config
        st = SlungState.from_array(_state_seen(task))
        B, n = task.B, c["rho"].shape[0]
        m0, g, J0, rho = c["m0"], c["g"], c["J0"], c["rho"]
        m, l = c["m"][None, :, None], c["l"][None, :, None]
        x0, v0, R0, Om0 = st.x0, st.v0, st.R0, st.Omega0
        q, w = _links_seen(task, st.data)
        R, Om = st.R, st.Omega

        # 1. payload loop
        xd, vd, ad = self.reference(task)
        a_c = ad - k.kx * (x0 - xd) - k.kv * (v0 - vd)
        if k.ki > 0:
            a_c -= k.ki * self._integral(task, x0 - xd, "x")
        ah = np.linalg.norm(a_c[:, :2], axis=1, keepdims=True)
        a_c[:, :2] *= np.minimum(1.0, k.max_horizontal_accel / np.maximum(ah, 1e-12))
        a_c[:, 2] = np.clip(a_c[:, 2], -k.max_up_accel, k.max_down_accel)
        Fd = m0 * (a_c - g * E3)
        yaw = task_yaw_reference(task) if self.trajectory is None and self.setpoint is None else None
        if yaw is None:
            eR0 = vee(R0 - np.swapaxes(R0, 1, 2)) * 0.5            # R0d = I
            dOm0d = -k.kR0 * eR0 - k.kW0 * Om0
            if k.ki_att > 0:
                dOm0d = dOm0d - k.ki_att * self._integral(task, eR0, "R0")
        else:                                                     # R0d = Rz(psi), task's yaw
            dOm0d = _yaw_tracking(k, R0, Om0, *yaw)
        Md = dOm0d @ J0.T + np.cross(Om0, Om0 @ J0.T)

        # 2. allocation
        al = allocate(rho, R0, Fd, Md, min_lift=c["min_lift"], gains=c["alloc"],
                      internal=c["internal"])
        failure = failure_of(task)
        if failure is not None:               # re-solved over the survivors, failed rows only
            al, off = _failure_allocation(self, task, c, failure, R0, Fd, Md, al)
        mu = al.mu
        # the payload angular acceleration the allocated (possibly scaled) moment gives
        dOm0d = (al.scale[:, None] * Md - np.cross(Om0, Om0 @ J0.T)) @ c["J0inv"].T

        # 3. link loop
        qd = -mu / np.linalg.norm(mu, axis=-1, keepdims=True)
        rot = np.cross(Om0[:, None, :], np.cross(Om0[:, None, :], rho[None]))
        rot += np.cross(dOm0d[:, None, :], rho[None])
        a_i = Fd[:, None, :] / m0 + np.einsum("bij,bnj->bni", R0, rot)
        eq = np.cross(qd, q)
        if k.link_feedforward and (self.trajectory is not None or task_reference(task) is not None):
            # the reference's own link direction (no feedback): its rate, for every link
            qref = -(ad - g * E3)
            qref /= np.linalg.norm(qref, axis=-1, keepdims=True)
            wd = np.broadcast_to(self._desired_link_rate(task, qref)[:, None, :], (B, n, 3))
        else:
            wd = np.zeros((B, n, 3))
        ew = w - (wd - q * np.sum(q * wd, axis=-1, keepdims=True))   # w + hat(q)^2 w_d
        qpar = np.sum(q * (mu + m * a_i), axis=-1, keepdims=True)
        w2 = np.sum(w * w, axis=-1, keepdims=True)
        u_par = q * (qpar + m * l * w2)
        a_perp = a_i - q * np.sum(q * a_i, axis=-1, keepdims=True)
        u_perp = m * l * np.cross(q, -k.kq * eq - k.kw * ew) + m * a_perp
        u = u_par + u_perp

        # 4. quad attitude loop
        un = np.linalg.norm(u, axis=-1, keepdims=True)
        b3 = -u / np.maximum(un, 1e-9)
        b3 = np.where(un > 1e-9, b3, -E3)                       # no thrust asked: level
        c1 = np.broadcast_to(R0[:, None, :, 0], (B, n, 3))       # payload x-axis
        b2 = np.cross(b3, c1)
        b2n = np.linalg.norm(b2, axis=-1, keepdims=True)
        b2 = b2 / np.maximum(b2n, 1e-12)
        bad = b2n[..., 0] <= 1e-3
        if np.any(bad):                     # heading degenerate (b3 along R0 e1): use e2
            e2 = np.array([0.0, 1.0, 0.0])
            alt = e2 - b3[bad] * (b3[bad] @ e2)[:, None]
            b2[bad] = alt / np.linalg.norm(alt, axis=-1, keepdims=True)
        b1 = np.cross(b2, b3)
        Rd = np.stack([b1, b2, b3], axis=-1)
        eR = _attitude_error(R, Rd)
        Omd = (self._desired_attitude_rate(task, Rd) if k.rate_feedforward
               else np.zeros((B, n, 3)))
        RtRd = np.swapaxes(R, -1, -2) @ Rd
        Omd_b = np.einsum("bnij,bnj->bni", RtRd, Omd)           # R^T Rd Omega_d
        # PD on SO(3) in cascade form: a rate command Omega_c = R^T Rd Omega_d
        # - (kR / kW) e_R, capped per axis at c["rate_cap"] so that the moment limits can
        # always brake it along the PD's sliding line (identical to the PD unsaturated)
        corr = (k.kR / max(k.kW, 1e-12)) * eR
        if c["rate_cap"] is not None:
            corr = np.clip(corr, -c["rate_cap"], c["rate_cap"])
        eW = Om - Omd_b + corr
        self._rate_cmd = Omd_b - corr          # the body-rate command (``ctbr`` mode)
        self._Rd = Rd                          # the attitude setpoint (``ctatt`` mode)
        JOm = np.einsum("nij,bnj->bni", c["J"], Om)
        Mq = (np.einsum("nij,bnj->bni", c["J"], -k.kW * eW - np.cross(Om, Omd_b))
              + np.cross(Om, JOm))
        f = -np.sum(u * R[..., :, 2], axis=-1)

        # saturation
        out = np.empty((B, n, 4))
        out[..., 0] = np.clip(f, 0.0, cfg.thrust_limit)
        lim = cfg.moment_limits
        rp = np.max(np.abs(Mq[..., :2]) / lim[:2], axis=-1, keepdims=True)
        out[..., 1:3] = Mq[..., :2] / np.maximum(rp, 1.0)
        out[..., 3] = np.clip(Mq[..., 2], -lim[2], lim[2])
        if failure is not None:
            out[off] = 0.0                    # dead / released quads: nothing to command
        bad = ~np.all(np.isfinite(out), axis=(1, 2))
        if np.any(bad):
            out[bad] = 0.0
            out[bad, :, 0] = cfg.hover_thrusts
        return out

    def _previous(self, task, name: str, value: np.ndarray):
        """The value of ``name`` one control period ago and a (B,) mask of the systems where
        it exists (not on the first step after a reset). Remembers ``value`` for the next
        step; calling it twice in one step is safe (the history is keyed on ``task.t``)."""
        B = value.shape[0]
        t = np.asarray(task.t, dtype=np.int64)
        if self._mem is None or self._mem["task"] is not task:
            self._mem = {"task": task}
        mem = self._mem.get(name)
        if mem is None or mem["x"].shape != value.shape:
            mem = self._mem[name] = {"t": np.full(B, -10), "x": value.copy(),
                                     "t_prev": np.full(B, -10), "x_prev": value.copy()}
        new = mem["t"] != t
        mem["t_prev"][new] = mem["t"][new]
        mem["x_prev"][new] = mem["x"][new]
        mem["t"][new] = t[new]
        mem["x"][new] = value[new]
        ok = (mem["t_prev"] == t - 1) & np.all(np.isfinite(mem["x_prev"].reshape(B, -1)), axis=1)
        return mem["x_prev"], ok

    def _desired_attitude_rate(self, task, Rd: np.ndarray) -> np.ndarray:
        """Omega_d (B, n, 3, body of Rd) by a backward difference of R_d over one period."""
        prev, ok = self._previous(task, "Rd", Rd)
        E = np.swapaxes(prev, -1, -2) @ Rd
        Omd = 0.5 * vee(E - np.swapaxes(E, -1, -2)) * task.config.control_hz
        Omd[~ok] = 0.0
        return Omd

    def _desired_link_rate(self, task, qd: np.ndarray) -> np.ndarray:
        """omega_d = q_d x dq_d/dt by a backward difference of q_d (any leading shape B)."""
        prev, ok = self._previous(task, "qd", qd)
        wd = np.cross(prev, qd) * task.config.control_hz
        wd[~ok] = 0.0
        cap = self.gains.max_link_rate_ff          # a jump of a_d must not kick the links
        nrm = np.linalg.norm(wd, axis=-1, keepdims=True)
        wd *= np.minimum(1.0, cap / np.maximum(nrm, 1e-12))
        return wd

    def reset(self, task, idx=None) -> None:
        """Forget the one-step history (R_d, reference q) of systems ``idx`` (default all)."""
        if self._mem is not None and self._mem["task"] is task:
            rows = slice(None) if idx is None else np.asarray(idx, dtype=np.int64).ravel()
            for name, mem in self._mem.items():
                if name != "task":
                    mem["t"][rows] = -10
                    mem["t_prev"][rows] = -10

    def act_task(self, task) -> np.ndarray:
        phys = self.physical_inputs(task)
        mode = task.config.action_mode
        if mode == "physical":
            return phys
        if mode in ("ctbr", "ctatt", "rotor_thrusts") or (mode == "normalized"
                                                  and np.shape(task.hover_f)[0] > 1):
            return _other_mode_actions(self, task, phys, mode)
        return physical_to_normalized(phys, task.config)

    def _integral(self, task, ex: np.ndarray, name: str) -> np.ndarray:
        """The integrated error ``name`` (B, 3), one control period per step (keyed on
        ``task.t``; zero after a reset), capped at ``max_integral`` per axis."""
        store = self.__dict__.setdefault("_int", {})
        mem = store.get(name)
        if mem is None or mem["task"] is not task or mem["I"].shape != ex.shape:
            mem = store[name] = {"task": task, "I": np.zeros_like(ex),
                                 "t": np.full(ex.shape[0], -10)}
        t = np.asarray(task.t, dtype=np.int64)
        fresh = t == 0
        mem["I"][fresh] = 0.0
        new = (mem["t"] != t) & ~fresh & np.all(np.isfinite(ex), axis=1)
        cap = self.gains.max_integral
        mem["I"][new] = np.clip(mem["I"][new] + ex[new] / task.config.control_hz, -cap, cap)
        mem["t"] = t.copy()
        return mem["I"]


# ----------------------------------------------------------------------------- realism
def _state_seen(task) -> np.ndarray:
    """What the controller measures: the sensors' state where a task has sensors on
    (``task.S_measured``, noisy and delayed), else the true state."""
    Sm = getattr(task, "S_measured", None)
    return task.S if Sm is None else Sm


def _links_seen(task, S: np.ndarray) -> tuple:
    """The links of packed states S (B, D) as the controller uses them: unit directions
    ``q`` (quad to attachment point) and angular velocities ``omega`` (B, n, 3). Rigid
    links: the state's own fields. Cables: the direction and rate of each cable
    (``kernel.link_row``), its direction normalised (a cable shorter than 1e-9 of its rest
    length points along e3)."""
    if not task.params.cable:
        st = SlungState.from_array(S)
        return st.q, st.omega
    from slung_env.physics import kernel

    q = np.empty((S.shape[0], task.n, 3))
    w = np.empty_like(q)
    kernel.links_batch(np.ascontiguousarray(S), task.P, q, w)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    short = norm[..., 0] < 1e-9
    q = q / np.maximum(norm, 1e-9)
    q[short] = E3
    return q, w


def realistic_gains() -> GeometricGains:
    """Gains for ``preset="realistic"`` (latency, motor lag, sensor noise, wind, parameter
    errors), measured on the evaluation protocol (docs/realism.md): integral terms on the
    payload position (``ki`` = 1, for wind and mass errors) and attitude (``ki_att`` = 4,
    for CoM offsets and unequal thrust coefficients), a slower quad attitude loop
    (omega_n 8 rad/s instead of 20: 20 ms of latency and 25 ms of motor lag keep a phase
    margin) and link loop (omega_n 3 rad/s instead of 5), and no finite-difference rate
    feed-forward (it differentiates the sensor noise)."""
    return GeometricGains(kR=64.0, kW=16.0, kq=9.0, kw=6.0, rate_feedforward=False, ki=1.0,
                          ki_att=4.0)


def _other_mode_actions(ctrl, task, phys: np.ndarray, mode: str) -> np.ndarray:
    """The controller's command in ``ctbr`` / ``ctatt`` / ``rotor_thrusts`` form.

    ``ctbr``: the thrust as in ``normalized`` and the geometric chain's own body-rate
    command ``Omega_c = R^T R_d Omega_d - (kR / kW) e_R`` (its cascade form), so the onboard
    rate loop (gains ``rate_gain``) replaces the chain's ``kW`` loop: that is where the
    inner loop differs. ``ctatt``: the thrust as in ``normalized`` and the chain's attitude
    setpoint ``R_d`` as a tilt and yaw (``CTATTActions.setpoint``), so the onboard
    attitude and rate loops replace the chain's attitude loop and its rate feed-forward.
    ``rotor_thrusts``: the mixer's inverse of the saturated ``(f, M)``,
    each rotor clipped to its limits."""
    am = task.action_map
    out = np.zeros(phys.shape)
    if mode in ("ctbr", "ctatt", "normalized"):   # normalized: per-system hover shares
        from slung_env.actions.base import map_ctbm

        An = np.empty_like(phys)
        U = np.empty_like(phys)
        map_ctbm(np.ascontiguousarray(phys), True, task.hover_f, task.f_max, task.M_max,
                 None, None, U, An)
        if mode == "normalized":
            return An
        out[..., 0] = An[..., 0]
        if mode == "ctatt":
            Rd = getattr(ctrl, "_Rd", None)
            if Rd is not None and Rd.shape == phys.shape[:-1] + (3, 3):
                out[..., 1:] = am.setpoint(np.nan_to_num(Rd), task)
            return out
        rc = getattr(ctrl, "_rate_cmd", None)
        if rc is not None and rc.shape == phys[..., 1:].shape:
            out[..., 1:] = np.clip(np.nan_to_num(rc) / am.max_rate, -1.0, 1.0)
        return out
    from slung_env.actions.rotor_thrusts import inverse

    tmax = np.broadcast_to(am.rotor_limits(task), phys.shape[:2])[..., None]
    u = phys.copy()
    u[..., 0] = np.minimum(u[..., 0], 4.0 * tmax[..., 0])
    parts = [u * m for m in (np.array([1.0, 0, 0, 0]), np.array([0, 1.0, 1.0, 0]),
                             np.array([0, 0, 0, 1.0]))]
    T = inverse(parts[0], am.A)
    for part in parts[1:]:           # roll/pitch first, then yaw: as much as fits
        dT = inverse(part, am.A)
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(dT > 0, (tmax - T) / dT, np.where(dT < 0, -T / dT, np.inf))
        T = T + np.clip(np.min(room, axis=-1, keepdims=True), 0.0, 1.0) * dT
    return am.to_actions(T, task)


__all__ = ["GeometricGains", "GeometricController", "Allocation", "allocate",
           "allocation_gains", "allocation_matrix", "hat", "internal_forces", "realistic_gains",
           "tilted_internal_forces", "vee"]
