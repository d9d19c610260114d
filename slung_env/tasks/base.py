"""The task template: B independent systems of one scenario over the shared batched core.

``Task`` owns everything that is the same for every scenario: the buffers, the per-system
random streams, partial resets, stepping the physics (``dynamics.advance``, the only
implementation of the equations), the action map, and the per-system arrays the core
takes. A scenario subclasses it and overrides hooks:

================================ ==========================================================
hook                             job
================================ ==========================================================
``observation_dim(n)``           length of one quad's observation (and
                                 ``observation_structure(n)``, its named slices)
``sample_systems(idx)``          per-system draws at reset, before the state (targets,
                                 parameters, failures, ...); default: nothing
``sample_state(idx)``            packed start states (len(idx), D) from the systems' streams
``before_physics()``             per-step changes before the physics step (references,
                                 failures, disturbances); default: nothing
``observe(v)``                   jobs that fill ``v.obs`` and ``v.global_state``
``compute_reward(v)``            jobs that fill ``v.reward_terms`` (named in
                                 ``REWARD_TERMS``) and ``v.reward``
``terminate(v)``                 jobs that set ``v.code`` (a reason index in ``REASONS``)
                                 where the episode ends
``after_update(v)``              Python work after them (default: nothing)
================================ ==========================================================

**Position integral** (``position_integral=True``, any task; off by default): the base
appends ``I``, the integral of the OBSERVED payload position error (the observation's
``position_error`` field, after the sensors and their latency; m s, inertial axes), to every
quad's observation and to the global state, after the task's own fields (names
``"position_integral"`` in ``obs_structure`` / ``state_structure``). ``I = 0`` at reset;
each step ``I += e * control_dt``, clipped per axis to ``+-position_integral_limit``
(anti-windup). A memoryless policy gets the integral action it needs to cancel a steady
disturbance (a mean wind, a mass it was not told about).

``v`` is the task itself (every system) or a view of some rows (partial resets): a hook
reads and writes only ``v``'s arrays, so it never needs to know which. The three middle
hooks return compiled **jobs**, ``(kernel, args)`` pairs with ``kernel(lo, hi, args)`` a
numba function over rows [lo, hi) (``slung_env.batch``): the base runs the measurement and
every hook's jobs in one pass over the batch (one call per thread per step). Before a
task's jobs run on a row, the base's measurement has checked its state and computed the
tensions and the quad positions and velocities (``v.code`` is ``NON_FINITE`` where the state
blew up: jobs skip those rows, whose buffers keep their last finite values).

The hooks' jobs over the whole batch are built once and reused every step (``Task._memo``),
until an attribute of the task is assigned: a job's arguments are the task's buffers
(changed in place) and settings, and a value that changes from step to step goes into a
buffer rather than into the argument tuple. A step whose jobs are the same as the last
one's runs them as resolved then (``batch.Pass``), with no per-step typing of its arguments.

Per-system arrays (1 row = shared by every system, or B rows; None = not in use):

============== ============ ================================================================
array          shape        meaning
============== ============ ================================================================
``P``          (1|B, LP)    packed physical parameters (``set_system_params``)
``target``     (B, 3)       the payload reference position (m, inertial), may move in time
``hover_f``    (1|B, n)     hover share of each quad (N)
``f_max``      (1|B, n)     thrust capability (N)
``M_max``      (1|B, n, 3)  body-moment limits (N m)
``thrust_cap`` None|(B, n)  per-quad thrust cap below ``f_max`` (0: dead motor)
``moment_cap`` None|(B,n,3) per-quad moment cap (N m)
``attached``   None|(B, n)  1.0 attached / 0.0 released (``release``)
``wrench``     None|(B, W)  external forces and torques (``slung_env.fields`` "wrench";
                            ``enable_wrench``)
============== ============ ================================================================

Buffers (updated in place, read by the adapters): ``obs`` (B, n, obs_dim) float32,
``global_state`` (B, global_state_dim) float32, ``reward`` (B,), ``reward_terms``
(B, len(REWARD_TERMS)), ``code`` (B,) termination codes, ``tensions`` (B, n) N,
``quad_pos`` / ``quad_vel`` (B, n, 3), ``inputs`` (B, n, 4) applied ``(f, M)``,
``last_action`` (B, n, 4) normalized, ``t`` (B,) steps since reset, ``S`` (B, D) packed
physics state, ``terminated`` / ``truncated`` (B,) bool the episode ends of the last step
(``advance``; not cleared by a reset).
"""

