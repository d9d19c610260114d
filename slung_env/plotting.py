"""Time-series plots of a trajectory (the seed paper's Figures 4 and 5, for any rollout).

Plots are drawn with matplotlib's Agg backend and saved to a file. The inertial frame has
e3 DOWN; positions are plotted as stored (so "z" is depth, altitude is ``-z``), and the axis
labels say so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .physics.dynamics import SlungState, link_directions, quad_positions_velocities
from .params import SystemParams

_AX = ("x", "y", "z")


def plot_timeseries(params: SystemParams, times: np.ndarray, states: SlungState | np.ndarray,
                    path: str | Path, title: str = "") -> Path:
    """Save a figure of the payload position, velocity and angular velocity, the link
    directions, and the quad positions, velocities and angular velocities over ``times``.

    ``states`` is a batched ``SlungState`` (T rows) or a packed (T, 18 + 18 n) array.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    st = states if isinstance(states, SlungState) else SlungState.from_array(
        np.asarray(states), params.link_model)
    t = np.asarray(times)
    X, V = quad_positions_velocities(params, st)
    q = link_directions(params, st)
    n = params.n
    panels = [
        ("payload position x0 (m)", [st.x0[:, k] for k in range(3)], _AX),
        ("payload velocity v0 (m/s)", [st.v0[:, k] for k in range(3)], _AX),
        ("payload angular velocity Omega0 (rad/s, body)", [st.Omega0[:, k] for k in range(3)], _AX),
        ("link directions q_i (components)", [q[:, i, k] for i in range(n) for k in range(3)],
         [f"q{i+1}{_AX[k]}" for i in range(n) for k in range(3)]),
        ("quad positions x_i (m)", [X[:, i, k] for i in range(n) for k in range(3)],
         [f"x{i+1}{_AX[k]}" for i in range(n) for k in range(3)]),
        ("quad velocities v_i (m/s)", [V[:, i, k] for i in range(n) for k in range(3)],
         [f"v{i+1}{_AX[k]}" for i in range(n) for k in range(3)]),
        ("quad angular velocities Omega_i (rad/s, body)",
         [st.Omega[:, i, k] for i in range(n) for k in range(3)],
         [f"W{i+1}{_AX[k]}" for i in range(n) for k in range(3)]),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.1 * len(panels)), sharex=True)
    for ax, (label, series, names) in zip(axes, panels):
        for y, name in zip(series, names):
            ax.plot(t, y, lw=1.0, label=name)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
        if len(names) <= 9:
            ax.legend(fontsize=6, ncol=min(len(names), 9), loc="upper right")
    axes[-1].set_xlabel("time (s)   [inertial frame: e3 points down, altitude = -z]")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
