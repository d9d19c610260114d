"""The hover task over a batch of B systems: actions, observations, reward, termination,
reset. The scenario is kept apart from the simulator (``slung_env.kernel``) and from the
API adapters (``parallel_env``, ``gym_env``, ``vector``), which are thin layers over
``HoverTask``. One implementation serves every env, from B = 1 to B = thousands.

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

Global state (``state()``, float32, ``state_dim = 18 + 22 n``)
    ``x0 - target, v0, R0, Omega0`` (as above), then per quad ``q_i, omega_i, R_i, Omega_i``
    (inertial / quad body) and its last action.

Reward (one team reward, in (0, 1], 1 only at exact hover at the target; 0 on the step a
state turns non-finite)
    ``r = exp(-c)`` with ``c = w_position |x0 - target|^2 + w_attitude (3 - tr R0) / 2
    + w_velocity |v0|^2 + w_payload_rate |Omega0|^2 + (1/n) sum_i [ w_link_tilt (1 - q_i . e3)
    + w_link_rate |omega_i|^2 + w_quad_tilt (1 - e3 . R_i e3) + w_quad_rate |Omega_i|^2
    + w_thrust ((f_i - f_hover_i) / f_hover_i)^2 + w_moment |M_i / moment_limits|^2 ]``.
    (Quad yaw is free: it does not enter the reward.)

Termination (all quads together), checked after every step, first reason reported
    ``non_finite`` (state blew up: the step's observation is the last finite one),
    ``position_error`` (|x0 - target| > max_position_error), ``payload_tilt``,
    ``quad_tilt`` (angle of R e3 from e3 above its bound), ``quad_collision`` (two quads
    closer than ``collision_distance``), ``link_slack`` (a tension below ``min_tension``,
    if ``terminate_on_slack``). The time limit is ``truncated`` (reason ``time_limit``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from . import kernel as K
from .config import EnvConfig
from .dynamics import SlungState, _packed, hover_state, step_packed, PARALLEL_MIN_BATCH

_JIT = dict(cache=True, fastmath={"contract"}, error_model="numpy")

#: Termination codes, in priority order (0: running).
REASONS = ("", "non_finite", "position_error", "payload_tilt", "quad_tilt", "quad_collision",
           "link_slack")
OK, NON_FINITE, POSITION, PAYLOAD_TILT, QUAD_TILT, COLLISION, SLACK = range(7)
#: Observation scales (documented in the table above).
POS_SCALE, VEL_SCALE, RATE0_SCALE, QUAD_RATE_SCALE = 1.0, 1.0, 1.0, 5.0

# offsets in the packed task array C
_TGT, _W, _MAXPOS, _COSPT, _COSQT, _MIND, _SLACK, _MINT, _FMAX, _MMAX, _FH = (
    0, 3, 13, 14, 15, 16, 17, 18, 19, 20, 23)
_WEIGHTS = ("w_position", "w_attitude", "w_velocity", "w_payload_rate", "w_link_tilt",
            "w_link_rate", "w_quad_tilt", "w_quad_rate", "w_thrust", "w_moment")


def obs_dim(n: int) -> int:
    return 43 + 6 * (n - 1)


def state_dim(n: int) -> int:
    return 18 + 22 * n


def pack_task(config: EnvConfig) -> np.ndarray:
    """The task's numbers in one float64 array for the compiled kernels."""
    C = np.concatenate([
        config.target, [getattr(config, w) for w in _WEIGHTS],
        [config.max_position_error, math.cos(math.radians(config.max_payload_tilt_deg)),
         math.cos(math.radians(config.max_quad_tilt_deg)), config.collision_distance,
         1.0 if config.terminate_on_slack else 0.0, config.min_tension, config.thrust_limit],
        config.moment_limits, config.hover_thrusts]).astype(np.float64)
    C.setflags(write=False)
    return C