from __future__ import annotations

from operator import is_

import numpy as np
from numba import njit

from .. import fields as F
from ..batch import Pass, run_jobs
from ..physics import kernel as K
from ..actions import action_map_class
from ..actions.base import nominal_limits
from ..config import EnvConfig, RewardConfig, TaskOptions
from ..physics.dynamics import (SlungState, cable_states, hover_state, hover_tensions,
                                packed_params)
from ..physics.jit import BORROW
from ..seeding import generators

#: The reasons every task has: running, and a state that is no longer finite.
OK, NON_FINITE = 0, 1

#: Action dtypes the action maps take as they are (C-contiguous); others become float64.
_MAPPED_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


# ----------------------------------------------------------------------------- emitting results
@njit(**BORROW)
def _copy2(lo, hi, src, dst):
    """``dst[b, j] = src[b, j]`` for rows [lo, hi) of two (B, m) arrays (scalar loops: a
    per-row slice assignment costs more than the copy at these row sizes)."""
    for b in range(lo, hi):
        for j in range(src.shape[1]):
            dst[b, j] = src[b, j]


@njit(**BORROW)
def copy_rows(lo, hi, args):
    """Rows [lo, hi) of ``src`` copied into ``dst``: ``args = (src, dst)``, two (B, m)
    arrays (an adapter's observations, ``obs`` or ``global_state``, flattened per row)."""
    src, dst = args
    _copy2(lo, hi, src, dst)


@njit(**BORROW)
def emit_info_rows(lo, hi, args):
    """Rows [lo, hi) of the vector envs' step results, copied into their output arrays
    (every 2-D pair (B, m), flattened per row): observations ``O -> Oo`` (``obs`` or
    ``global_state``), reward ``R -> Ro``, tensions ``T -> To``, thrusts and moments
    ``U (B, n, 4) -> Fo (B, n), Mo (B, n, 3)``, quad positions ``X -> Xo``, the payload
    position ``S[:, x0:x0+3] -> Po`` and the reward terms ``C -> Co``."""
    O, Oo, R, Ro, T, To, U, Fo, Mo, X, Xo, S, x0, Po, C, Co = args
    _copy2(lo, hi, O, Oo)
    _copy2(lo, hi, T, To)
    _copy2(lo, hi, X, Xo)
    _copy2(lo, hi, C, Co)
    for b in range(lo, hi):
        Ro[b] = R[b]
        for i in range(U.shape[1]):
            Fo[b, i] = U[b, i, 0]
            for k in range(3):
                Mo[b, i, k] = U[b, i, 1 + k]
        for k in range(3):
            Po[b, k] = S[b, x0 + k]


# ----------------------------------------------------------------------------- counting steps
# Compiled: at B = 1 a step is bound by per-call costs, and numpy's ufuncs cost more per
# call than a compiled function on these (B,) arrays. Both write into arrays they are
# given (no allocation, no returned array: the cheapest call there is).
@njit(**BORROW)
def count_step(t):
    """``t += 1`` in place (the systems' step counters, (B,) int64)."""
    for b in range(t.shape[0]):
        t[b] += 1


@njit(**BORROW)
def episode_ends(code, t, max_steps, term, trunc):
    """The episode ends into the (B,) booleans ``term`` and ``trunc``: ``code != OK``, and
    ``t >= max_steps`` where not terminated."""
    for b in range(code.shape[0]):
        ended = code[b] != OK
        term[b] = ended
        trunc[b] = t[b] >= max_steps and not ended


# ----------------------------------------------------------------------------- position integral
_O_POS = F.OBS_FIELDS["position_error"][0]


@njit(**BORROW)
def position_integral_rows(lo, hi, args):
    """Rows [lo, hi) of the position integral (module docstring): ``I += dt e`` clipped to
    +-limit (``integrate``) or ``I = 0`` (a reset), e = quad 0's observed position error
    (every quad observes the same one); written to every quad's observation at column
    ``o`` and to the global state at ``g``. Rows whose state is not finite are left."""
    code, O, G, I, o, g, e_off, dt, limit, integrate = args
    n = O.shape[1]
    for b in range(lo, hi):
        if code[b] == NON_FINITE:
            continue
        for k in range(3):
            x = 0.0
            if integrate:
                x = min(max(I[b, k] + dt * O[b, 0, e_off + k], -limit), limit)
            I[b, k] = x
            for i in range(n):
                O[b, i, o + k] = x
            G[b, g + k] = x


