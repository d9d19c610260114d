"""``track``: the payload follows a moving position and yaw reference.

The hover family (``slung_env.tasks.hover``: actions, start state, termination) with a
reference given as a function of time since reset, for any n. ``task.target`` (B, 3) is
the reference position at the current time (so the hover observation's position error,
the termination and the evaluation all measure the tracking error), and
``task.ref_vel``, ``task.ref_acc`` (B, 3), ``task.ref_yaw``, ``task.ref_yaw_rate`` (B,) the
rest of the reference (the geometric controller's feed-forward reads them).

References (``reference``), in the horizontal plane through ``config.target`` (the start
point: every reference starts there at rest), overall width ``reference_size`` (m) and
peak speed ``reference_speed`` (m/s):

================ ==========================================================================
``circle``       a circle of diameter ``reference_size`` through the start point
``figure_eight`` ``x = A sin(phi)``, ``y = (A / 2) sin(2 phi)``, A = size / 2 (a lemniscate
                 of Gerono: width 2A, height A)
``random``       rest-to-rest minimum-snap segments through random waypoints (uniform in the
                 square of side ``reference_size`` around the start, drawn per system at
                 reset from its own stream, each at least 0.3 size from the last); each
                 segment's duration T makes its peak speed (2.1875 d / T for a length d)
                 ``reference_speed``, or longer where its peak acceleration (7.51 d / T^2)
                 would exceed ``reference_max_accel`` (default 1 m/s^2, about the
                 figure-eight's peak at 2 m and 1 m/s). Minimum snap (degree 7: velocity,
                 acceleration and JERK zero at each waypoint) rather than minimum jerk: a
                 rest-to-rest minimum-jerk spline's jerk jumps at every waypoint where the
                 path turns back, and with it the link swing a tracking controller feeds
                 forward
================ ==========================================================================

The periodic ones run on a phase ``phi(t)`` whose rate ramps from 0 to its cruise value
``omega`` with a quintic smoothstep over the first ``reference_ramp`` seconds (default 2), so
position, velocity and acceleration are continuous from rest; ``omega`` is set so the peak
speed is ``reference_speed`` (circle: ``v / r``; figure-eight: ``v / (A sqrt 2)``, the speed
at the crossing). Yaw (about e3, down; the payload attitude reference ``R0d = Rz(psi)``,
``psi(0) = 0``, amplitude ``reference_yaw_deg``, default 15): ``psi = reference_yaw_deg * sin(phi / 2)`` for the periodic references, and
``+-reference_yaw_deg * sin(pi h)`` over each random segment (h its min-snap progress,
the sign alternating), so the yaw rate is continuous too.

Observation of quad i: the hover observation (``43 + 6 (n - 1)``; its position error is
``x0 - reference(t)``), then ``reference``: the current yaw reference ``psi(t)`` (rad), then
for k = 1..K (``reference_horizon``, default 4) the future reference point at ``t + k dt_ref``
(``reference_spacing`` dt_ref, default 0.25 s: one second ahead): its position relative to
the payload ``x_ref(t + k dt_ref) - x0`` (inertial, m) and its yaw ``psi`` (rad): ``1 + 4 K``
numbers (names ``"reference.yaw"``, ``"reference[k].position"``, ``"reference[k].yaw"``).
The global state appends the same block.

Reward: hover's terms with the reference: position ``|x0 - x_ref|^2``, velocity
``|v0 - v_ref|^2``, attitude ``(3 - tr(R0d^T R0)) / 2``; the rest unchanged.

Evaluation (``evaluation.evaluate``): ``rms_position_error`` (m, the mean over episodes of
each episode's RMS error from ``error_start`` s, default 1, to its end: the start
perturbation is not the tracking error) and ``max_position_error`` (m, the largest over all
episodes and steps after ``error_start``); success: no termination and the episode's RMS
error below ``rms_tol`` (m, default 0.10). The default reset perturbations are 0.25 x
hover's (a tracking task starts near its reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .. import fields as F
from ..physics import kernel as K
from ..config import ResetConfig, TaskOptions
from ..physics.jit import BORROW
from .base import NON_FINITE
from .hover import HoverTask, quad_terms, team_reward

REFERENCES = ("circle", "figure_eight", "random")


@dataclass(frozen=True)
class TrackOptions(TaskOptions):
    """The reference's options (see the module docstring)."""

    reference: str = "figure_eight"
    reference_size: float = 2.0
    reference_speed: float = 1.0
    reference_horizon: int = 4
    reference_spacing: float = 0.25
    reference_ramp: float = 2.0
    reference_yaw_deg: float = 15.0
    reference_max_accel: float = 1.0
    error_start: float = 1.0
    rms_tol: float = 0.10

    def __post_init__(self):
        super().__post_init__()
        if self.reference not in REFERENCES:
            raise ValueError(f"EnvConfig.reference must be one of {REFERENCES}, got "
                             f"{self.reference!r}")

        def num(name, ok, rule):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(v) or not ok(float(v)):
                raise ValueError(f"EnvConfig.{name} must be {rule}, got {v!r}")

        num("reference_size", lambda v: 0 < v <= 100, "a size in (0, 100] (m)")
        num("reference_speed", lambda v: 0 < v <= 20, "a speed in (0, 20] (m/s)")
        num("reference_max_accel", lambda v: 0 < v <= 20, "an acceleration in (0, 20] (m/s^2)")
        num("reference_spacing", lambda v: 0 < v <= 10, "a time in (0, 10] (s)")
        num("reference_ramp", lambda v: 0 <= v <= 60, "a time in [0, 60] (s)")
        num("reference_yaw_deg", lambda v: 0 <= v <= 90, "an angle in [0, 90] (degrees)")
        num("error_start", lambda v: v >= 0, "a time >= 0 (s)")
        num("rms_tol", lambda v: v > 0, "a distance > 0 (m)")
        h = self.reference_horizon
        if isinstance(h, bool) or not isinstance(h, (int, np.integer)) or not 0 <= h <= 64:
            raise ValueError(f"EnvConfig.reference_horizon must be an integer in [0, 64], "
                             f"got {h!r}")


