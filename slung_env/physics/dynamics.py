"""Dynamics of n quadrotors carrying a rigid-body payload on rigid massless links or on
tension-only cables (``SystemParams.link_model``).

The model of Lee, Sreenath & Kumar (CDC 2013) in its corrected form
(``shared/spec/physics.md``). The equations live once, in the compiled kernel
``slung_env.physics.kernel``; this module is its user-facing API, batched on an optional leading
axis B.

Conventions
-----------
* Inertial frame: e1, e2 horizontal, **e3 points DOWN**; gravity is ``+g e3``. Altitude is
  ``-x[2]``. ``hat(a) b = a x b``.
* Units: SI (m, s, kg, N, N m, rad).
* Payload: position ``x0`` and velocity ``v0`` (inertial), attitude ``R0`` in SO(3) (body
  to inertial), angular velocity ``Omega0`` (payload body frame).
* Link i: unit vector ``q_i`` (inertial) FROM quad i TO its attachment point ``rho_i``
  (payload body frame): hanging below a quad, ``q_i = +e3``. ``omega_i`` is its angular
  velocity (inertial), kept perpendicular to ``q_i``.
* Quad i: attitude ``R_i`` (body to inertial), body rate ``Omega_i``, total thrust
  ``f_i`` (N) along ``-R_i e3`` (thrust force ``u_i = -f_i R_i e3``), body moment ``M_i``
  (N m, quad body frame).
* Quad positions are derived: ``x_i = x0 + R0 rho_i - l_i q_i``.
* Tension ``T_i`` (N) is positive when the link pulls; a rigid link may push, a cable
  cannot.
* Cables (``link_model="cable"``, ``docs/cables.md``): the quad's position ``x_i`` and
  velocity ``v_i`` are states; cable i of rest length ``l_i`` joins ``x_i`` to the
  attachment point ``p_i = x0 + R0 rho_i`` with ``T_i = max(0, k_i (d_i - l_i) + c_i d'_i)``
  where ``d_i = |x_i - p_i| > l_i``, else 0.

State layout
------------
``SlungState`` wraps one packed float64 array ``data`` of shape ``(18 + 18 n,)`` or
``(B, 18 + 18 n)``; its fields are views into it::

    x0 (3) v0 (3) R0 (3x3) Omega0 (3) | then per quad: q (3) omega (3) R (3x3) Omega (3)

with cables the per-quad block is ``x (3) v (3) R (3x3) Omega (3)`` (``fields.quad_fields``).

Integrator
----------
``step`` is classical RK4 with the inputs held constant, followed by re-projection onto the
manifold (Newton-Schulz polar iterations for every rotation, normalisation of ``q`` and
removal of ``q . omega``). The error of the default step is reported by
``benchmarks/bench_physics.py``.
"""

from __future__ import annotations

import math
import os

import numpy as np

from . import kernel
from .. import fields as _L
from ..params import SystemParams

#: Default integrator step (s): the env's default physics step (25 Hz control, 8 substeps).
DEFAULT_DT = 0.005
#: Batches at least this large run on all cores (``numba.prange``); smaller run serially.
PARALLEL_MIN_BATCH = int(os.environ.get("SLUNG_PARALLEL_MIN_BATCH", "256"))

_PAYLOAD_FIELDS = ("x0", "v0", "R0", "Omega0")


def _fields(link_model: str) -> tuple:
    return _PAYLOAD_FIELDS + tuple(_L.quad_fields(link_model))


def _n_of(D: int) -> int:
    n, r = divmod(D - _L.PAYLOAD_DIM, _L.QUAD_DIM)
    if r or n < 1:
        raise ValueError(f"packed state length must be 18 + 18 n with n >= 1, got {D}")
    return n