def _same(a: tuple, b: tuple) -> bool:
    """Whether two tuples hold the same objects (identity, not equality)."""
    return len(a) == len(b) and all(map(is_, a, b))


# ----------------------------------------------------------------------------- row views
class _Rows:
    """The task's arrays restricted to some systems (gathered copies); per-system arrays of
    one row stay shared. The base scatters ``Task._OUTPUTS`` back after the hooks. A
    read-only array's copy is read-only too: the compiled jobs see the types they see on
    the whole batch (numba types an array's writability), and compile nothing more."""

    def __init__(self, task: "Task", rows: np.ndarray):
        self.B = len(rows)
        self.rows = rows
        for name in task._PER_SYSTEM:
            a = getattr(task, name)
            if a is not None and a.shape[0] != 1:
                c = a[rows]
                c.setflags(write=a.flags.writeable)
                a = c
            setattr(self, name, a)
        for name in task._BATCH:
            setattr(self, name, getattr(task, name)[rows])


# ----------------------------------------------------------------------------- the template
class Task:
    """B independent systems of one scenario, stepped together (see the module docstring).

    ``Task(config, num_envs=1)``: ``config`` an ``EnvConfig`` for this task (its
    ``config.task`` names it). Subclasses set ``name``, ``Options`` / ``Reward`` (the config
    groups they read), ``REASONS`` and ``REWARD_TERMS``, and override the hooks.
    """

    #: the registered name (``slung_env.tasks.register_task`` sets it)
    name = "task"
    #: the config group types this task reads
    Options = TaskOptions
    Reward = RewardConfig
    #: termination reasons, indexed by code (0 = running); subclasses extend the tuple
    REASONS = ("", "non_finite")
    #: names of the reward terms (columns of ``reward_terms``)
    REWARD_TERMS: tuple = ()
    #: resamples before a perturbed reset that starts terminal gives up
    MAX_RESET_TRIES = 100

    _PER_SYSTEM = ("P", "target", "hover_f", "f_max", "M_max", "thrust_cap", "moment_cap",
                   "attached", "wrench")
    _BATCH = ("S", "inputs", "last_action", "obs", "global_state", "tensions", "quad_pos",
              "quad_vel", "reward", "reward_terms", "code", "t")
    _OUTPUTS = ("obs", "global_state", "tensions", "quad_pos", "quad_vel", "reward",
                "reward_terms", "code")

    # ------------------------------------------------------------------ config
    @classmethod
    def default_groups(cls) -> dict:
        """The default config groups of this task (override to change defaults)."""
        return {}

    @classmethod
    def default_config(cls, **fields) -> EnvConfig:
        """This task's default ``EnvConfig`` (flat ``fields`` override it)."""
        return EnvConfig(task=cls.name, **fields)

    @classmethod
    def observation_dim(cls, n: int) -> int:
        raise NotImplementedError

    @classmethod
    def observation_structure(cls, n: int) -> dict:
        """``name -> slice`` of one quad's observation."""
        raise NotImplementedError

    @classmethod
    def global_state_dim(cls, n: int) -> int:
        return F.global_state_dim(n)

    @classmethod
    def global_state_structure(cls, n: int) -> dict:
        return F.global_state_structure(n)

    def _layout(self) -> tuple:
        """This instance's (obs_dim, state_dim, obs structure, state structure) before the
        base's own additions (a task whose layout depends on its config overrides it)."""
        n = self.n
        return (self.observation_dim(n), self.global_state_dim(n),
                self.observation_structure(n), self.global_state_structure(n))

    @property
    def obs_structure(self) -> dict:
        """``name -> slice`` of one quad's observation of THIS task (its config's extras
        included, e.g. ``"position_integral"``)."""
        return dict(self._obs_structure)

    @property
    def state_structure(self) -> dict:
        """``name -> slice`` of this task's global state."""
        return dict(self._state_structure)

    # ------------------------------------------------------------------ construction
    def __init__(self, config: EnvConfig, num_envs: int = 1):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig, got {type(config).__name__}")
        if config.task != self.name:
            raise ValueError(f"config is for task {config.task!r}, not {self.name!r}")
        config.check()
        self.config = config
        self.params = config.system_params
        self.B = B = int(num_envs)
        self.n = n = config.n
        self.action_map = action_map_class(config.action_mode)(config)
        self.obs_dim, self.state_dim, so, ss = self._layout()
        self._obs_structure, self._state_structure = dict(so), dict(ss)
        self._integral = self.pos_integral = None
        if config.options.position_integral:       # appended after the task's own fields
            self._integral = (self.obs_dim, self.state_dim)
            self.pos_integral = np.zeros((B, 3))   # (B, 3) m s; rows gathered on resets
            self._BATCH = type(self)._BATCH + ("pos_integral",)
            self._OUTPUTS = type(self)._OUTPUTS + ("pos_integral",)
            self._obs_structure["position_integral"] = slice(self.obs_dim, self.obs_dim + 3)
            self._state_structure["position_integral"] = slice(self.state_dim,
                                                               self.state_dim + 3)
            self.obs_dim += 3
            self.state_dim += 3
        # per-system arrays
        self.P = packed_params(self.params)
        self.target = np.tile(np.asarray(config.target, dtype=np.float64), (B, 1))
        self.hover_f, self.f_max, self.M_max = nominal_limits(config)
        self.thrust_cap = self.moment_cap = None
        self.attached = None
        self.wrench = None
        # buffers
        self.S = np.zeros((B, self.params.state_dim))
        self.inputs = np.zeros((B, n, 4))
        self.last_action = np.zeros((B, n, 4))
        self.obs = np.zeros((B, n, self.obs_dim), dtype=np.float32)
        self.global_state = np.zeros((B, self.state_dim), dtype=np.float32)
        self.reward = np.zeros(B)
        self.reward_terms = np.zeros((B, len(self.REWARD_TERMS)))
        self.code = np.zeros(B, dtype=np.int64)
        self.tensions = np.zeros((B, n))
        self.quad_pos = np.zeros((B, n, 3))
        self.quad_vel = np.zeros((B, n, 3))
        self.t = np.zeros(B, dtype=np.int64)
        self.terminated = np.zeros(B, dtype=np.bool_)
        self.truncated = np.zeros(B, dtype=np.bool_)
        self._action_shape = (B, n, self.action_map.action_dim)
        self.rngs = [np.random.default_rng() for _ in range(B)]
        self.reset_ranges = config.reset
        self._dt, self._substeps = config.physics_dt, config.timing.substeps
        self._max_steps = config.max_steps
        self._init_realism()

    # ------------------------------------------------------------------ realism
    def _init_realism(self) -> None:
        """The realism pipeline (``slung_env.realism``) if the config switches a model on or
        the action map has an onboard inner loop (``ctbr``); else None, and every path below
        is the plain one. ``S_measured``: the sensors' measured state (None: sensors off,
        the controllers read ``S``)."""
        self.S_measured = None
        self.realism = None
        if self.config.realism.active or getattr(self.action_map, "inner_loop", False):
            from ..realism import Realism

            self.realism = Realism(self)

    def _physics_job(self, substeps: int | None = None) -> tuple:
        """The first job of a step's pass: advance every system one control period
        (``kernel.step_measure``, or the realism pipeline's ``physics_job`` where it is
        on), then measure it. Built before ``t`` counts the step. ``substeps``: advance
        that many physics steps instead (a task that ran the others itself; plain path
        only)."""
        if self.realism is not None:
            return self.realism.physics_job(self.code, self.tensions, self.quad_pos,
                                            self.quad_vel)
        k = self._substeps if substeps is None else int(substeps)
        memo = self._memo()
        job = memo.get(k)
        if job is None:
            job = memo[k] = self._measure_job(self, self.wrench, k)
        return job

    def _measure_job(self, v, E, substeps: int = 0) -> tuple:
        """``substeps`` physics steps of view ``v``'s systems under wrench ``E``, then their
        measurement (finiteness, tensions, quad positions and velocities; 0 substeps: the
        measurement alone, a reset's). One compiled entry for both, so a reset's pass and a
        step's run the same jobs and share one compiled runner: the row-by-row entry where
        the task's whole batch is at most ``kernel.ROW_TAIL`` systems, else the blocked one
        (the same bits), for the task's link model (rigid links compile no cable code)."""
        entry = K.step_measure_rows if K.rows_only(self.B) else K.step_measure
        return (entry, (v.S, v.inputs, v.P, self._dt, substeps, E, v.attached, v.code,
                        v.tensions, v.quad_pos, v.quad_vel, K.link_arg(self.params.link_model)))

    # ------------------------------------------------------------------ per-system setters
    def set_reset_ranges(self, ranges) -> None:
        """Change the reset perturbation ranges of this live task (a ``ResetConfig``, e.g.
        ``config.reset.scaled(0.5)`` for a curriculum); used from the next reset on. The
        config (and so the evaluation protocol) is not changed."""
        from ..config import ResetConfig

        if not isinstance(ranges, ResetConfig):
            raise ValueError(f"reset ranges must be a ResetConfig, got {type(ranges).__name__}")
        self.reset_ranges = ranges

    def set_system_params(self, idx, params, hover_f=None) -> None:
        """Give systems ``idx`` their own physical parameters (a ``SystemParams`` each, with
        this task's n), e.g. for domain randomisation. Their hover shares follow (or are
        ``hover_f`` (len(idx), n), precomputed); the thrust and moment capabilities stay
        the config's."""
        from ..physics.dynamics import hover_thrusts

        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        params = list(params)
        if len(params) != len(idx):
            raise ValueError(f"need one SystemParams per system: {len(idx)} systems, "
                             f"{len(params)} params")
        for p in params:
            if p.n != self.n:
                raise ValueError(f"params must have n = {self.n}, got n = {p.n}")
        if hover_f is None:
            hover_f = [hover_thrusts(p, link_tilt=self.config.system.link_tilt)
                       for p in params]
        self.set_packed_params(idx, [packed_params(p)[0] for p in params], hover_f)

    def set_packed_params(self, idx, rows, hover_f) -> None:
        """``set_system_params`` from packed parameter rows (len(idx), LP) (``kernel.
        pack_params`` layout, e.g. ``randomization.packed_rows``) and their hover shares
        (len(idx), n), N."""
        if self.P.shape[0] == 1:
            self.hover_f = np.repeat(self.hover_f, self.B, axis=0)
        # read-only between writes, like the shared row of ``packed_params``: the kernels
        # then see one array type for P and compile one version for both (written in place:
        # a partial reset costs its rows, not a copy of every system's)
        P = np.repeat(self.P, self.B, axis=0) if self.P.shape[0] == 1 else self.P
        P.setflags(write=True)
        P[idx] = rows
        P.setflags(write=False)
        self.P = P
        self.hover_f[idx] = hover_f

    def cap_quads(self, b, quads, thrust=None, moment=None) -> None:
        """Cap the thrust (N) and/or moments (N m, per axis) of ``quads`` of system(s) ``b``
        below their nominal limits (0 = a dead motor). Reset restores the nominal limits."""
        b = np.atleast_1d(np.asarray(b, dtype=np.int64))
        quads = np.atleast_1d(np.asarray(quads, dtype=np.int64))
        if thrust is not None:
            if self.thrust_cap is None:
                self.thrust_cap = np.broadcast_to(self.f_max, (self.B, self.n)).copy()
            self.thrust_cap[np.ix_(b, quads)] = thrust
        if moment is not None:
            if self.moment_cap is None:
                self.moment_cap = np.broadcast_to(self.M_max, (self.B, self.n, 3)).copy()
            self.moment_cap[np.ix_(b, quads)] = moment

    def release(self, b, quads) -> None:
        """Release ``quads`` of system(s) ``b`` from the payload (a cut link): they leave
        the payload's dynamics (see ``slung_env.physics.kernel``). Reset reattaches them."""
        if self.attached is None:
            self.attached = np.ones((self.B, self.n))
        b = np.atleast_1d(np.asarray(b, dtype=np.int64))
        self.attached[np.ix_(b, np.atleast_1d(quads))] = 0.0

    def enable_wrench(self) -> np.ndarray:
        """Switch on the external-wrench input and return it, (B, 6 + 6 n) zeros
        (``slung_env.fields.wrench_structure``); a disturbance model writes it every step."""
        if self.wrench is None:
            self.wrench = np.zeros((self.B, F.wrench_dim(self.n)))
        return self.wrench

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_job_memo", None)            # compiled addresses: this process's only
        state["_read_only"] = tuple(k for k, v in state.items()
                                    if isinstance(v, np.ndarray) and not v.flags.writeable)
        return state

    def __setstate__(self, state: dict) -> None:
        """A copy's read-only arrays are read-only too (numpy unpickles every array
        writable): numba types an array's writability, so a writable ``P`` would compile
        every job of the physics once more."""
        read_only = state.pop("_read_only", ())
        self.__dict__.update(state)
        for k in read_only:
            getattr(self, k).setflags(write=False)

    # ------------------------------------------------------------------ hooks
    def sample_systems(self, idx: np.ndarray) -> None:
        """Per-system draws at reset, before the state (default: nothing)."""

    def sample_state(self, idx: np.ndarray) -> np.ndarray:
        """Packed start states (len(idx), D) drawn from ``self.rngs[b]`` for b in idx."""
        raise NotImplementedError

    def hover_start(self, idx: np.ndarray, rigid: bool = False) -> np.ndarray:
        """The unperturbed start states (len(idx), D): the hover at each system's target
        (links tilted by the config's ``hover_link_tilt_deg``, ``hover_equilibrium``).
        ``rigid``: in the rigid-link layout whatever the link model (``rigid_hover``),
        for perturbations drawn on the links; ``to_link_model`` turns them into starts."""
        h = self.rigid_hover() if rigid else self.hover_equilibrium()
        S = np.repeat(h.data[None], len(idx), axis=0)
        S[:, F.PAYLOAD_FIELDS["x0"][0]:F.PAYLOAD_FIELDS["x0"][0] + 3] = self.target[idx]
        return S

    def hover_equilibrium(self) -> SlungState:
        """The hover equilibrium at the origin (``dynamics.hover_state`` with the config's
        link tilt; built once; shared parameters ``self.params``). With cables, each is
        stretched by its static tension."""
        h = self.__dict__.get("_hover")
        if h is None:
            h = self._hover = hover_state(self.params, link_tilt=self.config.system.link_tilt)
        return h

    def rigid_hover(self) -> SlungState:
        """The hover equilibrium of the rigid-link twin of ``self.params`` (the same
        system on rigid links of the cables' rest lengths; ``hover_equilibrium`` itself for
        rigid links)."""
        if not self.params.cable:
            return self.hover_equilibrium()
        h = self.__dict__.get("_rigid_hover")
        if h is None:
            p = self.params.replace(link_model="rigid")
            h = self._rigid_hover = hover_state(p, link_tilt=self.config.system.link_tilt)
        return h

    def to_link_model(self, S: np.ndarray) -> np.ndarray:
        """Start states of the task's link model from rigid-layout states S (E, D)
        (perturbed ``rigid_hover`` rows): S itself for rigid links; with cables each quad
        placed along its drawn link at the static stretch of the hover
        (``dynamics.cable_states`` with the hover tensions)."""
        if not self.params.cable:
            return S
        T = self.__dict__.get("_hover_T")
        if T is None:
            T = self._hover_T = hover_tensions(self.params,
                                               link_tilt=self.config.system.link_tilt)
        return cable_states(self.params, SlungState.from_array(S), T).data

    def before_physics(self) -> None:
        """Per-step changes before the physics step (default: nothing)."""

    def observe(self, v) -> tuple:
        """Jobs ``((kernel, args), ...)`` that fill ``v.obs`` and ``v.global_state``."""
        raise NotImplementedError

    def compute_reward(self, v) -> tuple:
        """Jobs that fill ``v.reward_terms`` and ``v.reward``."""
        raise NotImplementedError

    def terminate(self, v) -> tuple:
        """Jobs that set ``v.code`` where an episode ends."""
        raise NotImplementedError

    def after_update(self, v) -> None:
        """Python work after the compiled pass (default: nothing)."""

    # ------------------------------------------------------------------ reset
    def reset(self, idx=None, seeds=None, state: SlungState | None = None,
              perturb: bool = True) -> None:
        """Reset systems ``idx`` (default all). ``seeds`` (one per system, None = keep the
        stream) reseeds their generators. ``state`` starts every one of them from that exact
        ``SlungState``; else ``sample_state`` (if ``perturb``; a start that is already
        terminal is drawn again from the same stream) or the hover at the target. Limits,
        releases and the wrench return to nominal; the last action is the zero action."""
        idx = np.arange(self.B) if idx is None else np.asarray(idx, dtype=np.int64).ravel()
        if state is not None:
            if (not isinstance(state, SlungState) or state.batched or state.n != self.n
                    or state.link_model != self.params.link_model):
                raise ValueError(f"options['state'] must be an unbatched SlungState with "
                                 f"n={self.n} and link_model={self.params.link_model!r}")
            if not np.all(np.isfinite(state.data)):
                raise ValueError("options['state'] must be finite")
        if seeds is not None:           # every seed checked before any stream changes
            for b, rng in zip(idx, generators(seeds, len(idx))):
                if rng is not None:
                    self.rngs[b] = rng
        if self.thrust_cap is not None:
            self.thrust_cap[idx] = np.broadcast_to(self.f_max, (self.B, self.n))[idx]
        if self.moment_cap is not None:
            self.moment_cap[idx] = np.broadcast_to(self.M_max, (self.B, self.n, 3))[idx]
        if self.attached is not None:
            self.attached[idx] = 1.0
        if self.wrench is not None:
            self.wrench[idx] = 0.0
        self.inputs[idx] = 0.0
        self.inputs[idx, :, 0] = np.broadcast_to(self.hover_f, (self.B, self.n))[idx]
        self.last_action[idx] = 0.0
        self.t[idx] = 0
        self.sample_systems(idx)
        if self.realism is not None:
            self.realism.on_reset(idx)
        if state is not None or not perturb:
            self.S[idx] = state.data if state is not None else self.hover_start(idx)
            self.update(idx)
        else:
            todo = idx
            for _ in range(self.MAX_RESET_TRIES):
                self.S[todo] = self.sample_state(todo)
                self.update(todo)
                todo = todo[self.code[todo] != OK]
                if not todo.size:
                    break
            else:
                raise RuntimeError(
                    f"{self.MAX_RESET_TRIES} perturbed resets in a row started in a terminal "
                    f"state ({self.REASONS[self.code[todo[0]]]}): the reset perturbation "
                    "ranges are too large for the termination bounds")
        self.code[idx] = OK

    # ------------------------------------------------------------------ step
    def apply_actions(self, actions) -> None:
        """Validate, clip and map actions (B, n, k) into ``inputs`` and ``last_action``."""
        a = actions if type(actions) is np.ndarray else np.asarray(actions)
        if a.shape != self._action_shape:
            raise ValueError(f"actions must have shape {self._action_shape}, got {a.shape}")
        if a.dtype not in _MAPPED_DTYPES or not a.flags.c_contiguous:
            if a.dtype.kind not in "fiub":
                raise ValueError(f"actions must be numbers, got dtype {a.dtype}")
            a = np.ascontiguousarray(a, dtype=np.float64)
        if not self.action_map.apply(a, self):
            raise ValueError("actions must be finite (no NaN or inf)")

    def step(self, actions, emit: tuple = ()) -> tuple[np.ndarray, np.ndarray]:
        """Apply actions (B, n, k), advance every system one control period, observe.

        Returns ``(terminated, truncated)``, new boolean arrays (copies of the buffers
        ``advance`` fills); the other results are in the buffers. Systems are not reset
        here (the adapters decide). The physics (with the realism models where they are
        on), the measurement and the task's jobs run in one compiled pass over each chunk
        of systems (``_physics_job`` as the first job). ``emit``: more jobs ``(kernel,
        args)`` for the end of that pass, e.g. an adapter's copies of the results into the
        arrays it hands out (``copy_rows``, ``emit_info_rows``), made while each chunk's
        rows are still in cache.
        """
        self.advance(actions, emit)
        return self.terminated.copy(), self.truncated.copy()

    def advance(self, actions, emit: tuple = ()) -> None:
        """``step`` without its return: the episode ends are left in the buffers
        ``terminated`` and ``truncated`` (overwritten by the next step), for an adapter
        that reads them there."""
        self.apply_actions(actions)
        self.before_physics()
        physics = self._physics_job()
        count_step(self.t)
        self.update(None, physics=physics, emit=emit)
        episode_ends(self.code, self.t, self._max_steps, self.terminated, self.truncated)

    def update(self, rows=None, physics=None, emit: tuple = ()) -> None:
        """Measure, observe, reward and terminate every system (rows None) or the index
        array ``rows`` (gathered, evaluated, scattered back). ``physics``: a job from
        ``_physics_job`` that first advances every system one control period and measures
        it, in the same pass (rows None only). ``emit``: jobs run last in the pass (rows
        None only; ``step``)."""
        if rows is None and physics is not None and self.realism is None:
            self._step_pass(physics, emit)
            return
        v = self if rows is None else _Rows(self, rows)
        ov, extra, E = (v, (), v.wrench) if self.realism is None else \
            self.realism.observe_view(v, rows)
        if physics is not None:
            if rows is not None:
                raise ValueError("update(physics=...) steps every system (rows=None)")
            measure = physics
        else:
            measure = self._measure_job(v, E)
        if emit and rows is not None:
            raise ValueError("update(emit=...) runs over every system (rows=None)")
        run_jobs((measure, *extra, *self.observe(ov), *self._integral_job(v, physics),
                  *self.compute_reward(v), *self.terminate(v), *emit), v.B)
        self.after_update(v)
        if rows is not None:
            for k in self._OUTPUTS:
                getattr(self, k)[rows] = getattr(v, k)

    def _step_pass(self, physics, emit: tuple) -> None:
        """``update`` of a step without realism: the hooks' jobs for the whole batch come
        from the memo (``_memo``), and once a step's jobs are the same objects as the last
        step's they are resolved (``batch.Pass``: no per-step typing of its arguments) and
        run so while the physics job is the one they were resolved with (the hooks are the
        memo's, which an assigned attribute empties together with the pass). With ``emit``
        (the vector envs' output arrays, new every step and not kept here: their recycler
        reuses them once released) the jobs run through ``run_jobs``."""
        memo = self._memo()
        done = memo.get("pass")
        if done is not None and not emit and done.jobs[0] is physics:
            done.run(self.B)                # its hooks are this memo's: the same objects
            self.after_update(self)
            return
        hooks = memo.get("hooks")
        if hooks is None:
            hooks = memo["hooks"] = (*self.observe(self), *self._integral_job(self, physics),
                                     *self.compute_reward(self), *self.terminate(self))
        jobs = (physics, *hooks)
        if emit:                            # new output arrays every step, not kept here
            run_jobs((*jobs, *emit), self.B)
        elif _same(memo.get("last", ()), jobs):      # the same jobs twice: resolve them once
            done = memo["pass"] = Pass(jobs)
            done.run(self.B)
        else:
            memo["last"] = jobs
            run_jobs(jobs, self.B)
        self.after_update(self)

    def _memo(self) -> dict:
        """Jobs over the whole batch built once and reused from step to step (their
        arguments are the task's attributes: buffers changed in place, settings): emptied
        whenever an attribute of the task is assigned (``__setattr__``), so a hook that
        swaps a buffer, switches an input on (``release``, ``enable_wrench``) or changes a
        setting has its jobs built again from the next step on. Keys: a number of substeps
        (its physics job), ``"hooks"``, ``"last"`` and ``"pass"`` (``_step_pass``)."""
        memo = self.__dict__.get("_job_memo")
        if memo is None:
            memo = self.__dict__["_job_memo"] = {}
        return memo

    def __setattr__(self, name: str, value) -> None:
        d = self.__dict__
        d[name] = value
        d.pop("_job_memo", None)

    def _integral_job(self, v, physics) -> tuple:
        """The position-integral job (none where it is off): integrate on a step (a
        ``physics`` job runs), zero on a reset's update."""
        if self._integral is None:
            return ()
        o, g = self._integral
        return ((position_integral_rows,
                 (v.code, v.obs, v.global_state, v.pos_integral, o, g, _O_POS,
                  self.config.control_dt, float(self.config.options.position_integral_limit),
                  physics is not None)),)

    # ------------------------------------------------------------------ views
    def state(self, b: int) -> SlungState:
        """A copy of system b's physical state."""
        return SlungState.from_array(self.S[b].copy(), self.params.link_model)

    def reason(self, b: int, truncated: bool = False) -> str:
        r = self.REASONS[int(self.code[b])]
        return r if r or not truncated else "time_limit"

    def reward_info(self, b: int) -> dict:
        """System b's reward terms ``{name: value}`` (for ``info``)."""
        return dict(zip(self.REWARD_TERMS, self.reward_terms[b].tolist()))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(task={self.name!r}, B={self.B}, n={self.n})"