# ----------------------------------------------------------------------------- flyability
def peak_reference_accel(config) -> float:
    """The largest reference acceleration (m/s^2) over an episode (and the reference
    horizon after it): sampled at the control rate for the periodic references; for
    ``random`` its bound ``reference_max_accel`` (every segment's peak is at most that)."""
    o = config.options
    if o.reference == "random":
        return float(o.reference_max_accel)
    span = config.episode_seconds + o.reference_spacing * o.reference_horizon
    t = np.linspace(0.0, span, int(math.ceil(span * config.control_hz * 4)) + 2)
    _, _, a, _, _ = periodic_reference(o.reference, t, o.reference_size, o.reference_speed,
                                       o.reference_ramp, 0.0)
    return float(np.max(np.linalg.norm(a, axis=-1)))


def check_flyable(config) -> None:
    """``ValueError`` where the reference asks for more than the system can give: a peak
    horizontal acceleration a needs the total thrust ``W sqrt(1 + (a / g)^2)`` (W the total
    weight, the sum of the hover thrusts) tilted ``atan(a / g)`` from vertical; both must
    stay within the quads' capability ``n max_thrust`` and ``max_quad_tilt_deg``. A
    necessary condition only (the swing of the links needs more)."""
    a = peak_reference_accel(config)
    g = float(config.system_params.g)
    weight = float(np.sum(config.hover_thrusts))
    need = weight * math.sqrt(1.0 + (a / g) ** 2)
    have = config.n * float(config.thrust_limit)
    tilt = math.degrees(math.atan2(a, g))
    limit = float(config.termination.max_quad_tilt_deg)
    o = config.options
    what = (f"the {o.reference} reference (size {o.reference_size:g} m, speed "
            f"{o.reference_speed:g} m/s) peaks at {a:.3g} m/s^2")
    hint = ("lower reference_max_accel" if o.reference == "random"
            else "lower reference_speed or raise reference_size")
    if need > have:
        raise ValueError(f"EnvConfig.reference cannot be flown: {what}, which needs a total "
                         f"thrust of {need:.4g} N; the {config.n} quads give at most "
                         f"{have:.4g} N (max_thrust): {hint}")
    if tilt >= limit:
        raise ValueError(f"EnvConfig.reference cannot be flown: {what}, which tilts the "
                         f"thrust {tilt:.3g} deg from vertical, beyond max_quad_tilt_deg "
                         f"{limit:g}")


