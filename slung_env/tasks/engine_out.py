"""``engine_out``: hold the payload while one quad fails mid-flight.

The hover task (``slung_env.tasks.hover``: start state, reward, target, frames, actions)
plus one failure per episode. At reset each system draws, from its own stream and in this
order, the failed quad ``k`` (``failure_quad``; None: uniform over the n quads) and the
failure time ``t_f`` uniform in ``failure_window`` (s), rounded to a control step ``s_f``.
From the step that starts at ``s_f`` on (``before_physics``), quad k has failed:

=============== ===========================================================================
``failure_mode`` what happens to quad k
=============== ===========================================================================
``dead_weight`` the motor is dead: ``f = M = 0`` (``cap_quads(b, k, 0, 0)``, and the inputs
                of the failure step itself are zeroed). The quad stays on its link as a
                passive mass. On a rigid link it falls over (a link above the payload is an
                inverted pendulum held up by the link's compression) and swings down to
                hang below the attachment point; on a cable (``link_model="cable"``) the
                cable goes slack, the quad falls freely and the cable snaps taut when it
                reaches its length. The links do not collide with the payload body (or with
                the other links); a quad that reaches the payload's box ends the episode
                (``quad_payload_contact``). Undamped, a rigid link released
                from the top is a pendulum on its separatrix: it would loop forever,
                pulling up to ~5 m_k g at the bottom. ``dead_link_damping`` c (1/s) adds
                joint friction at the dead quad's link, the force ``-m_k c (v_k -
                v_attach)`` on the dead quad and its opposite on the payload (internal:
                momentum is kept), through the external-wrench input; the swing then
                settles to the hanging quad the LP assumes. ``0`` gives the undamped
                model. Rigid links only: a cable has no joint, and its own damping is
                ``cable_damping``.
``release``     the quad and its link leave the system (a cut cable, ``release(b, k)``):
                its tension is 0 and it no longer enters the payload's equations.
``partial``     thrust and moment capability drop to ``partial_fraction`` of nominal
                (``cap_quads``); the quad keeps flying.
``either``      ``dead_weight`` or ``release``, drawn per episode with equal odds (after
                ``k`` and ``t_f``, from the same stream: the other modes' draws are
                unchanged); ``failure_modes`` (B,) holds each system's.
=============== ===========================================================================

Options (flat keywords, e.g. ``parallel_env(task="engine_out", n=6, max_thrust=20.0,
failure_mode="release")``): ``failure_mode`` (above, default ``"dead_weight"``),
``failure_quad`` (None or an index in [0, n)), ``failure_window`` (s, ``(t_min, t_max)``
with 0 <= t_min <= t_max, default (2, 4)), ``partial_fraction`` (in (0, 1), default 0.5),
``observe_failure`` (default True), ``dead_link_damping`` (1/s, default 15, at most
0.8 / physics_dt: ``MAX_DAMPING_PER_STEP``; see below),
``settle_tol`` (m, default 0.3), ``settle_tilt_deg`` (degrees, default 10) and
``settle_window`` (s, default 2) of the success test.

Observation: the hover observation of quad i (``obs_dim_hover = 43 + 6 (n - 1)``) followed by
n **health flags** ``health[(i + k) mod n]`` for k = 0 .. n-1 (own first, then the others in
the order of the hover observation's ``others`` block): 1.0 healthy, 0.0 dead or released,
``partial_fraction`` for a partial failure, from the failure step on (the observation after
the failure step is the first to show it: fault detection within one control period). With
``observe_failure=False`` the flags stay 1.0 (the same space; the policy is not told).
``observation_structure`` names them ``"health"`` (the block), ``"own_health"`` and
``"others[k].health"``. The global state appends ``health[0..n-1]`` (``"health"``).
With ``neighbors=K`` (``slung_env.tasks.hover``) the observation is hover's of that size,
with no flags (a policy for any team size flies this task as it is): losing a quad is a
change of team, since a released quad leaves the others' neighbour slots and the team
size from the failure step on, and the others' hover shares (``hover_f``, the zero of the
normalized thrust) become the static hover shares of the team without it
(``EngineOutTask._move_hover_shares``; kept where that team has no static hover). A
dead-weight or partial quad stays a neighbour (its motion tells of it, no flag does) and
the shares stay. The global state keeps its flags.

Termination: hover's reasons, adjusted for a failed quad k (documented unfairness):

* ``quad_tilt``: not checked for a dead or released quad (it has no attitude control);
  a ``partial`` quad still flies and is checked.
* ``quad_collision``: pairs with a released quad are skipped (the hover kernel's
  ``is_attached``), and so are pairs with a dead quad (it swings through the formation
  on its link; quads do not collide with each other in this model).
* ``quad_payload_contact``: checked for every attached quad, a dead one too (it falls
  onto the payload's box with vertical cables, or swings through it on a rigid link).
* ``link_slack``: not checked for a released quad (tension 0) or a dead one (its rigid
  link is in compression while the dead quad sits above the payload).

The reward is hover's, unchanged (the failed quad's per-quad terms are a constant the
policy cannot change).

``info["lp"]`` (the adapters built on ``TaskRow``: ``parallel_env``, ``env``, ``gym_env``;
and ``SB3SharedVecEnv`` / ``SB3CentralVecEnv`` in the terminal info of each ended episode;
the vector envs ``SlungVecEnv`` / ``SlungGymVectorEnv`` carry the same as per-system arrays
``lp_feasible``, ``lp_required_thrust``, ``lp_margin``, ``lp_margin_fraction``,
``lp_tension_margin``, ``lp_degenerate``, ``failure_quad``, ``failure_time``): the static
verdict of this episode's failure (``slung_env.design.engine_out.failure_verdict`` at the
config's masses, layout and ``thrust_limit``): ``feasible``, ``required_thrust`` (N),
``margin`` (N), ``margin_fraction``, ``tension_margin`` (N: the largest minimum working-link
tension of a static hover) and ``degenerate`` (feasible only with a link at zero tension),
plus ``mode`` and ``failed`` (quad k), and ``failure_time`` (s).

Success (``evaluation.evaluate``): no termination before the time limit, and over the last
``settle_window`` seconds the payload stays within ``settle_tol`` of the target and within
``settle_tilt_deg`` of level: the hover the LP certifies (``failure_verdict`` solves the
statics of a level payload, ``R0 = I``). The tilt bound matters: an LP-infeasible dead
weight can be carried for seconds with the payload held 19-25 degrees off level (the map's
n = 5 cells), a different equilibrium from the one the LP rules out; the cells the LP calls
feasible with margin stay within 2.2 degrees (``experiments/engine_out_map.py``, which
prints each cell's largest tilt). ``evaluate`` also reports ``survival_rate`` (no
termination) and ``lp_feasible_rate``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numba import njit, types
from numba.extending import overload

from ..physics import kernel as K
from ..physics.dynamics import advance, hover_thrusts
from ..config import TaskOptions
from ..physics.jit import BORROW, INNER
from .hover import HoverTask, terminate_rows
from .. import fields as F

FAILURE_MODES = ("dead_weight", "release", "partial", "either")
#: The modes ``failure_mode="either"`` draws from, with equal odds.
EITHER_MODES = ("dead_weight", "release")
#: The largest ``dead_link_damping`` x physics step the held damping force stays stable at
#: (held over a 40 ms control period, 0.8 settled and 1.0 and 1.2 blew up; the default
#: 15 1/s is 0.075 of a 5 ms step).
MAX_DAMPING_PER_STEP = 0.8


@dataclass(frozen=True)
class EngineOutOptions(TaskOptions):
    """The failure's options (see the module docstring)."""

    failure_mode: str = "dead_weight"
    failure_quad: Optional[int] = None
    failure_window: tuple = (2.0, 4.0)
    partial_fraction: float = 0.5
    observe_failure: bool = True
    settle_tol: float = 0.3
    settle_tilt_deg: float = 10.0
    settle_window: float = 2.0
    dead_link_damping: float = 15.0

    def __post_init__(self):
        super().__post_init__()
        if self.failure_mode not in FAILURE_MODES:
            raise ValueError(f"EnvConfig.failure_mode must be one of {FAILURE_MODES}, got "
                             f"{self.failure_mode!r}")
        k = self.failure_quad
        if k is not None and (isinstance(k, bool) or not isinstance(k, (int, np.integer))
                              or k < 0):
            raise ValueError(f"EnvConfig.failure_quad must be None or a quad index >= 0 "
                             f"(< n), got {k!r}")
        try:
            w = tuple(float(x) for x in self.failure_window)
        except (TypeError, ValueError):
            w = ()
        if len(w) != 2 or not np.all(np.isfinite(w)) or not 0.0 <= w[0] <= w[1]:
            raise ValueError(f"EnvConfig.failure_window must be (t_min, t_max) in seconds with "
                             f"0 <= t_min <= t_max, got {self.failure_window!r}")
        object.__setattr__(self, "failure_window", w)
        f = self.partial_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float, np.floating)) or not 0.0 < f < 1.0:
            raise ValueError(f"EnvConfig.partial_fraction must be a number in (0, 1), got {f!r}")
        if not isinstance(self.observe_failure, (bool, np.bool_)):
            raise ValueError(f"EnvConfig.observe_failure must be a bool, got "
                             f"{self.observe_failure!r}")
        d = self.dead_link_damping
        if isinstance(d, bool) or not isinstance(d, (int, float, np.floating)) or not (
                np.isfinite(d) and d >= 0):
            raise ValueError(f"EnvConfig.dead_link_damping must be a finite number >= 0 "
                             f"(1/s), got {d!r}")
        for name in ("settle_tol", "settle_window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (
                    np.isfinite(v) and v > 0):
                raise ValueError(f"EnvConfig.{name} must be a finite number > 0, got {v!r}")
        t = self.settle_tilt_deg
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating)) or not (
                0.0 < t <= 180.0):
            raise ValueError(f"EnvConfig.settle_tilt_deg must be a number in (0, 180] "
                             f"(degrees), got {t!r}")


