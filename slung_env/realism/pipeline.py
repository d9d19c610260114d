"""The realism pipeline: the ``realism`` config group's models, run for any task.

``Task`` builds a ``Realism`` when ``config.realism.active`` (some model is on) or when its
action map has an onboard inner loop (``ctbr``); otherwise nothing here runs and the task
is exactly the plain one. Its three entry points, called by ``Task``:

``on_reset(idx)``
    each system's episode key from a CHILD of its seed sequence (``rngs[b].bit_generator.
    seed_seq.spawn``: the task's own stream, hence its start states, are untouched), then,
    vectorised over the systems from their keys (``disturbances.noise``): domain
    randomisation (``slung_env.realism.randomization``, applied with ``Task.set_packed_params``:
    hover shares follow), the wind direction, the Dryden start state, the sensor biases;
    actuator states back to the hover input.
``physics_job(code, T, X, V)``
    replaces the plain ``kernel.step_measure`` as the first job of ``Task.step``'s one
    compiled pass (``kernels.physics_rows``): per block of systems the command
    through the action latency, the push (held over the control period), then per physics
    step the CTBR rate loop, the motor lag and thrust coefficients, the wind (Dryden) and
    the drag from the current state, and one RK4 step; then the measurement. With no
    per-substep model on, one RK4 call with every substep. Afterwards ``task.inputs``
    holds the inputs applied in the last physics step. ``tests/realism_reference.
    advance_reference`` is the same period in numpy with ``dynamics.advance`` (its
    definition, for the tests).
``observe_view(v, rows)``
    with sensors on: the measured state (``slung_env.realism.sensors``) that the observation is
    built from (also ``task.S_measured``, which the baselines read).

Deterministic and seeded per system: every random number comes from the system's own
stream (see ``disturbances.noise``), so batch size and partial resets change nothing.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from .actuators import CommandDelay, lag_factor
from .disturbances import Dryden, face_areas, noise
from .. import fields as F
from ..physics import kernel as K
from . import randomization, sensors
from .kernels import (Actuators, Command, Loads, Period, Wind, physics_rows, physics_rows_only,
                      sense_rows)


class Realism:
    """The realism state of one task (B systems); see the module docstring."""

    def __init__(self, task):
        rc = task.config.realism
        self.task, self.rc = task, rc
        B, n = task.B, task.n
        self.B, self.n = B, n
        self.dt, self.substeps = task._dt, task._substeps
        self.control_dt = task.config.control_dt
        self.keys = np.zeros(B, dtype=np.uint64)
        # wind and drag
        self.drag_on = rc.drag_on
        self.wind_on = rc.wind_on and self.drag_on
        self.push_on = rc.push_on
        self.wind_mean = np.tile(np.asarray(rc.wind_mean, dtype=np.float64), (B, 1))
        self.wind = np.zeros((B, 3))
        self.heading = np.zeros(B)
        self.dryden = None
        if self.wind_on and max(rc.turbulence_sigma) > 0:
            V = rc.turbulence_airspeed or max(float(np.linalg.norm(rc.wind_mean)), 1.0)
            self.dryden = Dryden(rc.turbulence_sigma, rc.turbulence_length, V, self.dt, B)
        self.areas = face_areas(task.config.system.dims)
        self._coef = (0.5 * rc.air_density * rc.payload_drag * self.areas
                      if rc.payload_drag > 0 else np.zeros(3))
        self._Ad, self._G, self._C = np.zeros((3, 2, 2)), np.zeros((3, 2, 2)), np.zeros((3, 2))
        if self.dryden is not None:
            for a, (Ad, Gd, C, _) in enumerate(self.dryden.f):
                m = len(C)
                self._Ad[a, :m, :m], self._G[a, :m, :m], self._C[a, :m] = Ad, Gd, C
            self._x = self.dryden.x
        else:
            self._x = np.zeros((B, 5))
        self._W0 = np.zeros((1, F.wrench_dim(n)))
        # randomisation
        self.randomize = rc.randomization_on
        self._line = randomization.hull_line(np.asarray(task.params.rho)[:, :2])
        self._true = [None] * B
        nom = task.params
        self._physical = randomization.physical(rc)
        # this episode's draws per system (``randomization.draw_batch``'s arrays)
        self._drawn = dict(m0=np.full(B, float(nom.m0)), J0_scale=np.ones(B),
                           com_offset=np.zeros((B, 3)),
                           rho=np.repeat(np.asarray(nom.rho, dtype=np.float64)[None], B, 0),
                           l=np.repeat(np.asarray(nom.l, dtype=np.float64)[None], B, 0),
                           m=np.repeat(np.asarray(nom.m, dtype=np.float64)[None], B, 0),
                           thrust_coeff=np.ones((B, n)),
                           motor_tau=np.full((B, n), float(rc.motor_tau)))
        self.thrust_coeff = self._drawn["thrust_coeff"] if rc.thrust_coeff_range > 0 else None
        self.tau = self._drawn["motor_tau"]
        self._P0 = np.asarray(task.P[0]).copy()
        # actuators
        self.inner = getattr(task.action_map, "inner_loop", False)
        width = 7 if self.inner else 4
        self.delay = CommandDelay(rc.action_latency, (B, n, width)) if rc.action_latency else None
        self.lag = rc.motor_tau > 0
        self.U_act = task.inputs.copy() if self.lag else None
        self._alpha = lag_factor(self.dt, self.tau)[..., None].copy() if self.lag else None
        # sensors
        self.sensors_on = rc.sensors_on or rc.realism_force
        self.bias = np.zeros((B, sensors.noise_dim(n)))
        self._bias_scale = sensors.bias_scale(rc, n)
        self.line = (sensors.DelayLine(rc.obs_latency, B, task.S.shape[1]) if self.sensors_on
                     else None)
        task.S_measured = np.zeros_like(task.S) if self.sensors_on else None
        sig = np.array([[getattr(rc, f"noise_{g}"),
                         float(getattr(rc, f"noise_{g}") > 0 or getattr(rc, f"bias_{g}") > 0)]
                        for g in sensors.GROUPS])
        self._sig = np.ascontiguousarray(sig)
        self._buf = (self.line.buf if self.sensors_on and self.line.k > 0
                     else np.zeros((1, 1, task.S.shape[1])))
        self.per_substep = bool(self.drag_on or self.lag or self.inner or rc.realism_force)
        self.applied_wrench = None
        self._applied = np.zeros((B, F.wrench_dim(n)))
        # the physics job's stand-ins for arrays of models that are off (k, mcap: 0 rows)
        self._dummy = dict(J=np.zeros((1, 9)), gain=np.zeros(3), mcap=np.zeros((0, 1, 3)),
                           U=np.zeros((1, 1, 4)), alpha=np.zeros((1, 1, 1)), k=np.ones((0, 1)),
                           rate=np.zeros((1, 1, 3)), dbuf=np.zeros((1, 1, 1, 7)))
        self._J = (np.ascontiguousarray(np.asarray(task.action_map.J).reshape(n, 9))
                   if self.inner else None)
        self._all_rows = np.arange(B, dtype=np.int64)
        self._Xm, self._Vm = np.zeros((B, n, 3)), np.zeros((B, n, 3))

    # ------------------------------------------------------------------ parameters
    def true_params(self, b: int):
        """System b's true ``SystemParams`` (the nominal one where not randomised)."""
        if not (self.randomize and self._physical):
            return self.task.params
        p = self._true[b]
        if p is None:
            d = {k: v[b:b + 1] for k, v in self._drawn.items()}
            self._true[b] = p = randomization.params_of(self.task.params, d, 0).to_system_params()
        return p

    def true_values(self, b: int) -> dict:
        """System b's drawn values ``{name: value}`` this episode (domain randomisation)."""
        if not self.randomize:
            return {}
        return randomization.values(self.rc, {k: v[b:b + 1] for k, v in self._drawn.items()}, 0)

    # ------------------------------------------------------------------ reset
    def on_reset(self, idx: np.ndarray) -> None:
        task, rc = self.task, self.rc
        idx = np.asarray(idx, dtype=np.int64)
        for b in idx:
            child = task.rngs[b].bit_generator.seed_seq.spawn(1)[0]
            self.keys[b] = child.generate_state(1, np.uint64)[0] >> np.uint64(1)
        keys = self.keys[idx]
        m = randomization.n_uniforms(self.n)
        u = noise.uniforms(keys, np.zeros(len(idx), dtype=np.int64), noise.RESET, m + 1)
        if self.randomize:
            d = randomization.draw_batch(rc, task.params, u[:, :m], self._line)
            for name in self._drawn:        # self.thrust_coeff and self.tau are its arrays
                self._drawn[name][idx] = d[name]
            for b in idx:
                self._true[b] = None
            if d["physical"]:
                from ..physics.dynamics import hover_thrusts

                hover = randomization.hover_thrusts_arrays(
                    d["m0"], d["rho"], d["m"], task.params.g,
                    lambda j: hover_thrusts(randomization.params_of(task.params, d, j)))
                task.set_packed_params(idx, randomization.packed_rows(self._P0, task.params, d),
                                       hover)
                task.inputs[idx, :, 0] = task.hover_f[idx]
        self.heading[idx] = 2.0 * math.pi * u[:, m] if rc.wind_direction_random else 0.0
        if self.sensors_on:
            self.bias[idx] = sensors.draw_biases(keys, self._bias_scale)
        if self.lag:
            self._alpha[idx, :, 0] = lag_factor(self.dt, self.tau[idx])
            self.U_act[idx] = task.inputs[idx]
        c, s = np.cos(self.heading[idx]), np.sin(self.heading[idx])
        w = np.asarray(rc.wind_mean, dtype=np.float64)
        self.wind_mean[idx] = np.stack([c * w[0] - s * w[1], s * w[0] + c * w[1],
                                        np.full(len(idx), w[2])], axis=1)
        if self.dryden is not None:
            self.dryden.reset(idx, self.keys[idx])
        if self.delay is not None:
            hover = np.zeros((len(idx), self.n, self.delay.buf.shape[-1]))
            hover[..., 0] = np.broadcast_to(task.hover_f, (task.B, task.n))[idx]
            self.delay.reset(idx, hover)

    # ------------------------------------------------------------------ physics
    def _push_args(self) -> tuple:
        """(probability of a push in one control step, its force (N))."""
        if not self.push_on:
            return 0.0, 0.0
        return (-math.expm1(-self.rc.push_rate * self.control_dt),
                self.rc.push_impulse / self.control_dt)

    def physics_job(self, code, T, X, V) -> tuple:
        """The compiled job (``kernels.physics_rows``; ``physics_rows_only`` for a batch of at
        most ``kernel.ROW_TAIL`` systems) that advances every system
        one control period with the models on and measures it into ``code, T, X, V``;
        built before ``task.t`` counts the step. Afterwards ``task.inputs`` holds the
        inputs of the last physics step and ``applied_wrench`` its wrench."""
        task = self.task
        need_w = self.drag_on or self.push_on
        E = self._applied if need_w else task.wrench
        self.applied_wrench = E
        inner = self.inner
        am = task.action_map
        t = task.t.astype(np.int64)          # a copy: the step counts t before the pass
        p_hit, force = self._push_args()
        d = self._dummy
        delay = self.delay is not None and self.delay.k > 0
        args = (
            Period(task.S, task.P, task.attached, task.inputs, E, self.dt, self.substeps,
                   self.per_substep, t, K.link_arg(task.params.link_model)),
            Command(inner, am.rate_cmd if inner else d["rate"], self.delay.k if delay else 0,
                    self.delay.buf if delay else d["dbuf"]),
            Actuators(self._J if inner else d["J"], am.gain if inner else d["gain"],
                      np.ascontiguousarray(task.M_max, dtype=np.float64),
                      task.moment_cap if inner and task.moment_cap is not None else d["mcap"],
                      self.lag, self.U_act if self.lag else d["U"],
                      self._alpha if self.lag else d["alpha"],
                      d["k"] if self.thrust_coeff is None else self.thrust_coeff),
            Wind(self.keys, t * self.substeps, self.dryden is not None and self.per_substep,
                 self._Ad, self._G, self._C, self._x, self.wind_mean, self.heading, self.wind),
            Loads(self._W0 if task.wrench is None else task.wrench, float(p_hit), float(force),
                  self._coef, float(self.rc.rotor_drag)),
            self._applied if need_w else None, (code, T, X, V))
        return (physics_rows_only if K.rows_only(task.B) else physics_rows), args

    # ------------------------------------------------------------------ sensing
    def observe_view(self, v, rows):
        """(the view the observation hooks read, extra jobs, the wrench for measuring)."""
        E = v.wrench if rows is not None or self.applied_wrench is None else self.applied_wrench
        if not self.sensors_on:
            return v, (), E
        r = self._all_rows if rows is None else np.asarray(rows, dtype=np.int64)
        t = np.asarray(v.t, dtype=np.int64)
        Sm = self.task.S_measured if rows is None else np.zeros_like(v.S)
        if rows is None:
            Xm, Vm = self._Xm, self._Vm
        else:
            Xm, Vm = np.zeros((v.B, self.n, 3)), np.zeros((v.B, self.n, 3))
        ov = SimpleNamespace(**vars(v))
        ov.S, ov.quad_pos, ov.quad_vel = Sm, Xm, Vm
        job = (sense_rows, (v.S, v.code, r, t, self.keys, self.bias, self._sig,
                            self.line.k, self._buf, Sm, self.task.S_measured, rows is None, v.P,
                            Xm, Vm))
        return ov, (job,), E


def true_params(task, b: int):
    """System b's true ``SystemParams`` (domain randomisation), or the task's nominal
    ``task.params`` where nothing is randomised: what a controller asks for when it wants
    the TRUE parameters (the baselines use the nominal ones)."""
    r = getattr(task, "realism", None)
    return task.params if r is None else r.true_params(b)