# ----------------------------------------------------------------------------- references
def _smooth(t, T):
    """Quintic smoothstep ramp r(t) from 0 to 1 over [0, T] and its first two derivatives."""
    if T <= 0:
        one = np.ones_like(t)
        return one, 0 * t, 0 * t
    s = np.clip(t / T, 0.0, 1.0)
    inside = (t > 0) & (t < T)
    r = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    dr = np.where(inside, (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T, 0.0)
    ddr = np.where(inside, (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2, 0.0)
    return r, dr, ddr


def _phase(t, omega, T):
    """phi(t) = omega * integral of the ramp, and its first two derivatives."""
    t = np.asarray(t, dtype=np.float64)
    r, dr, _ = _smooth(t, T)
    if T > 0:
        s = np.clip(t / T, 0.0, 1.0)
        integral = T * (2.5 * s ** 4 - 3 * s ** 5 + s ** 6)          # int_0^t r
        integral = np.where(t > T, integral + (t - T), integral)
    else:
        integral = t
    return omega * integral, omega * r, omega * dr


def periodic_reference(kind, t, size, speed, ramp, yaw_amp):
    """(x, v, a (..., 3) offsets from the start, psi, dpsi (...)) of a periodic reference."""
    t = np.asarray(t, dtype=np.float64)
    A = 0.5 * size
    omega = speed / A if kind == "circle" else speed / (A * math.sqrt(2.0))
    p, dp, ddp = _phase(t, omega, ramp)
    z = np.zeros_like(t)
    if kind == "circle":            # through the start point, centre at (-A, 0)
        x = np.stack([A * (np.cos(p) - 1.0), A * np.sin(p), z], -1)
        d1 = np.stack([-A * np.sin(p), A * np.cos(p), z], -1)
        d2 = np.stack([-A * np.cos(p), -A * np.sin(p), z], -1)
    else:
        x = np.stack([A * np.sin(p), 0.5 * A * np.sin(2 * p), z], -1)
        d1 = np.stack([A * np.cos(p), A * np.cos(2 * p), z], -1)
        d2 = np.stack([-A * np.sin(p), -2 * A * np.sin(2 * p), z], -1)
    v = d1 * dp[..., None]
    a = d2 * (dp ** 2)[..., None] + d1 * ddp[..., None]
    psi = yaw_amp * np.sin(0.5 * p)
    dpsi = yaw_amp * 0.5 * np.cos(0.5 * p) * dp
    return x, v, a, psi, dpsi


def random_waypoints(rng, size, speed, duration, max_accel=1.0):
    """Waypoints (m+1, 3) offsets (the first 0) and segment start times (m+1,), enough
    rest-to-rest min-snap segments to cover ``duration`` seconds."""
    pts, times = [np.zeros(3)], [0.0]
    while times[-1] < duration:
        nxt = np.array([*rng.uniform(-0.5 * size, 0.5 * size, 2), 0.0])
        d = float(np.linalg.norm(nxt - pts[-1]))
        if d < 0.3 * size:
            continue
        pts.append(nxt)
        # peak speed SNAP_V d / T = speed, peak acceleration SNAP_A d / T^2 <= max_accel
        times.append(times[-1] + max(SNAP_V * d / speed, math.sqrt(SNAP_A * d / max_accel)))
    return np.array(pts), np.array(times)


def _snap(s):
    """The rest-to-rest minimum-snap progress h(s) on [0, 1] (zero velocity, acceleration
    and jerk at both ends) and its first two derivatives in s."""
    h = s ** 4 * (35 - 84 * s + 70 * s ** 2 - 20 * s ** 3)
    dh = 140 * s ** 3 * (1 - s) ** 3
    ddh = 420 * s ** 2 * (1 - s) ** 2 * (1 - 2 * s)
    return h, dh, ddh


#: Peak of dh/ds (at s = 1/2) and of |d2h/ds2| of ``_snap``.
SNAP_V = 2.1875
SNAP_A = float(np.max(np.abs(_snap(np.linspace(0, 1, 100001))[2])))


def spline_reference(pts, times, last, t, yaw_amp):
    """(x, v, a, psi, dpsi), each (r, m[, 3]), of r rest-to-rest minimum-snap splines at
    times t (r, m) (s; held at the last waypoint after its end). Spline b has waypoints
    ``pts[b, :last[b] + 1]`` (r, M, 3) at ``times[b, :last[b] + 1]`` (r, M); the rest of
    each row is padding (times +inf)."""
    t = np.asarray(t, dtype=np.float64)
    # the segment: the last waypoint time <= t (padding is +inf), within the valid ones
    j = np.clip((times[:, None, :] <= t[..., None]).sum(-1) - 1, 0, (last - 1)[:, None])
    tj, tj1 = np.take_along_axis(times, j, 1), np.take_along_axis(times, j + 1, 1)
    pj = np.take_along_axis(pts, j[..., None], 1)
    T = tj1 - tj
    s = np.clip((t - tj) / T, 0.0, 1.0)
    d = np.take_along_axis(pts, j[..., None] + 1, 1) - pj
    h, dh, ddh = _snap(s)
    dh, ddh = dh / T, ddh / T ** 2
    inside = (t >= times[:, :1]) & (t < np.take_along_axis(times, last[:, None], 1))
    x = pj + d * h[..., None]
    v = d * np.where(inside, dh, 0.0)[..., None]
    a = d * np.where(inside, ddh, 0.0)[..., None]
    sign = np.where(j % 2 == 0, 1.0, -1.0)
    psi = yaw_amp * np.sin(math.pi * h) * sign
    dpsi = yaw_amp * math.pi * np.cos(math.pi * h) * np.where(inside, dh, 0.0) * sign
    return x, v, a, psi, dpsi


# ----------------------------------------------------------------------------- kernels
@njit(**BORROW)
def reference_obs_rows(lo, hi, args):
    """Append the yaw reference and the K future points to observations and global state."""
    S, FUT, YAW, code, O, G, o_off, g_off = args
    n = O.shape[1]
    Kh = FUT.shape[1]
    for b in range(lo, hi):
        if code[b] == NON_FINITE:
            continue
        x0 = K.v3(S[b], K.X0)
        for i in range(n):
            O[b, i, o_off] = YAW[b, 0]
            for k in range(Kh):
                o = o_off + 1 + 4 * k
                O[b, i, o] = FUT[b, k, 0] - x0[0]
                O[b, i, o + 1] = FUT[b, k, 1] - x0[1]
                O[b, i, o + 2] = FUT[b, k, 2] - x0[2]
                O[b, i, o + 3] = YAW[b, 1 + k]
        G[b, g_off] = YAW[b, 0]
        for k in range(Kh):
            o = g_off + 1 + 4 * k
            G[b, o] = FUT[b, k, 0] - x0[0]
            G[b, o + 1] = FUT[b, k, 1] - x0[1]
            G[b, o + 2] = FUT[b, k, 2] - x0[2]
            G[b, o + 3] = YAW[b, 1 + k]


@njit(**BORROW)
def track_reward_rows(lo, hi, args):
    """Hover's reward with the reference: position and velocity errors from the reference,
    attitude from ``R0d = Rz(psi)``; the cost is the sum of the named terms."""
    S, P, U, TGT, VREF, YAW, w, FH, MMAX, code, R, C = args
    n = U.shape[1]
    for b in range(lo, hi):
        if code[b] == NON_FINITE:
            R[b] = 0.0
            continue
        s, fhb, mmb, c = S[b], FH[K.ri(FH, b)], MMAX[K.ri(MMAX, b)], C[b]
        ex = K.sub(K.v3(s, K.X0), K.v3(TGT[b], 0))
        ev = K.sub(K.v3(s, K.V0), K.v3(VREF[b], 0))
        cy, sy = math.cos(YAW[b, 0]), math.sin(YAW[b, 0])
        # tr(Rz(psi)^T R0) = cy (R00 + R11) + sy (R10 - R01) + R22
        tr = cy * (s[K.R0_] + s[K.R0_ + 4]) + sy * (s[K.R0_ + 3] - s[K.R0_ + 1]) + s[K.R0_ + 8]
        Om0 = K.v3(s, K.OM0)
        c[0] = w[0] * K.dot(ex, ex)
        c[1] = w[1] * 0.5 * (3.0 - tr)
        c[2] = w[2] * K.dot(ev, ev)
        c[3] = w[3] * K.dot(Om0, Om0)
        quad_terms(s, P[K.ri(P, b)], U[b], w, fhb, mmb, c, n, cy, sy)
        R[b] = team_reward(c, w, ex, s[K.R0_ + 8])


# ----------------------------------------------------------------------------- the task
class TrackTask(HoverTask):
    """The payload tracks a reference (see the module docstring)."""

    name = "track"
    Options = TrackOptions
    _PER_SYSTEM = HoverTask._PER_SYSTEM + ("ref_vel", "ref_acc", "ref_future", "ref_yaws")

    @classmethod
    def default_groups(cls) -> dict:
        return {"reset": ResetConfig().scaled(0.25)}

    @staticmethod
    def _extra(horizon: int) -> int:
        return 1 + 4 * horizon

    @classmethod
    def observation_dim(cls, n: int, horizon: int = 4, neighbors: int | None = None) -> int:
        return F.obs_dim(n, neighbors) + cls._extra(horizon)

    @classmethod
    def observation_structure(cls, n: int, horizon: int = 4,
                              neighbors: int | None = None) -> dict:
        out = dict(F.observation_structure(n, neighbors))
        base = F.obs_dim(n, neighbors)
        out["reference"] = slice(base, base + cls._extra(horizon))
        out["reference.yaw"] = slice(base, base + 1)
        for k in range(horizon):
            o = base + 1 + 4 * k
            out[f"reference[{k}].position"] = slice(o, o + 3)
            out[f"reference[{k}].yaw"] = slice(o + 3, o + 4)
        return out

    @classmethod
    def global_state_dim(cls, n: int, horizon: int = 4) -> int:
        return F.global_state_dim(n) + cls._extra(horizon)

    @classmethod
    def global_state_structure(cls, n: int, horizon: int = 4) -> dict:
        out = dict(F.global_state_structure(n))
        base = F.global_state_dim(n)
        out["reference"] = slice(base, base + cls._extra(horizon))
        return out

    def __init__(self, config, num_envs: int = 1):
        check_flyable(config)
        self._horizon = int(config.options.reference_horizon)
        super().__init__(config, num_envs)
        B, Kh = self.B, self._horizon
        o = config.options
        self.ref_vel = np.zeros((B, 3))
        self.ref_acc = np.zeros((B, 3))
        self.ref_yaw = np.zeros(B)
        self.ref_yaw_rate = np.zeros(B)
        self.ref_future = np.zeros((B, Kh, 3))
        self.ref_yaws = np.zeros((B, 1 + Kh))
        self._centre = np.asarray(config.target, dtype=np.float64)
        self._yaw_amp = math.radians(o.reference_yaw_deg)
        # the random references' waypoints, padded (``spline_reference``): (B, M, 3)
        # points, (B, M) times (+inf past each row's last, index _spl_last)
        self._spl_pts = np.zeros((B, 2, 3))
        self._spl_times = np.full((B, 2), np.inf)
        self._spl_last = np.ones(B, dtype=np.int64)
        self._ref_t = np.zeros(B)

    def _layout(self):
        # the classmethods default to a horizon of 4: this instance's own
        n, Kh, k = self.n, self._horizon, self.neighbors
        return (self.observation_dim(n, Kh, k), self.global_state_dim(n, Kh),
                self.observation_structure(n, Kh, k), self.global_state_structure(n, Kh))

    # the offsets of the reference block (after the hover fields)
    def _dims(self):
        return self.hover_obs_dim, F.global_state_dim(self.n)

    @property
    def reference_horizon(self) -> int:
        return self._horizon

    # --- the reference
    def reference_at(self, b_idx, t):
        """(x, v, a, psi, dpsi) of systems ``b_idx`` at times ``t`` (s; (len(b_idx),) or
        (len(b_idx), m)); x inertial (m)."""
        o = self.config.options
        b_idx = np.asarray(b_idx)
        t = np.asarray(t, dtype=np.float64)
        if o.reference in ("circle", "figure_eight"):
            x, v, a, p, dp = periodic_reference(o.reference, t, o.reference_size,
                                                o.reference_speed, o.reference_ramp,
                                                self._yaw_amp)
            return self._centre + x, v, a, p, dp
        flat = t.ndim == 1
        x, v, a, p, dp = spline_reference(self._spl_pts[b_idx], self._spl_times[b_idx],
                                          self._spl_last[b_idx], t[:, None] if flat else t,
                                          self._yaw_amp)
        if flat:
            x, v, a, p, dp = x[:, 0], v[:, 0], a[:, 0], p[:, 0], dp[:, 0]
        return self._centre + x, v, a, p, dp

    def _set_reference(self, idx, t):
        Kh = self._horizon
        dt = self.config.options.reference_spacing
        times = t[:, None] + dt * np.arange(0, Kh + 1)[None]
        x, v, a, p, dp = self.reference_at(idx, times)
        self.target[idx] = x[:, 0]
        self.ref_vel[idx] = v[:, 0]
        self.ref_acc[idx] = a[:, 0]
        self.ref_yaw[idx] = p[:, 0]
        self.ref_yaw_rate[idx] = dp[:, 0]
        self.ref_future[idx] = x[:, 1:]
        self.ref_yaws[idx] = p

    def _store_spline(self, b, pts, times):
        """Row b's waypoints into the padded arrays (widened where a row needs more)."""
        m = len(times)
        if m > self._spl_times.shape[1]:
            grow = m - self._spl_times.shape[1]
            self._spl_pts = np.pad(self._spl_pts, ((0, 0), (0, grow), (0, 0)))
            self._spl_times = np.pad(self._spl_times, ((0, 0), (0, grow)),
                                     constant_values=np.inf)
        self._spl_pts[b, :m], self._spl_pts[b, m:] = pts, pts[-1]
        self._spl_times[b, :m], self._spl_times[b, m:] = times, np.inf
        self._spl_last[b] = m - 1

    def sample_systems(self, idx):
        super().sample_systems(idx)
        o = self.config.options
        if o.reference == "random":
            span = self.config.timing.episode_seconds + o.reference_spacing * self._horizon + 1
            for b in idx:
                self._store_spline(b, *random_waypoints(self.rngs[b], o.reference_size,
                                                        o.reference_speed, span,
                                                        o.reference_max_accel))
        self._set_reference(np.asarray(idx), np.zeros(len(idx)))

    def before_physics(self):
        # the reference at the time AFTER this step: what the update measures against
        idx = np.arange(self.B)
        self._set_reference(idx, (self.t + 1) / self.config.control_hz)

    def observe(self, v):
        o_off, g_off = self._dims()
        return (*super().observe(v),
                (reference_obs_rows, (v.S, v.ref_future, v.ref_yaws, v.code, v.obs,
                                      v.global_state, o_off, g_off)))

    def compute_reward(self, v):
        return ((track_reward_rows, (v.S, v.P, v.inputs, v.target, v.ref_vel, v.ref_yaws,
                                     self._weights, v.hover_f, v.M_max, v.code, v.reward,
                                     v.reward_terms)),)

    # --- evaluation
    def evaluation_metrics(self, success, reason, position_error, payload_tilt_deg,
                           alive_steps):
        o = self.config.options
        start = int(round(o.error_start * self.config.control_hz))
        e = position_error[start:] if start < position_error.shape[0] else position_error[-1:]
        with np.errstate(invalid="ignore"):
            rms = np.sqrt(np.nanmean(e ** 2, axis=0))
            mx = np.nanmax(e, axis=0)
        rms = np.where(np.isfinite(rms), rms, np.inf)
        ok = (reason == 0) & (rms < o.rms_tol)
        return ok, {"rms_position_error": float(np.mean(rms)),
                    "max_position_error": float(np.max(np.where(np.isfinite(mx), mx, np.inf))),
                    "rms_tol_m": float(o.rms_tol), "reference": o.reference}