def check_window_in_episode(config) -> None:
    """``ValueError`` unless the failure window starts within the episode: the failure
    happens at the control step ``round(t_f control_hz)``, and the last one an episode runs
    is ``max_steps - 1``. (A window that ends after the episode is allowed: the episodes
    whose draw falls after their end run without a failure.)"""
    t0, t1 = config.options.failure_window
    last = (config.max_steps - 1) / config.control_hz
    if round(t0 * config.control_hz) > config.max_steps - 1:
        raise ValueError(f"EnvConfig.failure_window ({t0:g}, {t1:g}) s starts after the "
                         f"episode (episode_seconds {config.episode_seconds:g}: the last "
                         f"control step starts at {last:g} s): no episode would see the "
                         f"failure; give t_min <= {last:g} s")


# ----------------------------------------------------------------------------- kernels
def _obs_health(O, H, b, n, o_off, observed):
    """The flags in each quad's observation of system b (``O`` None: the observation has
    none, ``neighbors``)."""


@overload(_obs_health, jit_options=INNER)
def _obs_health_impl(O, H, b, n, o_off, observed):
    if isinstance(O, types.NoneType):
        return lambda O, H, b, n, o_off, observed: None

    def impl(O, H, b, n, o_off, observed):
        for i in range(n):
            for k in range(n):
                O[b, i, o_off + k] = H[b, (i + k) % n] if observed else 1.0
    return impl