# ----------------------------------------------------------------------------- actions
@njit(**_JIT)
def map_actions(A, C, physical, U, An):
    """Clip actions A (B, n, 4) and map them to inputs U (f, M) and normalized actions An.

    Returns False (and writes nothing) if any action is not finite."""
    for b in range(A.shape[0]):
        for i in range(A.shape[1]):
            for k in range(4):
                if not np.isfinite(A[b, i, k]):
                    return False
    fmax = C[_FMAX]
    for b in range(A.shape[0]):
        for i in range(A.shape[1]):
            fh = C[_FH + i]
            if physical:
                f = min(max(A[b, i, 0], 0.0), fmax)
                U[b, i, 0] = f
                An[b, i, 0] = f / fh - 1.0 if f <= fh else (f - fh) / (fmax - fh)
                for k in range(3):
                    mk = C[_MMAX + k]
                    m = min(max(A[b, i, 1 + k], -mk), mk)
                    U[b, i, 1 + k] = m
                    An[b, i, 1 + k] = m / mk
            else:
                a = min(max(A[b, i, 0], -1.0), 1.0)
                An[b, i, 0] = a
                U[b, i, 0] = (a + 1.0) * fh if a <= 0.0 else fh + a * (fmax - fh)
                for k in range(3):
                    a = min(max(A[b, i, 1 + k], -1.0), 1.0)
                    An[b, i, 1 + k] = a
                    U[b, i, 1 + k] = a * C[_MMAX + k]
    return True


def normalized_to_physical(action, config: EnvConfig) -> np.ndarray:
    """Normalized actions (..., n, 4) -> physical ``(f, M1, M2, M3)`` (N, N m), clipped."""
    return _convert(action, config, physical=False)[0]


def physical_to_normalized(action, config: EnvConfig) -> np.ndarray:
    """Physical actions ``(f, M1, M2, M3)`` (..., n, 4) -> normalized, clipped to the box."""
    return _convert(action, config, physical=True)[1]


def _convert(action, config, physical):
    a = np.asarray(action, dtype=np.float64)
    if a.ndim < 2 or a.shape[-2:] != (config.n, 4):
        raise ValueError(f"action must have shape (..., {config.n}, 4), got {a.shape}")
    A = np.ascontiguousarray(a.reshape(-1, config.n, 4))
    U, An = np.empty_like(A), np.empty_like(A)
    if not map_actions(A, pack_task(config), physical, U, An):
        raise ValueError("action must be finite")
    return U.reshape(a.shape), An.reshape(a.shape)


# ----------------------------------------------------------------------------- observe
@njit(**_JIT)
def _put3(out, o, v, s):
    out[o], out[o + 1], out[o + 2] = v[0] * s, v[1] * s, v[2] * s


@njit(**_JIT)
def _put9(out, o, M):
    for k in range(9):
        out[o + k] = M[k]


