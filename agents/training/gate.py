"""The equilibrium gate: refuse to train on a system whose constant-thrust hover does not
hold (``GateError``)."""

from __future__ import annotations

import numpy as np


#: Tolerance of the task-level hover rollout (m, rad). The exact equilibrium drifts by
#: rounding only (~1e-15); a wrong thrust mapping of even 1e-6 N drifts far more in 10 s.
TASK_HOVER_TOL = 1e-8


class GateError(Exception):
    """The configuration must not be trained on (invalid, or not in equilibrium)."""


#: Realism fields that move a hover on purpose (zeroed by ``undisturbed``).
_DISTURBING = ("push_rate", "payload_mass_range", "payload_inertia_range", "com_offset_range",
               "link_length_range", "quad_mass_range", "thrust_coeff_range",
               "motor_tau_range") + tuple(f"{k}_{g}" for k in ("noise", "bias") for g in (
                   "position", "velocity", "attitude", "rate", "link", "link_rate"))


def undisturbed(config):
    """``config`` without wind, pushes, domain randomisation and sensor noise or bias, so
    that an exact hover must hold (drag, motor lag, latencies and the action mode are kept:
    at an exact hover in still air they change nothing, and the gate checks them)."""
    import dataclasses

    r = config.realism
    if not r.active:
        return config
    calm = dataclasses.replace(r, wind_mean=(0.0, 0.0, 0.0), turbulence_sigma=(0.0, 0.0, 0.0),
                               **{k: 0 if k == "push_rate" or "range" in k else 0.0
                                  for k in _DISTURBING})
    return config.replace(realism=calm)


def equilibrium_gate(config, duration: float | None = None, tol: float | None = None,
                     task_tol: float = TASK_HOVER_TOL, policy=None, verbose: bool = True) -> dict:
    """Check the constant-thrust hover equilibrium of ``config``; raise ``GateError`` if not.

    1. ``hover_check(config.system_params, duration, dt=physics_dt)``: the physics alone.
    2. ``ConstantThrustPolicy`` (or ``policy``) in a ``make_task(config, 1)`` (the config's task) from
       ``reset(perturb=False)`` for ``duration`` s (default: the episode length): the
       env's action mapping (normalized 0 -> hover share) and stepping, measured as the
       maximal drift of payload position (m), payload attitude, link directions and quad
       attitudes (rad) from the start; it must stay below ``task_tol`` and not terminate.
       A task with scheduled disturbances (``engine_out``'s failure) runs without them
       (its ``disable_disturbances()``): the gate checks the hover, not the scenario.
       Likewise the realism models that move the hover on purpose (wind, pushes,
       randomised parameters, sensor noise and bias: ``undisturbed``) are off in this
       rollout; the action abstraction, motor lag and latencies stay on.
    Returns the drifts.
    """
    from agents.constant_thrust import HOVER_TOL, ConstantThrustPolicy, hover_check
    from slung_env.physics.dynamics import (SlungState, link_directions, rotation_angle,
                                            vector_angle)
    from slung_env.tasks import make_task

    duration = config.episode_seconds if duration is None else float(duration)
    tol = HOVER_TOL if tol is None else float(tol)
    try:
        res = hover_check(config.system_params, duration=duration, dt=config.physics_dt, tol=tol,
                          x0=config.target)
    except ValueError as exc:
        raise GateError(f"hover check could not run: {exc}") from exc
    if verbose:
        print(res.report())
    if not res.passed:
        raise GateError("the constant-thrust hover is not an equilibrium of this system "
                        f"(drift {max(res.max_drift.values()):.3e} >= tolerance {tol:.0e})")

    policy = ConstantThrustPolicy() if policy is None else policy
    task = make_task(undisturbed(config), 1)
    disable = getattr(task, "disable_disturbances", None)   # e.g. engine_out's failure
    if disable is not None:
        disable()
    task.reset(perturb=False)
    policy.reset(task)
    steps = int(round(duration * config.control_hz))
    states = [task.S[0].copy()]
    reason = ""
    for _ in range(steps):
        term, _ = task.step(policy.act_task(task))
        states.append(task.S[0].copy())
        if term[0]:
            reason = task.reason(0)
            break
    st = SlungState.from_array(np.array(states), task.params.link_model)
    s0 = st[0]
    q = link_directions(task.params, st)
    drift = {
        "payload_position": float(np.max(np.linalg.norm(st.x0 - s0.x0, axis=-1))),
        "payload_attitude": float(np.max(rotation_angle(st.R0, s0.R0))),
        "link_direction": float(np.max(vector_angle(q, q[0]))),
        "quad_attitude": float(np.max(rotation_angle(st.R, s0.R))),
    }
    passed = not reason and all(np.isfinite(v) and v < task_tol for v in drift.values())
    if verbose:
        print(f"constant-thrust rollout in task {config.task!r} ({getattr(policy, 'name', 'policy')}, "
              f"reset(perturb=False), {len(states) - 1} steps at {config.control_hz:g} Hz)")
        for k, v in drift.items():
            print(f"  max |{k} drift| = {v:.3e}")
        print(f"  tolerance {task_tol:.0e}: {'PASS' if passed else 'FAIL'}"
              + (f" (terminated: {reason})" if reason else ""))
    if not passed:
        why = f"it terminated ({reason})" if reason else (
            f"drift {max(drift.values()):.3e} >= tolerance {task_tol:.0e}")
        raise GateError("the hover action does not hold the hover configuration in the task: "
                        f"{why}; check the action mapping / hover thrusts")
    return {"physics": res.max_drift, "task": drift}