@njit(**BORROW)
def health_rows(lo, hi, args):
    """Append the health flags to each quad's observation and to the global state."""
    H, observed, code, O, G, o_off, g_off = args
    n = H.shape[1]
    for b in range(lo, hi):
        if code[b] == 1:          # NON_FINITE: keep the last finite buffers
            continue
        _obs_health(O, H, b, n, o_off, observed)
        for k in range(n):
            G[b, g_off + k] = H[b, k] if observed else 1.0


# ----------------------------------------------------------------------------- the task
class EngineOutTask(HoverTask):
    """Hover with one quad failing mid-flight (see the module docstring)."""

    name = "engine_out"
    Options = EngineOutOptions
    _PER_SYSTEM = HoverTask._PER_SYSTEM + ("health",)

    @classmethod
    def observation_dim(cls, n: int, neighbors: int | None = None) -> int:
        return F.obs_dim(n, neighbors) + (n if neighbors is None else 0)

    @classmethod
    def observation_structure(cls, n: int, neighbors: int | None = None) -> dict:
        out = dict(F.observation_structure(n, neighbors))
        if neighbors is not None:              # no flags: the team changes instead
            return out
        base = F.obs_dim(n)
        out["health"] = slice(base, base + n)
        out["own_health"] = slice(base, base + 1)
        for k in range(n - 1):
            out[f"others[{k}].health"] = slice(base + 1 + k, base + 2 + k)
        return out

    @classmethod
    def global_state_dim(cls, n: int) -> int:
        return F.global_state_dim(n) + n

    @classmethod
    def global_state_structure(cls, n: int) -> dict:
        out = dict(F.global_state_structure(n))
        base = F.global_state_dim(n)
        out["health"] = slice(base, base + n)
        return out

    def __init__(self, config, num_envs: int = 1):
        super().__init__(config, num_envs)
        o = config.options
        n, B = self.n, self.B
        if o.failure_quad is not None and o.failure_quad >= n:
            raise ValueError(f"EnvConfig.failure_quad must be None or a quad index in "
                             f"[0, {n - 1}], got {o.failure_quad!r}")
        check_window_in_episode(config)
        hold = config.control_dt if config.realism.active else config.physics_dt
        c_max = MAX_DAMPING_PER_STEP / hold
        if o.failure_mode in ("dead_weight", "either") and o.dead_link_damping > c_max:
            raise ValueError(
                f"EnvConfig.dead_link_damping must be in [0, {c_max:g}] (1/s) for a "
                f"{1000 * hold:g} ms hold, got {o.dead_link_damping!r}: the damping force is "
                f"held over each physics step (each control period with the realism models "
                f"on), and beyond {MAX_DAMPING_PER_STEP:g} per hold it overshoots and the "
                "swing grows without bound")
        self.failure_mode = o.failure_mode
        #: (B,) each system's failure mode this episode (``failure_mode``, or the draw of
        #: ``"either"``)
        self.failure_modes = np.full(B, o.failure_mode if o.failure_mode != "either"
                                     else EITHER_MODES[0], dtype=object)
        self.partial_fraction = float(o.partial_fraction)
        #: (B, n) 1.0 healthy, 0.0 dead/released, partial_fraction partial (from the failure on)
        self.health = np.ones((B, n))
        #: (B,) the failed quad and the control step of the failure (drawn at reset)
        self.failure_quad = np.zeros(B, dtype=np.int64)
        self.failure_step = np.zeros(B, dtype=np.int64)
        #: (B,) whether the failure has happened in the current episode
        self.failed = np.zeros(B, dtype=bool)
        self._verdicts = {}
        self._failures_on = True
        #: (B, n) each system's hover shares before a release moved them
        #: (``_move_hover_shares``; None until one does), and which systems' did move
        self._nominal_hover_f = None
        self._moved = np.zeros(B, dtype=bool)

    def disable_disturbances(self) -> None:
        """No failure from the next reset on (the training gate's hover check)."""
        self._failures_on = False

    def reset(self, idx=None, seeds=None, state=None, perturb: bool = True) -> None:
        rows = np.arange(self.B) if idx is None else np.asarray(idx, dtype=np.int64).ravel()
        back = rows[self._moved[rows]]
        if back.size:                       # the shares a release moved return with the quad
            self.hover_f[back] = self._nominal_hover_f[back]
            self._moved[back] = False
        super().reset(idx, seeds=seeds, state=state, perturb=perturb)

    def _move_hover_shares(self, b: int, k: int) -> None:
        """With ``neighbors``, a release of quad k makes system b's others a team of
        n - 1: their hover shares (``hover_f``, the zero of the normalized thrust) become
        that team's static hover shares (``hover_thrusts`` of the system without quad k, at
        the config's link tilt and nominal masses). Where that team has no static hover
        (``ValueError``: the payload's centre of mass is outside its attachment points'
        hull, e.g. n = 3), the shares stay. The released quad's own share stays (its
        thrust is capped at 0). A reset restores them."""
        shares = self.__dict__.setdefault("_survivor_shares", {})
        if k not in shares:
            p, keep = self.params, np.array([j for j in range(self.n) if j != k])
            try:
                sub = p.replace(rho=p.rho[keep], m=p.m[keep], J=p.J[keep], l=p.l[keep],
                                cable_stiffness=p.cable_stiffness[keep],
                                cable_damping=p.cable_damping[keep])
                shares[k] = (keep, hover_thrusts(sub, link_tilt=self.config.system.link_tilt))
            except ValueError:
                shares[k] = None
        if shares[k] is None:
            return
        if np.shape(self.hover_f)[0] != self.B:
            self.hover_f = np.repeat(np.asarray(self.hover_f, dtype=np.float64), self.B, axis=0)
        if self._nominal_hover_f is None:
            self._nominal_hover_f = np.empty((self.B, self.n))
        if not self._moved[b]:
            self._nominal_hover_f[b] = self.hover_f[b]
        keep, f = shares[k]
        self.hover_f[b, keep] = f
        self._moved[b] = True

    # --- hooks
    def sample_systems(self, idx):
        super().sample_systems(idx)
        o = self.config.options
        t0, t1 = o.failure_window
        hz = self.config.control_hz
        for b in idx:
            rng = self.rngs[b]
            k = int(rng.integers(self.n))
            t = rng.uniform(t0, t1)
            self.failure_quad[b] = k if o.failure_quad is None else int(o.failure_quad)
            self.failure_step[b] = int(round(t * hz)) if self._failures_on else -1
            if o.failure_mode == "either":
                self.failure_modes[b] = EITHER_MODES[int(rng.integers(len(EITHER_MODES)))]
        self.health[idx] = 1.0
        self.failed[idx] = False

    def before_physics(self):
        due = np.flatnonzero(~self.failed & (self.t == self.failure_step))
        if due.size:
            self._fail(due)

    def _physics_job(self) -> tuple:
        """With a damped dead link somewhere, the joint friction is re-evaluated at every
        physics substep (it is physics, not a control input, so it must not depend on the
        control rate): the first ``substeps - 1`` substeps run here, the last one in the
        step's compiled pass with its measurement. With the realism pipeline on, the force
        is held over the control period (its pass owns the substeps). Otherwise the plain
        job."""
        if (self.failure_mode not in ("dead_weight", "either")
                or self.config.options.dead_link_damping <= 0 or self.params.cable):
            return super()._physics_job()
        if not (self.failed & (self.failure_modes == "dead_weight")).any():
            if self.wrench is not None:
                self.wrench[:] = 0.0
            return super()._physics_job()
        if self.realism is not None:        # its pipeline owns the substeps: held per period
            self._damp_dead_links()
            return super()._physics_job()
        for _ in range(self._substeps - 1):
            self._damp_dead_links()
            advance(self.S, self.inputs, self.P, self._dt, 1, self.wrench, self.attached)
        self._damp_dead_links()
        return super()._physics_job(substeps=1)

    def _damp_dead_links(self):
        """Joint friction at a dead quad's link: the force ``-m_k c (v_k - v_att)`` on the
        dead quad (its velocity relative to its attachment point, ``-l_k omega_k x q_k``)
        and the opposite force on the payload at ``rho_k`` (internal: momentum kept), held
        over one physics substep. Zero for every other quad."""
        W = self.enable_wrench()
        W[:] = 0.0
        rows = np.flatnonzero(self.failed & (self.failure_modes == "dead_weight"))
        if not rows.size:
            return
        c = float(self.config.options.dead_link_damping)
        p = self.params
        k = self.failure_quad[rows].astype(np.int64)
        o = F.PAYLOAD_DIM + F.QUAD_DIM * k                          # (r,) quad offsets
        q = self.S[rows[:, None], o[:, None] + K.Q + np.arange(3)]
        w = self.S[rows[:, None], o[:, None] + K.W + np.arange(3)]
        vrel = -np.asarray(p.l)[k, None] * np.cross(w, q)
        f = -np.asarray(p.m)[k, None] * c * vrel                    # on the dead quad
        e = F.WRENCH_PAYLOAD_DIM + F.WRENCH_QUAD_DIM * k
        W[rows[:, None], e[:, None] + K.EF + np.arange(3)] = f
        R0o = F.PAYLOAD_FIELDS["R0"][0]
        R0 = self.S[rows, R0o:R0o + 9].reshape(-1, 3, 3)
        W[rows, K.EF0:K.EF0 + 3] = -f
        W[rows, K.EM0:K.EM0 + 3] = np.cross(np.asarray(p.rho)[k],
                                            np.einsum("rji,rj->ri", R0, -f))

    def _fail(self, due):
        for b in due:
            k = int(self.failure_quad[b])
            mode = self.failure_modes[b]
            if mode == "dead_weight":
                self.cap_quads(b, k, 0.0, 0.0)
                self.inputs[b, k] = 0.0
                self.health[b, k] = 0.0
            elif mode == "release":
                self.release(b, k)
                if self.neighbors is not None:
                    self._move_hover_shares(b, k)
                self.cap_quads(b, k, 0.0, 0.0)
                self.inputs[b, k] = 0.0
                self.health[b, k] = 0.0
            else:
                c = self.partial_fraction
                fcap = c * float(np.broadcast_to(self.f_max, (self.B, self.n))[b, k])
                mcap = c * np.broadcast_to(self.M_max, (self.B, self.n, 3))[b, k]
                self.cap_quads(b, k, fcap, mcap)
                self.inputs[b, k, 0] = min(self.inputs[b, k, 0], fcap)
                self.inputs[b, k, 1:] = np.clip(self.inputs[b, k, 1:], -mcap, mcap)
                self.health[b, k] = c
        self.failed[due] = True

    def observe(self, v):
        # with ``neighbors`` the observation has no flags (module docstring): O is None
        O = v.obs if self.neighbors is None else None
        return (*super().observe(v),
                (health_rows, (v.health, bool(self.config.options.observe_failure), v.code,
                               O, v.global_state, F.obs_dim(self.n),
                               F.global_state_dim(self.n))))

    def terminate(self, v):
        # hover's termination with the health mask: a failed quad skips tilt, collision, slack
        return ((terminate_rows, (v.S, v.target, self._limits, v.quad_pos, v.tensions,
                                  v.attached, v.health, v.code)),)

    # --- the LP's verdict
    def verdict(self, b: int):
        """The static ``FailureVerdict`` of system b's failure (cached per failed quad)."""
        from ..design.engine_out import failure_verdict

        k, mode = int(self.failure_quad[b]), str(self.failure_modes[b])
        v = self._verdicts.get((k, mode))
        if v is None:
            p = self.params
            v = self._verdicts[(k, mode)] = failure_verdict(
                p.rho, p.m0, p.m, self.config.thrust_limit, k, mode,
                self.partial_fraction, p.g)
        return v

    def episode_info(self, b: int) -> dict:
        """``{"lp": verdict dict + failure_time (s)}`` for system b (``info``)."""
        d = self.verdict(b).as_dict()
        d["failure_time"] = float(self.failure_step[b] / self.config.control_hz)
        return {"lp": d}

    def episode_info_arrays(self, rows=None) -> dict:
        """The LP verdicts of every system as (B,) arrays (the vector envs' ``info``): keys
        ``lp_feasible``, ``lp_required_thrust``, ``lp_margin``, ``lp_margin_fraction``,
        ``lp_tension_margin``, ``lp_degenerate``, ``failure_quad``, ``failure_time``; with
        ``rows``, only those rows are filled."""
        B = self.B
        rows = np.arange(B) if rows is None else np.asarray(rows, dtype=np.int64)
        out = {"lp_feasible": np.zeros(B, dtype=bool), "lp_required_thrust": np.zeros(B),
               "lp_margin": np.zeros(B), "lp_margin_fraction": np.zeros(B),
               "lp_tension_margin": np.zeros(B), "lp_degenerate": np.zeros(B, dtype=bool),
               "failure_quad": np.zeros(B, dtype=np.int64), "failure_time": np.zeros(B)}
        for b in rows:
            v = self.verdict(int(b))
            out["lp_feasible"][b] = v.feasible
            out["lp_required_thrust"][b] = v.required_thrust
            out["lp_margin"][b] = v.margin
            out["lp_margin_fraction"][b] = v.margin_fraction
            out["lp_tension_margin"][b] = v.tension_margin
            out["lp_degenerate"][b] = v.degenerate
        out["failure_quad"][rows] = self.failure_quad[rows]
        out["failure_time"][rows] = self.failure_step[rows] / self.config.control_hz
        return out

    def evaluation_metrics(self, success, reason, position_error, payload_tilt_deg,
                           alive_steps):
        """Task-level evaluation (``evaluation.evaluate``): success = no termination and the
        payload within ``settle_tol`` of the target and ``settle_tilt_deg`` of level over the
        last ``settle_window`` s. ``position_error`` (T, B, m) and ``payload_tilt_deg``
        (T, B) per step (NaN after the end)."""
        o = self.config.options
        last = max(1, int(round(o.settle_window * self.config.control_hz)))
        err = np.nan_to_num(position_error[-last:], nan=np.inf)
        tilt = np.nan_to_num(payload_tilt_deg[-last:], nan=np.inf)
        survived = reason == 0
        near = survived & np.all(err < o.settle_tol, axis=0)    # held the position
        ok = near & np.all(tilt < o.settle_tilt_deg, axis=0)    # ... and level
        lp = np.array([self.verdict(b).feasible for b in range(self.B)])
        return ok, {"survival_rate": float(np.mean(survived)),
                    "lp_feasible_rate": float(np.mean(lp)),
                    "settle_tol_m": float(o.settle_tol),
                    "settle_tilt_deg": float(o.settle_tilt_deg),
                    # the episodes that survived within settle_tol, tilt aside, and the
                    # largest tilt (deg) in their window (NaN if none): how far from level
                    "held_rate": float(np.mean(near)),
                    "max_settled_tilt_deg": (float(np.max(tilt[:, near])) if near.any()
                                             else float("nan")),
                    "failure_mode": self.failure_mode}
