"""The realism pipeline: the ``realism`` config group's models, run for any task.

``Task`` builds a ``Realism`` when ``config.realism.active`` (some model is on) or when its
action map has an onboard inner loop (``ctbr``); otherwise nothing here runs and the task
is exactly the plain one. Its three entry points, called by ``Task``:

``on_reset(idx)``
    per system, from a CHILD of the system's seed sequence (``rngs[b].bit_generator.
    seed_seq.spawn``: the task's own stream, hence its start states, are untouched): the
    episode's noise key, domain randomisation (``slung_env.randomization``, applied with
    ``Task.set_system_params``: hover shares follow), the wind direction, the Dryden
    start state, the sensor biases; actuator states back to the hover input.
``advance()``
    replaces ``dynamics.advance`` for one control period: action latency, then either
    ONE call with all substeps (no per-substep model on) or, when wind/drag, motor lag or
    an inner loop is on, one ``advance(..., substeps=1, wrench=...)`` per physics step with
    the wind stepped, the drag recomputed from the current state, the CTBR rate loop and
    the motor lag updated at the physics rate. Pushes are held over the control period.
    Afterwards ``task.inputs`` holds the inputs applied in the last physics step.
``observe_view(v, rows)``
    with sensors on: the measured state (``slung_env.sensors``) that the observation is
    built from (also ``task.S_measured``, which the baselines read).

Deterministic and seeded per system: every random number comes from the system's own
stream (see ``disturbances.noise``), so batch size and partial resets change nothing.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from . import kernel as K
from .actuators import CommandDelay, lag_factor
from .disturbances import Dryden, face_areas, noise, payload_drag, rotor_drag
from .dynamics import advance
from . import fields as F
from . import randomization, sensors
from .realism_kernels import sense_rows, wrench_rows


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
        self._nopush = np.zeros((1, 3))
        # randomisation
        self.randomize = rc.randomization_on
        self.thrust_coeff = np.ones((B, n)) if rc.thrust_coeff_range > 0 else None
        self.tau = np.full((B, n), float(rc.motor_tau))
        self.true_values = [dict() for _ in range(B)]
        self._true = [None] * B
        # actuators
        self.inner = getattr(task.action_map, "inner_loop", False)
        width = 7 if self.inner else 4
        self.delay = CommandDelay(rc.action_latency, (B, n, width)) if rc.action_latency else None
        self.lag = rc.motor_tau > 0
        self.U_act = task.inputs.copy() if self.lag else None
        self._alpha = lag_factor(self.dt, self.tau)[..., None] if self.lag else None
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
        self._all_rows = np.arange(B, dtype=np.int64)
        self._Xm, self._Vm = np.zeros((B, n, 3)), np.zeros((B, n, 3))

    # ------------------------------------------------------------------ parameters
    def true_params(self, b: int):
        """System b's true ``SystemParams`` (the nominal one where not randomised)."""
        p = self._true[b]
        if p is None:
            return self.task.params
        if not hasattr(p, "to_system_params"):
            return p
        self._true[b] = p = p.to_system_params()
        return p

    # ------------------------------------------------------------------ reset
    def on_reset(self, idx: np.ndarray) -> None:
        task, rc = self.task, self.rc
        new_params, rows = [], []
        for b in idx:
            rng = np.random.default_rng(task.rngs[b].bit_generator.seed_seq.spawn(1)[0])
            self.keys[b] = np.uint64(rng.integers(0, 2 ** 63))
            if self.randomize:
                d = randomization.draw(rc, task.params, rng)
                self.true_values[b] = d["values"]
                if self.thrust_coeff is not None:
                    self.thrust_coeff[b] = d["thrust_coeff"]
                self.tau[b] = d["motor_tau"]
                self._true[b] = d["params"]
                if d["params"] is not None:
                    new_params.append(d["params"])
                    rows.append(b)
            self.heading[b] = rng.uniform(0.0, 2.0 * math.pi) if rc.wind_direction_random else 0.0
            if self.sensors_on:
                self.bias[b] = sensors.draw_bias(rc, self.n, rng, self._bias_scale)
        if rows:
            task.set_system_params(rows, new_params,
                                   hover_f=randomization.hover_thrusts_batch(new_params))
            task.inputs[idx, :, 0] = np.broadcast_to(task.hover_f, (task.B, task.n))[idx]
        if self.lag:
            self._alpha = lag_factor(self.dt, self.tau)[..., None]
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
    def _wind_now(self, counters) -> np.ndarray:
        w = self.wind_mean.copy()
        if self.dryden is not None:
            g = self.dryden.step(self.keys, counters)
            c, s = np.cos(self.heading), np.sin(self.heading)
            mw = self.wind_mean[:, :2]
            nm = np.linalg.norm(mw, axis=1)
            c = np.where(nm > 0, mw[:, 0] / np.where(nm > 0, nm, 1.0), c)
            s = np.where(nm > 0, mw[:, 1] / np.where(nm > 0, nm, 1.0), s)
            w[:, 0] += c * g[:, 0] - s * g[:, 1]
            w[:, 1] += s * g[:, 0] + c * g[:, 1]
            w[:, 2] += g[:, 2]
        self.wind = w
        return w

    def _push_force(self) -> np.ndarray | None:
        if not self.push_on:
            return None
        t = self.task.t
        p = -math.expm1(-self.rc.push_rate * self.control_dt)
        u = noise.uniforms(self.keys, t, noise.PUSH, 1)[:, 0]
        d = noise.normals(self.keys, t, noise.PUSH + 100, 3)
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        hit = (u < p)[:, None]
        return np.where(hit, d * (self.rc.push_impulse / self.control_dt), 0.0)

    def _wrench(self, base, push, counters):
        """The wrench of this physics step (compiled: ``realism_kernels.wrench_rows``)."""
        if not (self.drag_on or push is not None):
            return base
        from .tasks.base import run_rows

        W = np.empty((self.B, F.wrench_dim(self.n)))
        ctr = np.zeros(self.B, dtype=np.int64) if counters is None else counters
        turb = self.dryden is not None and counters is not None
        run_rows(wrench_rows, self.B, (
            self.task.S, self.task.P, self.keys, ctr, turb, self._Ad, self._G, self._C,
            self._x, self.wind_mean, self.heading, self._W0 if base is None else base,
            self._nopush if push is None else push, self._coef,
            float(self.rc.rotor_drag), W, self.wind))
        return W

    def _wrench_numpy(self, base, push, counters):
        """The numpy reference of ``_wrench`` (``disturbances``), for the tests."""
        if not (self.drag_on or push is not None):
            return base
        W = np.zeros((self.B, F.wrench_dim(self.n))) if base is None else np.array(
            np.broadcast_to(base, (self.B, base.shape[1])))
        if push is not None:
            W[:, 0:3] += push
        if self.drag_on:
            task = self.task
            wind = self._wind_now(counters) if self.wind_on else np.zeros((self.B, 3))
            S = task.S
            if self.rc.payload_drag > 0:
                R0 = S[:, K.R0_:K.R0_ + 9].reshape(self.B, 3, 3)
                W[:, 0:3] += payload_drag(R0, S[:, K.V0:K.V0 + 3], wind, self.rc.payload_drag,
                                          self.areas, self.rc.air_density)
            if self.rc.rotor_drag > 0:
                X = np.empty((self.B, self.n, 3))
                V = np.empty((self.B, self.n, 3))
                K.quad_pos_vel_batch(S, task.P, X, V)
                R = F.quad_field(S, "R", self.n).reshape(self.B, self.n, 3, 3)
                Fq = rotor_drag(R, V, wind, self.rc.rotor_drag)
                Wq = W[:, F.WRENCH_PAYLOAD_DIM:].reshape(self.B, self.n, F.WRENCH_QUAD_DIM)
                Wq[..., 0:3] += Fq
        return W

    def advance(self) -> None:
        """One control period of physics for every system (see the module docstring)."""
        task = self.task
        cmd = task.inputs
        if self.inner:
            cmd = np.concatenate([cmd, task.action_map.rate_cmd], axis=-1)
        if self.delay is not None:
            cmd = self.delay.push(task.t, cmd)
        base = task.wrench
        push = self._push_force()
        k = None if self.thrust_coeff is None else self.thrust_coeff[..., None]
        if not self.per_substep:
            U = np.ascontiguousarray(cmd[..., :4])
            if k is not None:
                U = U * k
            W = self._wrench(base, push, None)
            advance(task.S, U, task.P, self.dt, self.substeps, W, task.attached)
        else:
            for s in range(self.substeps):
                U = np.array(cmd[..., :4])
                if self.inner:
                    U[..., 1:] = task.action_map.rate_loop(task.S, cmd[..., 4:7], task)
                if self.lag:
                    self.U_act += self._alpha * (U - self.U_act)
                    U = self.U_act.copy()
                if k is not None:
                    U *= k
                W = self._wrench(base, push, task.t * self.substeps + s)
                advance(task.S, U, task.P, self.dt, 1, W, task.attached)
        task.inputs[:] = U
        self.applied_wrench = W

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
                            self.line.k, self._buf, Sm, self.task.S_measured, v.P, Xm, Vm))
        return ov, (job,), E


def true_params(task, b: int):
    """System b's true ``SystemParams`` (domain randomisation), or the task's nominal
    ``task.params`` where nothing is randomised: what a controller asks for when it wants
    the TRUE parameters (the baselines use the nominal ones)."""
    r = getattr(task, "realism", None)
    return task.params if r is None else r.true_params(b)
