"""Constant-thrust baseline and the hover-equilibrium check.

The baseline applies the static hover thrusts ``hover_thrusts(params)`` (N) and zero body
moments, forever. From the exact hover configuration it must not move: that confirms the
physics equilibrium (and the layout) before any agent trains. From a perturbed state it does
not recover, which is what the learned and classical controllers are for.

CLI::

    python -m agents.constant_thrust [--n 3] [--duration 10] [--dt 0.005] [--plot FILE]
                                     [--link-tilt-deg 0]

``--link-tilt-deg`` (and ``link_tilt`` in rad in the API) checks the tilted-link
equilibrium instead (``docs/tilted_links.md``).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field

import numpy as np

from slung_env.physics.dynamics import (DEFAULT_DT, SlungState, hover_state, hover_thrusts,
                                link_directions, rotation_angle, step_packed, vector_angle)
from slung_env.params import SystemParams

from .base import Policy

#: Default pass/fail tolerance of the hover check (m for positions, rad for angles).
HOVER_TOL = 1e-10


class ConstantThrustPolicy(Policy):
    """Hover thrusts and zero moments, whatever the state.

    On an env it is the zero action in normalized mode and ``(f_hover, 0, 0, 0)`` in
    physical mode. ``inputs()`` gives the physical inputs ``(f (n,), M (n, 3))``.
    ``params`` is optional for env use (the task's own parameters are used there);
    ``link_tilt`` (rad) picks the tilted-link hover thrusts (on an env: the config's
    ``hover_link_tilt_deg`` through ``config.hover_thrusts``).
    """

    name = "constant_thrust"

    def __init__(self, params: SystemParams | None = None, link_tilt: float = 0.0):
        self.params = params
        if params is not None:
            self.f = hover_thrusts(params, link_tilt=link_tilt)
            self.M = np.zeros((params.n, 3))

    def act_task(self, task) -> np.ndarray:
        a = np.zeros((task.B, task.n, 4))
        if task.config.action_mode == "physical":
            a[..., 0] = task.config.hover_thrusts
        return a

    def inputs(self):
        return self.f.copy(), self.M.copy()

    def packed_inputs(self, batch: int = 1) -> np.ndarray:
        """The kernel's input array U (batch, n, 4): ``(f_i, M_i)`` per quad."""
        U = np.zeros((batch, self.params.n, 4))
        U[..., 0] = self.f
        return U


@dataclass
class HoverCheckResult:
    """Outcome of ``hover_check``. Drifts are maxima over time (and over quads)."""

    passed: bool
    max_drift: dict
    tol: float
    duration: float
    dt: float
    n: int
    times: np.ndarray = field(repr=False)
    states: np.ndarray = field(repr=False)

    def report(self) -> str:
        lines = [f"constant-thrust hover check: n={self.n}, {self.duration:g} s at dt={self.dt:g} s"]
        units = {"payload_position": "m", "payload_attitude": "rad", "link_direction": "rad",
                 "quad_attitude": "rad"}
        for k, v in self.max_drift.items():
            lines.append(f"  max |{k} drift| = {v:.3e} {units[k]}")
        lines.append(f"  tolerance {self.tol:.0e}: {'PASS' if self.passed else 'FAIL'}")
        return "\n".join(lines)


def hover_check(params: SystemParams, duration: float = 10.0, dt: float = DEFAULT_DT,
                tol: float = HOVER_TOL, f=None, x0=(0.0, 0.0, 0.0), link_tilt: float = 0.0,
                R=None) -> HoverCheckResult:
    """Roll out the constant-thrust baseline from the hover layout and measure the drift.

    ``f`` (N, shape (n,)) overrides the thrusts (e.g. equal thrusts on an asymmetric layout,
    which must FAIL). ``link_tilt`` (rad): start from the tilted-link equilibrium with its
    thrusts (``hover_state`` / ``hover_thrusts``); ``R`` (n, 3, 3) overrides the start's
    quad attitudes (e.g. level quads on tilted links, which must FAIL). Passes when every
    drift is below ``tol``.
    """
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite number > 0 (s), got {duration!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 (s), got {dt!r}")
    start = hover_state(params, x0, link_tilt=link_tilt)
    if R is not None:
        start.R[...] = np.asarray(R, dtype=np.float64)
    policy = ConstantThrustPolicy(params, link_tilt=link_tilt)
    U = policy.packed_inputs()
    if f is not None:
        f = np.asarray(f, dtype=np.float64)
        if f.shape != (params.n,):
            raise ValueError(f"f must have shape ({params.n},), got {f.shape}")
        U[0, :, 0] = f
    steps = int(round(duration / dt))
    states = np.empty((steps + 1, params.state_dim))
    states[0] = start.data
    S = start.data[None].copy()
    for k in range(steps):
        step_packed(params, S, U, dt)
        states[k + 1] = S[0]
    st = SlungState.from_array(states, params.link_model)
    q, q0 = link_directions(params, st), link_directions(params, start)
    drift = {
        "payload_position": float(np.max(np.linalg.norm(st.x0 - start.x0, axis=-1))),
        "payload_attitude": float(np.max(rotation_angle(st.R0, start.R0))),
        "link_direction": float(np.max(vector_angle(q, q0))),
        "quad_attitude": float(np.max(rotation_angle(st.R, start.R))),
    }
    passed = bool(all(np.isfinite(v) and v < tol for v in drift.values()))
    return HoverCheckResult(passed, drift, tol, duration, dt, params.n,
                            np.arange(steps + 1) * dt, states)


def _tilt_deg(value: float) -> float:
    from slung_env.design.layouts import check_link_tilt

    return check_link_tilt(value, "--link-tilt-deg", "deg")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=3, help="number of quads (paper layout), default 3")
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    ap.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"step in s (default {DEFAULT_DT})")
    ap.add_argument("--tol", type=float, default=HOVER_TOL, help="pass/fail tolerance (m, rad)")
    ap.add_argument("--plot", metavar="FILE", help="save the time-series figure (PNG)")
    ap.add_argument("--link-tilt-deg", type=float, default=0.0, metavar="DEG",
                    help="links tilted outward by DEG in [0, 90) (default 0: vertical)")
    args = ap.parse_args(argv)
    try:
        params = SystemParams.paper_example(args.n)
        res = hover_check(params, args.duration, args.dt, args.tol,
                          link_tilt=math.radians(_tilt_deg(args.link_tilt_deg)))
    except ValueError as exc:
        ap.error(str(exc))
    print(res.report())
    if args.plot:
        from slung_env.plotting import plot_timeseries

        path = plot_timeseries(params, res.times, res.states, args.plot,
                               title=f"constant-thrust hover, n={args.n}: "
                                     f"{'PASS' if res.passed else 'FAIL'}")
        print(f"  plot written to {path}")
    return 0 if res.passed else 1


if __name__ == "__main__":
    sys.exit(main())