class SlungState:
    """State of the whole system (or a batch of B systems) as views on one packed array.

    Build it from fields, ``SlungState(x0, v0, R0, Omega0, q, omega, R, Omega)`` (rigid
    links) or ``SlungState.cable(x0, v0, R0, Omega0, x, v, R, Omega)`` (cables), with
    unbatched shapes (3,), (3,), (3,3), (3,), (n,3), (n,3), (n,3,3), (n,3) or the same with a
    leading B, or wrap a packed array with ``SlungState.from_array(data, link_model)``. The
    fields are writable views of ``data``; ``link_model`` names which per-quad fields it
    has (``fields.quad_fields``).
    """

    __slots__ = ("data", "_link")

    def __init__(self, x0, v0, R0, Omega0, q, omega, R, Omega):
        self._build("rigid", (x0, v0, R0, Omega0, q, omega, R, Omega))

    @classmethod
    def cable(cls, x0, v0, R0, Omega0, x, v, R, Omega) -> "SlungState":
        """A cable-model state: payload fields, then each quad's position ``x`` (m) and
        velocity ``v`` (m/s, inertial), attitude ``R`` and body rate ``Omega``."""
        obj = cls.__new__(cls)
        obj._build("cable", (x0, v0, R0, Omega0, x, v, R, Omega))
        return obj

    def _build(self, link_model: str, values: tuple) -> None:
        names = _fields(link_model)
        first = np.asarray(values[4], dtype=np.float64)
        if first.ndim not in (2, 3) or first.shape[-1] != 3:
            raise ValueError(f"{names[4]} must have shape (n, 3) or (B, n, 3), got {first.shape}")
        batch, n = first.shape[:-2], first.shape[-2]
        expect = dict(zip(names, ((3,), (3,), (3, 3), (3,), (n, 3), (n, 3), (n, 3, 3), (n, 3))))
        data = np.empty(batch + (_L.physics_state_dim(n),))
        state = SlungState.from_array(data, link_model)
        for name, value in zip(names, values):
            arr = np.asarray(value, dtype=np.float64)
            if arr.shape != batch + expect[name]:
                raise ValueError(f"{name} must have shape {batch + expect[name]}, got {arr.shape}")
            getattr(state, name)[...] = arr
        self.data = data
        self._link = link_model

    @classmethod
    def from_array(cls, data: np.ndarray, link_model: str = "rigid") -> "SlungState":
        """Wrap a packed (18 + 18 n,) or (B, 18 + 18 n) float64 array (no copy) of the
        ``link_model``'s layout."""
        data = np.asarray(data, dtype=np.float64)
        if data.ndim not in (1, 2):
            raise ValueError(f"packed state must be 1-D or 2-D (B, D), got shape {data.shape}")
        _n_of(data.shape[-1])
        _L.quad_fields(link_model)                  # a known model, else ValueError
        obj = cls.__new__(cls)
        obj.data = data
        obj._link = link_model
        return obj

    @property
    def link_model(self) -> str:
        """``"rigid"`` or ``"cable"``: the layout of the per-quad fields."""
        return getattr(self, "_link", "rigid")

    # ------------------------------------------------------------------ shapes
    @property
    def n(self) -> int:
        return _n_of(self.data.shape[-1])

    @property
    def batch_shape(self) -> tuple:
        return self.data.shape[:-1]

    @property
    def batched(self) -> bool:
        return self.data.ndim == 2

    # ------------------------------------------------------------------ fields (views)
    # offsets and sizes from the one table, ``slung_env.fields``
    def _payload(self, name: str):
        o, k = _L.PAYLOAD_FIELDS[name]
        return self.data[..., o:o + k]

    def _quad(self, name: str):
        return _L.quad_field(self.data, name, self.n, self.link_model)

    @property
    def x0(self):
        return self._payload("x0")

    @property
    def v0(self):
        return self._payload("v0")

    @property
    def R0(self):
        return self._payload("R0").reshape(self.batch_shape + (3, 3))

    @property
    def Omega0(self):
        return self._payload("Omega0")

    @property
    def q(self):
        """Rigid links: the unit link directions (n, 3) (quad to attachment point)."""
        return self._quad("q")

    @property
    def omega(self):
        """Rigid links: the links' angular velocities (n, 3), inertial."""
        return self._quad("omega")

    @property
    def x(self):
        """Cables: the quad positions (n, 3), m, inertial."""
        return self._quad("x")

    @property
    def v(self):
        """Cables: the quad velocities (n, 3), m/s, inertial."""
        return self._quad("v")

    @property
    def R(self):
        return self._quad("R").reshape(self.batch_shape + (self.n, 3, 3))

    @property
    def Omega(self):
        return self._quad("Omega")

    # ------------------------------------------------------------------ helpers
    def copy(self) -> "SlungState":
        return SlungState.from_array(self.data.copy(), self.link_model)

    def __getitem__(self, idx) -> "SlungState":
        """Index the batch axis (``state[b]`` is system b)."""
        if not self.batched:
            raise IndexError("an unbatched SlungState has no batch axis to index")
        return SlungState.from_array(self.data[idx], self.link_model)

    def __len__(self) -> int:
        if not self.batched:
            raise TypeError("an unbatched SlungState has no length")
        return self.data.shape[0]

    @staticmethod
    def stack(states) -> "SlungState":
        """Stack unbatched states of equal n (and link model) into a batch."""
        states = list(states)
        models = {s.link_model for s in states}
        if len(models) > 1:
            raise ValueError(f"cannot stack states of different link models {sorted(models)}")
        return SlungState.from_array(np.stack([s.data for s in states]), models.pop())

    def as_dict(self) -> dict:
        """Field name -> copy of its array."""
        return {k: np.array(getattr(self, k)) for k in _fields(self.link_model)}

    def __repr__(self) -> str:
        extra = "" if self.link_model == "rigid" else ", link_model='cable'"
        return f"SlungState(n={self.n}, batch_shape={self.batch_shape}{extra})"