@njit(**_JIT)
def observe_row(s, U, An, P, C, obs, gst, T, x, v, h, u):
    """Observations, global state, tensions, quad positions/velocities, reward and
    termination code of one system. On a non-finite state nothing is written (the buffers
    keep the last finite values) and the code is NON_FINITE."""
    D = s.shape[0]
    n = K.n_quads(P)
    for j in range(D):
        if not np.isfinite(s[j]):
            return 0.0, NON_FINITE
    K.tensions_row(s, U, P, T, h, u)
    for i in range(n):
        if not np.isfinite(T[i]):
            return 0.0, NON_FINITE
    K.quad_pos_vel_row(s, P, x, v)
    tgt = K.v3(C, _TGT)
    ex = K.sub(K.v3(s, K.X0), tgt)
    v0 = K.v3(s, K.V0)
    R0 = K.m9(s, K.R0_)
    Om0 = K.v3(s, K.OM0)
    # --- global state
    _put3(gst, 0, ex, 1.0 / POS_SCALE)
    _put3(gst, 3, v0, 1.0 / VEL_SCALE)
    _put9(gst, 6, R0)
    _put3(gst, 15, Om0, 1.0 / RATE0_SCALE)
    # --- reward terms and termination
    w = C[_W:_W + 10]
    cost = (w[0] * K.dot(ex, ex) + w[1] * 0.5 * (3.0 - R0[0] - R0[4] - R0[8])
            + w[2] * K.dot(v0, v0) + w[3] * K.dot(Om0, Om0))
    quad_cost = 0.0
    code = OK
    if K.dot(ex, ex) > C[_MAXPOS] * C[_MAXPOS]:
        code = POSITION
    elif R0[8] < C[_COSPT]:
        code = PAYLOAD_TILT
    for i in range(n):
        o = K.PAYLOAD + K.QUAD * i
        q = K.v3(s, o + K.Q)
        wi = K.v3(s, o + K.W)
        Ri = K.m9(s, o + K.R_)
        Om = K.v3(s, o + K.OM)
        g = 18 + 22 * i
        _put3(gst, g, q, 1.0)
        _put3(gst, g + 3, wi, 1.0 / RATE0_SCALE)
        _put9(gst, g + 6, Ri)
        _put3(gst, g + 15, Om, 1.0 / QUAD_RATE_SCALE)
        for k in range(4):
            gst[g + 18 + k] = An[i, k]
        fh = C[_FH + i]
        de = (U[i, 0] - fh) / fh
        mn = 0.0
        for k in range(3):
            mn += (U[i, 1 + k] / C[_MMAX + k]) ** 2
        quad_cost += (w[4] * (1.0 - q[2]) + w[5] * K.dot(wi, wi) + w[6] * (1.0 - Ri[8])
                      + w[7] * K.dot(Om, Om) + w[8] * de * de + w[9] * mn)
        if code == OK and Ri[8] < C[_COSQT]:
            code = QUAD_TILT
    cost += quad_cost / n
    if code == OK:
        d2 = C[_MIND] * C[_MIND]
        for i in range(n):
            for j in range(i + 1, n):
                dx = (x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2])
                if K.dot(dx, dx) < d2:
                    code = COLLISION
    if code == OK and C[_SLACK] > 0.0:
        for i in range(n):
            if T[i] < C[_MINT]:
                code = SLACK
    # --- per-quad observations
    for i in range(n):
        ob = obs[i]
        o = K.PAYLOAD + K.QUAD * i
        _put3(ob, 0, ex, 1.0 / POS_SCALE)
        _put3(ob, 3, v0, 1.0 / VEL_SCALE)
        _put9(ob, 6, R0)
        _put3(ob, 15, Om0, 1.0 / RATE0_SCALE)
        _put3(ob, 18, K.mtv(R0, K.v3(s, o + K.Q)), 1.0)
        _put3(ob, 21, K.mtv(R0, K.v3(s, o + K.W)), 1.0 / RATE0_SCALE)
        _put9(ob, 24, K.mtm(R0, K.m9(s, o + K.R_)))
        _put3(ob, 33, K.v3(s, o + K.OM), 1.0 / QUAD_RATE_SCALE)
        _put3(ob, 36, K.v3(P, K.PQUADS + K.PQUAD * i + K.PRHO), 1.0 / POS_SCALE)
        for k in range(4):
            ob[39 + k] = An[i, k]
        xi = K.v3(x[i], 0)
        vi = K.v3(v[i], 0)
        for k in range(n - 1):
            j = (i + 1 + k) % n
            _put3(ob, 43 + 6 * k, K.mtv(R0, K.sub(K.v3(x[j], 0), xi)), 1.0 / POS_SCALE)
            _put3(ob, 46 + 6 * k, K.mtv(R0, K.sub(K.v3(v[j], 0), vi)), 1.0 / VEL_SCALE)
    return math.exp(-cost), code


@njit(**_JIT)
def _observe_rows(S, U, An, P, C, O, G, T, X, V, R, code, lo, hi):
    n = K.n_quads(P)
    h = np.empty((n, 3))
    u = np.empty((n, 3))
    for b in range(lo, hi):
        R[b], code[b] = observe_row(S[b], U[b], An[b], P, C, O[b], G[b], T[b], X[b], V[b], h, u)


@njit(**_JIT)
def observe_serial(S, U, An, P, C, O, G, T, X, V, R, code):
    _observe_rows(S, U, An, P, C, O, G, T, X, V, R, code, 0, S.shape[0])