def _wrap(data: np.ndarray, params: SystemParams) -> SlungState:
    """A ``SlungState`` of ``params``' link model around the kernel's fresh array ``data``
    (no re-validation)."""
    out = SlungState.__new__(SlungState)
    out.data = data
    out._link = params.link_model
    return out


# --------------------------------------------------------------------------- argument checks
def _rows(state: SlungState, params: SystemParams) -> np.ndarray:
    if not isinstance(state, SlungState):
        raise TypeError(f"state must be a SlungState, got {type(state).__name__}")
    D = 18 + 18 * params.n                      # params.state_dim, without the property call
    if state.data.shape[-1] != D:
        raise ValueError(f"state has n={state.n} quads but params has n={params.n}")
    if state.link_model != params.link_model:
        raise ValueError(f"state is of the {state.link_model!r} link model but params has "
                         f"link_model={params.link_model!r}")
    return np.ascontiguousarray(state.data.reshape(-1, D))


def _checked_inputs(params: SystemParams, state: SlungState, f, M):
    """Thrusts f (..., n) N and moments M (..., n, 3) N m as float64 arrays of the state's
    batch shape (else ``ValueError`` naming the one that is wrong)."""
    n = params.n
    batch = state.data.shape[:-1]
    f, M = _real("f", f), _real("M", M)
    if f.shape != batch + (n,):
        raise ValueError(f"f must have shape {batch + (n,)}, got {f.shape}")
    if M.shape != batch + (n, 3):
        raise ValueError(f"M must have shape {batch + (n, 3)}, got {M.shape}")
    return f, M