@njit(parallel=True, **_JIT)
def observe_parallel(S, U, An, P, C, O, G, T, X, V, R, code, nchunks):
    B = S.shape[0]
    for c in prange(nchunks):
        _observe_rows(S, U, An, P, C, O, G, T, X, V, R, code, (c * B) // nchunks,
                      ((c + 1) * B) // nchunks)


# ----------------------------------------------------------------------------- reset sampling
def _tilts(max_deg: float, d_angle: np.ndarray, d_axis: np.ndarray) -> np.ndarray:
    """Rotations (E, 3, 3) about horizontal axes at azimuth ``2 pi d_axis`` by angles
    ``max_deg d_angle`` (d in [0, 1): one uniform draw each)."""
    ang = math.radians(max_deg) * d_angle
    phi = 2.0 * math.pi * d_axis
    Kx = np.zeros((ang.shape[0], 3, 3))       # hat of the unit axis (cos phi, sin phi, 0)
    c, s = np.cos(phi), np.sin(phi)
    Kx[:, 0, 2], Kx[:, 1, 2], Kx[:, 2, 0], Kx[:, 2, 1] = s, -c, -s, c
    return (np.eye(3) + np.sin(ang)[:, None, None] * Kx
            + (1.0 - np.cos(ang))[:, None, None] * (Kx @ Kx))


#: Uniform draws per system of one perturbed reset: payload 11, then 10 per quad.
def _draws_per_reset(n: int) -> int:
    return 11 + 10 * n


def sample_perturbed(config: EnvConfig, rngs) -> np.ndarray:
    """Packed states (E, D): the hover configuration at the target with seeded uniform
    perturbations, one system per generator in ``rngs``.

    Each system draws ``11 + 10 n`` doubles from its own generator, in a fixed order:
    payload offset (3), velocity (3), tilt angle and axis (2), rate (3); then per quad: link
    tilt angle and axis (2), link rate (3, made perpendicular to the link), quad tilt angle
    and axis (2), body rate (3). Tilts are about a uniformly random horizontal axis by an
    angle uniform in [0, max].
    """
    c = config
    n = c.n
    d = np.stack([rng.random(_draws_per_reset(n)) for rng in rngs])
    E = d.shape[0]
    u = lambda scale, k: scale * (2.0 * d[:, k:k + 3] - 1.0)  # noqa: E731  (U[-scale, scale])
    S = np.repeat(hover_state(c.system, c.target).data[None], E, axis=0)
    S[:, K.X0:K.X0 + 3] += u(c.payload_offset, 0)
    S[:, K.V0:K.V0 + 3] = u(c.payload_velocity, 3)
    S[:, K.R0_:K.R0_ + 9] = _tilts(c.payload_tilt_deg, d[:, 6], d[:, 7]).reshape(E, 9)
    S[:, K.OM0:K.OM0 + 3] = u(c.payload_rate, 8)
    for i in range(n):
        o, j = K.PAYLOAD + K.QUAD * i, 11 + 10 * i
        q = _tilts(c.link_tilt_deg, d[:, j], d[:, j + 1])[:, :, 2]
        w = u(c.link_rate, j + 2)
        S[:, o + K.Q:o + K.Q + 3] = q
        S[:, o + K.W:o + K.W + 3] = w - np.sum(w * q, axis=1, keepdims=True) * q
        S[:, o + K.R_:o + K.R_ + 9] = _tilts(c.quad_tilt_deg, d[:, j + 5], d[:, j + 6]).reshape(E, 9)
        S[:, o + K.OM:o + K.OM + 3] = u(c.quad_rate, j + 7)
    return S


# ----------------------------------------------------------------------------- the task
class HoverTask:
    """B independent systems of the hover task, stepped together.

    Buffers (updated in place, read by the adapters): ``obs`` (B, n, obs_dim) float32,
    ``global_state`` (B, state_dim) float32, ``reward`` (B,), ``code`` (B,) termination
    codes (``REASONS``), ``tensions`` (B, n) N, ``quad_pos``/``quad_vel`` (B, n, 3),
    ``inputs`` (B, n, 4) applied ``(f, M)``, ``last_action`` (B, n, 4) normalized,
    ``t`` (B,) steps since reset, ``S`` (B, D) packed physics state.
    """

    #: Resamples before a perturbed reset that starts terminal gives up.
    MAX_RESET_TRIES = 100

    def __init__(self, config: EnvConfig, num_envs: int = 1):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.config = config
        self.params = config.system
        self.B = B = int(num_envs)
        self.n = n = config.n
        self.P = _packed(self.params)
        self.C = pack_task(config)
        self.physical = config.action_mode == "physical"
        self.S = np.zeros((B, self.params.state_dim))
        self.inputs = np.zeros((B, n, 4))
        self.last_action = np.zeros((B, n, 4))
        self.obs = np.zeros((B, n, obs_dim(n)), dtype=np.float32)
        self.global_state = np.zeros((B, state_dim(n)), dtype=np.float32)
        self.reward = np.zeros(B)
        self.code = np.zeros(B, dtype=np.int64)
        self.tensions = np.zeros((B, n))
        self.quad_pos = np.zeros((B, n, 3))
        self.quad_vel = np.zeros((B, n, 3))
        self.t = np.zeros(B, dtype=np.int64)
        self.rngs = [np.random.default_rng() for _ in range(B)]
        self._hover_U = np.zeros((n, 4))
        self._hover_U[:, 0] = config.hover_thrusts
        self._nchunks = max(1, min(B, 8 * _num_threads()))
        self._dt, self._substeps = config.physics_dt, config.substeps
        self._max_steps = config.max_steps
        self._all_rows = self._observe_args(slice(None))

    # ------------------------------------------------------------------ reset
    def reset(self, idx=None, seeds=None, state: SlungState | None = None,
              perturb: bool = True) -> None:
        """Reset systems ``idx`` (default all). ``seeds`` (one per system, None = keep the
        stream) reseeds their generators. ``state`` starts every one of them from that exact
        ``SlungState``; else the hover configuration at the target, perturbed if
        ``perturb`` (``sample_perturbed``; a start that is already terminal is drawn again
        from the same stream). The last action is the zero (hover) action."""
        idx = np.arange(self.B) if idx is None else np.asarray(idx, dtype=np.int64).ravel()
        if seeds is not None:
            for b, sd in zip(idx, seeds):
                if sd is not None:
                    self.rngs[b] = np.random.default_rng(sd)
        if state is not None:
            if not isinstance(state, SlungState) or state.batched or state.n != self.n:
                raise ValueError(f"options['state'] must be an unbatched SlungState with n={self.n}")
            if not np.all(np.isfinite(state.data)):
                raise ValueError("options['state'] must be finite")
        self.inputs[idx] = self._hover_U
        self.last_action[idx] = 0.0
        self.t[idx] = 0
        if state is not None or not perturb:
            self.S[idx] = state.data if state is not None else hover_state(
                self.params, self.config.target).data
            self._observe(idx)
        else:
            todo = idx
            for _ in range(self.MAX_RESET_TRIES):
                self.S[todo] = sample_perturbed(self.config, [self.rngs[b] for b in todo])
                self._observe(todo)
                todo = todo[self.code[todo] != OK]
                if not todo.size:
                    break
            else:
                raise RuntimeError(
                    f"{self.MAX_RESET_TRIES} perturbed resets in a row started in a terminal "
                    f"state ({REASONS[self.code[todo[0]]]}): the reset perturbation ranges are "
                    "too large for the termination bounds")
        self.code[idx] = OK

    # ------------------------------------------------------------------ step
    def apply_actions(self, actions) -> None:
        """Validate, clip and map actions (B, n, 4) into ``inputs`` and ``last_action``."""
        a = np.asarray(actions)
        if a.shape != (self.B, self.n, 4):
            raise ValueError(f"actions must have shape {(self.B, self.n, 4)}, got {a.shape}")
        if a.dtype.kind not in "fiub":
            raise ValueError(f"actions must be numbers, got dtype {a.dtype}")
        if a.dtype not in (np.float32, np.float64) or not a.flags.c_contiguous:
            a = np.ascontiguousarray(a, dtype=np.float64)
        if not map_actions(a, self.C, self.physical, self.inputs, self.last_action):
            raise ValueError("actions must be finite (no NaN or inf)")

    def step(self, actions) -> tuple[np.ndarray, np.ndarray]:
        """Apply actions (B, n, 4), advance every system one control period, observe.

        Returns ``(terminated, truncated)`` boolean arrays; the other results are in the
        buffers. Systems are not reset here (the adapters decide).
        """
        self.apply_actions(actions)
        step_packed(self.params, self.S, self.inputs, self._dt, self._substeps)
        self._observe(None)
        self.t += 1
        terminated = self.code != OK
        truncated = (self.t >= self._max_steps) & ~terminated
        return terminated, truncated

    _INPUTS = ("S", "inputs", "last_action")
    _OUTPUTS = ("obs", "global_state", "tensions", "quad_pos", "quad_vel", "reward", "code")

    def _observe_args(self, rows) -> tuple:
        ins = [getattr(self, k)[rows] for k in self._INPUTS]
        outs = [getattr(self, k)[rows] for k in self._OUTPUTS]
        return (*ins, self.P, self.C, *outs)

    def _observe(self, rows=None) -> None:
        """Run the observe kernel on all systems (cached views) or on the index array
        ``rows`` (gathered, observed, scattered back)."""
        args = self._all_rows if rows is None else self._observe_args(rows)
        if args[0].shape[0] >= PARALLEL_MIN_BATCH:
            observe_parallel(*args, self._nchunks)
        else:
            observe_serial(*args)
        if rows is not None and not isinstance(rows, slice):  # index arrays gave copies
            for k, out in zip(self._OUTPUTS, args[len(self._INPUTS) + 2:]):
                getattr(self, k)[rows] = out

    # the cached full-batch views must not survive pickling / deepcopy (they would detach)
    def __getstate__(self):
        d = dict(self.__dict__)
        d.pop("_all_rows", None)
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._all_rows = self._observe_args(slice(None))

    # ------------------------------------------------------------------ views
    def state(self, b: int) -> SlungState:
        """A copy of system b's physical state."""
        return SlungState.from_array(self.S[b].copy())

    def reason(self, b: int, truncated: bool = False) -> str:
        r = REASONS[int(self.code[b])]
        return r if r or not truncated else "time_limit"


def _num_threads() -> int:
    import numba

    return numba.get_num_threads()