def _real(name: str, x) -> np.ndarray:
    """``x`` as float64, refusing complex, string or object values by name (numpy would
    drop an imaginary part with a warning). A read-only array (``np.broadcast_to``'s, say)
    comes back as a writable copy: numba types an array's writability, so the compiled
    step would compile once more for it."""
    if np.iscomplexobj(x) or np.asarray(x).dtype.kind not in "biuf":
        raise ValueError(f"{name} must be real numbers, got {x!r}")
    a = np.asarray(x, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def _finite_inputs(S: np.ndarray, f: np.ndarray, M: np.ndarray) -> None:
    """``ValueError`` naming the first of the state, ``f`` and ``M`` that is not finite."""
    for name, a in (("state", S), ("f (thrusts, N)", f), ("M (body moments, N m)", M)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be finite")


def _inputs(params: SystemParams, state: SlungState, f, M, B: int) -> np.ndarray:
    """Pack thrusts f (..., n) and moments M (..., n, 3) into the kernel's U (B, n, 4)."""
    n = params.n
    f, M = _checked_inputs(params, state, f, M)
    U = np.empty((B, n, 4))
    U[..., 0] = f.reshape(B, n)
    U[..., 1:] = M.reshape(B, n, 3)
    return U


def packed_params(params: SystemParams) -> np.ndarray:
    """The kernel's parameter array (1, LP) of ``params`` (read-only; cached on the frozen
    params object). Stack rows of several systems for per-system parameters."""
    P = params.__dict__.get("_kernel_params")
    if P is None:
        P = kernel.pack_params(params)[None]
        P.setflags(write=False)
        object.__setattr__(params, "_kernel_params", P)
    return P



def _one_system(params: SystemParams) -> tuple:
    """``(packed_params, state shape, f shape, M shape, kernel.link_arg)`` of one
    unbatched system (the
    checks of ``step``'s one-system path; cached on the frozen params object)."""
    n = params.n
    one = (packed_params(params), (_L.physics_state_dim(n),), (n,), (n, 3),
           kernel.link_arg(params.link_model))
    object.__setattr__(params, "_one_system", one)
    return one


# --------------------------------------------------------------------------- public API
#: ``advance``'s default link model: the one of its packed parameters.
_MODEL_OF_P = object()


def advance(S: np.ndarray, U: np.ndarray, P: np.ndarray, dt: float, substeps: int = 1,
            wrench: np.ndarray | None = None, attached: np.ndarray | None = None,
            cab=_MODEL_OF_P) -> None:
    """Advance packed states ``S`` (B, D) **in place** by ``substeps`` RK4 steps of ``dt``.

    The batched core every task uses; no copies and no checks beyond numba's types.
    ``U`` (B, n, 4) holds ``(f_i, M_i)`` per quad; ``P`` (1 or B, LP) the packed
    parameters (``packed_params``); ``wrench`` (1 or B, 6 + 6 n) external forces and
    torques (``slung_env.fields`` "wrench"); ``attached`` (1 or B, n) 1.0 / 0.0 per quad.
    None (the default) means no external wrench / every quad attached. All C-contiguous
    float64; everything is held constant over the call. ``cab``: the link model's
    ``kernel.link_arg`` (rigid links compile no cable code); by default ``P``'s.
    """
    B = S.shape[0]
    if cab is _MODEL_OF_P:
        cab = kernel.link_arg_of(P)
    if B >= PARALLEL_MIN_BATCH:
        kernel.step_parallel(S, U, P, dt, substeps, _nchunks(B), wrench, attached, cab)
    elif kernel.rows_only(B):
        kernel.step_serial_rows(S, U, P, dt, substeps, wrench, attached, cab)
    else:
        kernel.step_serial(S, U, P, dt, substeps, wrench, attached, cab)


def step_packed(params: SystemParams, S: np.ndarray, U: np.ndarray, dt: float,
                substeps: int = 1) -> None:
    """Advance packed states ``S`` (B, D) of one shared ``params`` **in place** by
    ``substeps`` RK4 steps of ``dt`` (``advance`` without wrench or releases).

    ``U`` (B, n, 4) holds ``(f_i, M_i)`` per quad, C-contiguous float64.
    """
    one = params.__dict__.get("_one_system") or _one_system(params)
    advance(S, U, one[0], dt, substeps, None, None, one[4])


def _nchunks(B: int) -> int:
    import numba

    return max(1, min(B, 8 * numba.get_num_threads()))


def step(params: SystemParams, state: SlungState, f, M, dt: float = DEFAULT_DT,
         substeps: int = 1) -> SlungState:
    """The state after ``substeps`` RK4 steps of ``dt`` (s) with thrusts ``f`` (N) and
    moments ``M`` (N m) held constant; re-projected onto SO(3) and S^2. Returns a new state.
    """
    dt = float(dt)
    if not 0.0 < dt < math.inf:                 # also refuses NaN
        raise ValueError(f"dt must be a finite number > 0 (s), got {dt!r}")
    if substeps != 1 and (int(substeps) != substeps or substeps < 1):
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    one = params.__dict__.get("_one_system") or _one_system(params)
    data = state.data if isinstance(state, SlungState) else None
    if data is not None and data.shape == one[1] and state.link_model == params.link_model:
        # one system: one compiled call on the 1-D arrays (no reshapes, no packing here);
        # the compiled step checks that they are finite
        f, M = _real("f", f), _real("M", M)
        if f.shape != one[2]:
            raise ValueError(f"f must have shape {one[2]}, got {f.shape}")
        if M.shape != one[3]:
            raise ValueError(f"M must have shape {one[3]}, got {M.shape}")
        return _wrap(kernel.step_copy1(data, f, M, one[0], dt, int(substeps), one[4]), params)
    S = _rows(state, params)
    f, M = _checked_inputs(params, state, f, M)
    n = params.n
    B = S.shape[0]
    if B >= PARALLEL_MIN_BATCH:                 # big batches: the parallel path
        _finite_inputs(S, f, M)
        S = S.copy()
        step_packed(params, S, _inputs(params, state, f, M, B), dt, int(substeps))
    else:                                       # one compiled call: copy, pack, step
        S = kernel.step_copy(S, np.ascontiguousarray(f.reshape(B, n)),
                             np.ascontiguousarray(M.reshape(B, n, 3)), packed_params(params),
                             dt, int(substeps), kernel.link_arg(params.link_model))
    return _wrap(S.reshape(state.data.shape), params)  # the kernel's fresh float64 array


def derivatives(params: SystemParams, state: SlungState, f, M) -> SlungState:
    """Time derivatives of every field, returned in a ``SlungState`` of the same layout
    (``.x0`` holds dx0/dt, ``.R0`` holds dR0/dt, and so on)."""
    S = _rows(state, params)
    U = _inputs(params, state, f, M, S.shape[0])
    _finite_inputs(S, U[..., 0], U[..., 1:])
    dS = np.empty_like(S)
    kernel.derivatives_batch(S, U, packed_params(params), dS, None, None,
                             kernel.link_arg(params.link_model))
    return SlungState.from_array(dS.reshape(state.data.shape), params.link_model)


def tensions(params: SystemParams, state: SlungState, f, M=None) -> np.ndarray:
    """Link tensions T (N), shape (n,) or (B, n); positive when the link pulls.

    ``M`` does not enter the tensions (moments act on the quad attitudes only); it is
    accepted so the call mirrors ``derivatives``. A cable's tension depends on the state
    alone (``f`` is checked, not used).
    """
    S = _rows(state, params)
    if M is None:
        M = np.zeros(state.batch_shape + (params.n, 3))
    U = _inputs(params, state, f, M, S.shape[0])
    _finite_inputs(S, U[..., 0], U[..., 1:])
    T = np.empty((S.shape[0], params.n))
    kernel.tensions_batch(S, U, packed_params(params), T, None, None,
                          kernel.link_arg(params.link_model))
    return T.reshape(state.batch_shape + (params.n,))


def quad_positions(params: SystemParams, state: SlungState) -> np.ndarray:
    """Quad positions (m, inertial): (n, 3) or (B, n, 3); with rigid links
    ``x_i = x0 + R0 rho_i - l_i q_i``, with cables the state's ``x``."""
    return quad_positions_velocities(params, state)[0]


def quad_positions_velocities(params: SystemParams, state: SlungState):
    """Quad positions (m) and velocities (m/s), inertial, each (n, 3) or (B, n, 3)."""
    S = _rows(state, params)
    X = np.empty((S.shape[0], params.n, 3))
    V = np.empty_like(X)
    kernel.quad_pos_vel_batch(S, packed_params(params), X, V, kernel.link_arg(params.link_model))
    shape = state.batch_shape + (params.n, 3)
    return X.reshape(shape), V.reshape(shape)


def energy(params: SystemParams, state: SlungState):
    """Total mechanical energy (J): kinetic energy of payload and quads (translation and
    rotation) plus gravitational potential ``-g e3 . (m0 x0 + sum m_i x_i)``, plus, with
    cables, their elastic energy ``sum k_i max(0, d_i - l_i)^2 / 2``."""
    S = _rows(state, params)
    E = np.empty(S.shape[0])
    kernel.energy_batch(S, packed_params(params), E, kernel.link_arg(params.link_model))
    return E.reshape(state.batch_shape) if state.batched else float(E[0])


def constraint_errors(state: SlungState) -> dict:
    """Largest violation of each manifold constraint (over the batch and quads): the
    rotations, and with rigid links ``|q_i| = 1`` and ``q_i . omega_i = 0``."""
    I = np.eye(3)
    R0, R = state.R0, state.R
    err = lambda X: np.max(np.abs(np.swapaxes(X, -1, -2) @ X - I))  # noqa: E731
    out = {
        "R0_orthogonality": float(err(R0)),
        "R0_det": float(np.max(np.abs(np.linalg.det(R0) - 1.0))),
        "R_orthogonality": float(err(R)),
        "R_det": float(np.max(np.abs(np.linalg.det(R) - 1.0))),
    }
    if state.link_model == "rigid":
        out["q_norm"] = float(np.max(np.abs(np.linalg.norm(state.q, axis=-1) - 1.0)))
        out["q_dot_omega"] = float(np.max(np.abs(np.sum(state.q * state.omega, axis=-1))))
    return out


#: The largest ``omega dt`` (rad) of a system's fastest mode that ``EnvConfig.check`` takes
#: (``omega`` an upper bound, ``fastest_mode``): RK4's phase error per step is about
#: ``(omega dt)^5 / 120`` (8e-3 rad here) and its amplitude loss ``(omega dt)^6 / 144``
#: (0.7 %); its stability limit, ``2 sqrt 2``, is far beyond.
RK4_MAX_PHASE = 1.0


def fastest_mode(params: SystemParams, max_thrust: float) -> tuple:
    """``(omega, what)``: an upper bound (rad/s) on the frequency of the system's fastest
    mode near hover, and which mode it is. Each link couples quad i to the payload through
    the reciprocal mass ``1/m_i + 1/m0 + |rho_i|^2 / min eig J0`` (an upper bound on the
    reduced mass's reciprocal along any direction at the attachment point). Cables: the
    axial mode, ``sqrt(k_i / m_eff)``, or ``c_i / m_eff`` if it is overdamped. Rigid links:
    the link's swing under a thrust of at most ``max_thrust`` (N), ``sqrt(f / (l_i m_eff))``.
    """
    J0min = float(np.min(np.linalg.eigvalsh(params.J0)))
    inv_m = 1.0 / params.m + 1.0 / params.m0 + np.sum(params.rho ** 2, axis=1) / J0min
    if params.cable:
        w = np.maximum(np.sqrt(params.cable_stiffness * inv_m), params.cable_damping * inv_m)
        what = "the cable's axial mode"
    else:
        w = np.sqrt(float(max_thrust) * inv_m / params.l)
        what = "the link's swing under full thrust"
    return float(np.max(w)), what


def links(params: SystemParams, state: SlungState):
    """Each link as observations and controllers see it, for either model: ``(q, omega)``,
    each (n, 3) or (B, n, 3), inertial (``kernel.link_row``). Rigid links: the state's
    unit directions and angular velocities. Cables: ``q_i = (p_i - x_i) / l_i`` (quad to
    attachment point in units of the rest length: unit when just taut, finite when slack)
    and ``omega_i = q_i x dq_i/dt``."""
    S = _rows(state, params)
    Q = np.empty((S.shape[0], params.n, 3))
    W = np.empty_like(Q)
    kernel.links_batch(S, packed_params(params), Q, W, kernel.link_arg(params.link_model))
    shape = state.batch_shape + (params.n, 3)
    return Q.reshape(shape), W.reshape(shape)


def link_directions(params: SystemParams, state: SlungState) -> np.ndarray:
    """Unit link directions (quad to attachment point), (n, 3) or (B, n, 3), inertial, for
    either model: rigid links' ``q``, cables' ``links`` direction normalised (e3 for a
    quad within 1e-12 l of its attachment point)."""
    q, _ = links(params, state)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    out = q / np.maximum(norm, 1e-12)
    out[norm[..., 0] < 1e-12] = (0.0, 0.0, 1.0)
    return out


def cable_stretch(params: SystemParams, state: SlungState) -> np.ndarray:
    """Cables: each cable's length minus its rest length, ``d_i - l_i`` (m; negative when
    slack), (n,) or (B, n)."""
    if not params.cable:
        raise ValueError("cable_stretch needs params with link_model='cable'")
    q, _ = links(params, state)
    return (np.linalg.norm(q, axis=-1) - 1.0) * params.l


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of the rotation Ra^T Rb, over any leading axes; accurate near zero
    (uses ``|Ra - Rb|_F = 2 sqrt(2) sin(angle / 2)`` rather than an arccos of the trace)."""
    d = np.linalg.norm((Ra - Rb).reshape(Ra.shape[:-2] + (9,)), axis=-1)
    return 2.0 * np.arcsin(np.minimum(d / (2.0 * np.sqrt(2.0)), 1.0))


def vector_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit vectors a and b (last axis); accurate near zero
    (``|a - b| = 2 sin(angle / 2)``)."""
    return 2.0 * np.arcsin(np.minimum(np.linalg.norm(a - b, axis=-1) / 2.0, 1.0))


# --------------------------------------------------------------------------- hover
def hover_state(params: SystemParams, x0=(0.0, 0.0, 0.0), link_tilt: float = 0.0,
                q=None) -> SlungState:
    """The hover equilibrium: payload at ``x0`` (m) with ``R0 = I``, all velocities zero.

    Default (``link_tilt = 0``, ``q`` None): links vertical (``q_i = e3``, quads directly
    above their attachment points), identity attitudes.

    ``link_tilt`` (rad, in [0, pi/2)): links tilted by that angle radially outward from
    the payload's centre of mass (``design.layouts.link_directions``); ``q`` (n, 3): any
    given unit link directions instead. Then each quad's attitude is aligned with its
    required thrust, ``f_i R_i e3 = m_i g e3 + T_i q_i`` (``T`` from ``hover_tensions``),
    with its heading ``R_i e1`` the inertial x axis projected onto the plane normal to
    ``R_i e3`` (the heading closest to e1; the geometric controller's choice too). See
    ``docs/tilted_links.md``.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (3,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be 3 finite numbers (m), got {x0!r}")
    n = params.n
    q_dir = _link_directions(params, link_tilt, q)
    if q_dir is None:
        q = np.zeros((n, 3))
        q[:, 2] = 1.0
        s = SlungState(x0, np.zeros(3), np.eye(3), np.zeros(3), q, np.zeros((n, 3)),
                       np.broadcast_to(np.eye(3), (n, 3, 3)), np.zeros((n, 3)))
    else:
        thrust = _thrust_vectors(params, q_dir)
        R = thrust_attitudes(thrust / np.linalg.norm(thrust, axis=1, keepdims=True))
        s = SlungState(x0, np.zeros(3), np.eye(3), np.zeros(3), q_dir, np.zeros((n, 3)), R,
                       np.zeros((n, 3)))
    if not params.cable:
        return s
    return cable_states(params, s, hover_tensions(params, link_tilt, q))


def cable_states(params: SystemParams, rigid: SlungState, T) -> SlungState:
    """The cable-model states (of ``params``, link_model "cable") that place each quad
    along the links of the rigid-link states ``rigid`` at the stretched length
    ``l_i + T_i / k_i``, with the payload, the attitudes and the links' angular velocities
    of ``rigid`` (each cable turns as the rigid link did, at constant length):
    ``x_i = p_i - L_i q_i``, ``v_i = p'_i - L_i (omega_i x q_i)``. ``T`` (N; (n,) or
    (B, n)) are the tensions to stretch by: the static hover tensions give the exact
    static hover (``hover_state``) and the task resets."""
    if not params.cable:
        raise ValueError("cable_states needs params with link_model='cable'")
    S = np.array(rigid.data, dtype=np.float64).reshape(-1, params.state_dim)
    r = SlungState.from_array(S)
    L = params.l + np.asarray(T, dtype=np.float64) / params.cable_stiffness    # (n,) | (B, n)
    L = np.broadcast_to(L, (S.shape[0], params.n))[..., None]
    R0 = r.R0
    Om0 = r.Omega0
    p = r.x0[:, None] + np.einsum("bij,nj->bni", R0, params.rho)
    pd = r.v0[:, None] + np.einsum("bij,bnj->bni", R0, np.cross(Om0[:, None], params.rho))
    x = p - L * r.q
    v = pd - L * np.cross(r.omega, r.q)
    out = SlungState.from_array(S.copy(), "cable")
    out.x[...] = x
    out.v[...] = v
    return SlungState.from_array(out.data.reshape(rigid.data.shape), "cable")


def hover_tensions(params: SystemParams, link_tilt: float = 0.0, q=None) -> np.ndarray:
    """Static link tensions T (N) holding the payload at hover.

    Links vertical (the default): solves ``sum T_i = m0 g`` and ``sum T_i rho_i,xy = 0``
    (zero net moment about the payload centre of mass) with ``T >= 0``, taking the
    minimum-norm solution where several exist. Raises ``ValueError`` where none exists: the
    payload centre of mass lies outside the convex hull of the attachment points.

    Tilted (``link_tilt`` rad, radially outward) or given directions ``q`` (n, 3): the
    6 x n static balance of the payload (``R0 = I``), force and moment about its centre
    of mass, horizontal components included::

        sum_i T_i q_i = m0 g e3,        sum_i T_i rho_i x q_i = 0,

    solved for the minimum-norm ``T >= 0`` (``min_norm_nonneg``); ``ValueError`` where no
    non-negative solution exists (e.g. radial tilts of an irregular triangle, or links
    whose lines of action cannot balance the weight).
    """
    q_dir = _link_directions(params, link_tilt, q)
    if q_dir is None:
        A = np.vstack([np.ones(params.n), params.rho[:, 0], params.rho[:, 1]])
        b = np.array([params.m0 * params.g, 0.0, 0.0])
        return min_norm_nonneg(A, b, what="hover tensions", hint=(
            "no non-negative link tensions hold the payload at hover: its centre of mass "
            "(the origin of the payload frame) lies outside the convex hull of the "
            f"attachment points rho[:, :2] = {params.rho[:, :2].round(6).tolist()}"))
    return static_tensions(params, q_dir)


def static_tensions(params: SystemParams, q) -> np.ndarray:
    """Minimum-norm non-negative tensions T (N) of links along unit directions ``q``
    (n, 3; inertial, payload at ``R0 = I``) that hold the payload still: the 6 x n balance
    ``[q_i; rho_i x q_i] T = (m0 g e3, 0)``. ``ValueError`` where none exists."""
    q = _check_directions(params, q)
    A = np.vstack([q.T, np.cross(params.rho, q).T])
    b = np.zeros(6)
    b[2] = params.m0 * params.g
    return min_norm_nonneg(A, b, what="static link tensions", hint=(
        "no non-negative link tensions along the given link directions hold the payload "
        "still (force and moment about its centre of mass, horizontal components included): "
        f"q = {q.round(6).tolist()}, rho = {params.rho.round(6).tolist()}"))


def hover_thrusts(params: SystemParams, link_tilt: float = 0.0, q=None) -> np.ndarray:
    """Thrust f_i (N) of each quad at hover: ``m_i g + T_i`` with vertical links (the
    default), ``|m_i g e3 + T_i q_i|`` with tilted (``link_tilt``, rad) or given (``q``)
    links; T from ``hover_tensions``."""
    q_dir = _link_directions(params, link_tilt, q)
    if q_dir is None:
        return params.m * params.g + hover_tensions(params)
    return np.linalg.norm(_thrust_vectors(params, q_dir), axis=1)


def thrust_attitudes(b3: np.ndarray, heading=(1.0, 0.0, 0.0)) -> np.ndarray:
    """Attitudes R (n, 3, 3) with ``R e3 = b3`` (unit rows of ``b3``, (n, 3)) and
    ``R e1`` the ``heading`` (inertial) projected onto the plane normal to ``b3`` (e2 where
    the heading is within 1e-6 of ``b3``'s line). ``b3 = e3`` gives the identity."""
    b3 = np.asarray(b3, dtype=np.float64)
    h = np.asarray(heading, dtype=np.float64)
    b1 = h[None] - (b3 @ h)[:, None] * b3
    nb = np.linalg.norm(b1, axis=1)
    bad = nb <= 1e-6
    if np.any(bad):
        e2 = np.array([0.0, 1.0, 0.0])
        b1[bad] = e2 - (b3[bad] @ e2)[:, None] * b3[bad]
        nb[bad] = np.linalg.norm(b1[bad], axis=1)
    b1 /= nb[:, None]
    b2 = np.cross(b3, b1)
    return np.stack([b1, b2, b3], axis=-1)


def _thrust_vectors(params: SystemParams, q: np.ndarray) -> np.ndarray:
    """``f_i R_i e3 = m_i g e3 + T_i q_i`` (n, 3) at the static hover with directions q."""
    T = static_tensions(params, q)
    v = T[:, None] * q
    v[:, 2] += params.m * params.g
    return v


def _link_directions(params: SystemParams, link_tilt, q):
    """The hover link directions (n, 3), or None for the vertical default (links
    ``e3``: the original, bit-identical code path)."""
    from ..design.layouts import check_link_tilt, link_directions

    theta = check_link_tilt(link_tilt)
    if q is not None:
        if theta != 0.0:
            raise ValueError("give either link_tilt or q (link directions), not both")
        q = _check_directions(params, q)
        return None if np.all(q == np.array([0.0, 0.0, 1.0])) else q
    return None if theta == 0.0 else link_directions(params.rho, theta)


def _check_directions(params: SystemParams, q) -> np.ndarray:
    try:
        q = np.array(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"q (link directions) must be numeric, got {q!r}") from None
    if q.shape != (params.n, 3) or not np.all(np.isfinite(q)):
        raise ValueError(f"q (link directions) must be a finite array of shape "
                         f"({params.n}, 3), got shape {q.shape}")
    err = np.abs(np.linalg.norm(q, axis=1) - 1.0)
    if np.any(err > 1e-9):
        raise ValueError(f"q (link directions) must be unit vectors (|q_i| = 1 to 1e-9), got "
                         f"norms {np.linalg.norm(q, axis=1).round(12).tolist()}")
    return q


def min_norm_nonneg(A: np.ndarray, b: np.ndarray, what: str = "solution", hint: str = "",
                    tol: float = 1e-12) -> np.ndarray:
    """argmin |x|^2 subject to A x = b, x >= 0 (exact, by a primal active-set method).

    Each iterate solves the equality-constrained least-norm problem on the free set
    exactly (to rounding), so a feasible answer satisfies ``A x = b`` to machine precision.
    Feasibility is checked first with an LP (scipy's HiGHS); ``ValueError(hint)`` if none.
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    k, n = A.shape
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    scale = max(1.0, float(np.max(np.abs(b))))
    if np.min(x) >= -tol * scale and np.allclose(A @ x, b, rtol=0, atol=1e-9 * scale):
        return np.maximum(x, 0.0)
    from scipy.optimize import linprog  # only needed off the easy path

    lp = linprog(np.zeros(n), A_eq=A, b_eq=b, bounds=[(0, None)] * n, method="highs")
    if lp.status != 0:
        raise ValueError(hint or f"no non-negative {what} exists")
    # primal active-set (Nocedal & Wright, alg. 16.3) with identity Hessian, from the LP vertex
    x = np.maximum(lp.x, 0.0)
    active = set(np.flatnonzero(x <= tol * scale))
    for _ in range(10 * n + 10):
        free = np.array([i for i in range(n) if i not in active], dtype=int)
        # step p minimising |x + p|^2 with A p = 0 and p_i = 0 on the active set
        Af = A[:, free]
        target = np.zeros(n)
        target[free] = _least_norm(Af, b)
        p = target - x
        if np.max(np.abs(p)) <= tol * scale:
            # stationary: multipliers of the active bounds must be >= 0
            nu = np.linalg.lstsq(Af.T, x[free], rcond=None)[0]
            lam = x - A.T @ nu
            act = sorted(active)
            if not act or min(lam[act]) >= -tol * scale:
                return np.maximum(x, 0.0)
            active.discard(act[int(np.argmin(lam[act]))])
            continue
        neg = [i for i in free if p[i] < 0]
        alpha, block = 1.0, None
        for i in neg:
            a_i = -x[i] / p[i]
            if a_i < alpha:
                alpha, block = a_i, i
        x = x + alpha * p
        if block is not None:
            x[block] = 0.0
            active.add(block)
    raise RuntimeError(f"{what}: active-set iteration did not converge")


def _least_norm(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.lstsq(A, b, rcond=None)[0]
