"""The sizing figure (matplotlib, imported only when a figure is drawn).

Frames: the payload body frame of ``layouts`` (e3 pointing DOWN); lengths in metres (m).
"""

from __future__ import annotations

import math

import numpy as np

from ._numbers import _check_number
from .layouts import attachment_points, link_directions
from .sizing import MAX_COUNT, SizingResult


def plot_sizing(result: SizingResult, path: str, l: float | None = None) -> None:
    """Save the paper's figure: attachment points on the top face (left) and a 3D view of
    quads, links and payload (right). Quads sit at ``rho_i - l q_i`` on links of length
    ``l`` (m; default the result's ``link_length``): vertical (``q_i = e3``), or tilted
    outward by the result's ``link_tilt_deg`` (``layouts.link_directions``), when the top
    view shows the quads on their wider polygon, each joined to its attachment point. e3
    points DOWN, so the 3D view plots ``-z`` upwards.

    When n == 0 the rejected ns layout is drawn (its quads overlap their safety circles).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    l = _check_number("l", result.link_length if l is None else l, "m")
    W, H, Z = result.dims
    count = result.n or (result.n_safety if result.n_safety and result.n_safety <= MAX_COUNT
                         else 0)
    rho = attachment_points(count, result.dims, result.layout) if count else np.zeros((0, 3))
    r_q = result.quad_radius
    tilt = math.radians(result.link_tilt_deg) if count else 0.0
    quads = rho - l * link_directions(rho, tilt)           # x_i = rho_i - l q_i (R0 = I)

    fig = Figure(figsize=(12, 5.5))
    FigureCanvasAgg(fig)  # the Agg backend, without touching pyplot's global state
    ax = fig.add_subplot(1, 2, 1)
    ax.add_patch(Rectangle((-W / 2, -H / 2), W, H, fill=True, fc="0.9", ec="k"))
    for i, (x, y) in enumerate(quads[:, :2]):
        ax.add_patch(Circle((x, y), r_q, fc="tab:blue", alpha=0.25, ec="tab:blue"))
        ax.add_patch(Circle((x, y), result.d_safe / 2, fill=False, ec="tab:red", ls="--"))
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 4))
        if tilt:
            ax.plot([rho[i, 0], x], [rho[i, 1], y], "k-", lw=0.8)
    ax.plot(rho[:, 0], rho[:, 1], "ko", ms=4)
    ax.plot([0], [0], "k+", ms=10)
    reach = max(W / 2, H / 2, *(np.abs(quads[:, :2]).ravel() + 1.5 * r_q)) * 1.1
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, payload frame)")
    ax.set_ylabel("y (m, payload frame)")
    what = (f"{count} attachment points" if result.n else
            f"REJECTED ns = {count} layout" if count else "no count lifts the payload")
    on = (f", links tilted {result.link_tilt_deg:.2f} deg outward (quads on the outer "
          "polygon)" if tilt else "")
    ax.set_title(f"top face: {what} ({result.layout} layout){on}\n"
                 f"blue: quad r_q = {r_q:g} m, dashed: d_safe/2 (touching = d_safe apart)",
                 fontsize=9)

    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    _draw_box(ax3, W, H, Z)
    ring = np.linspace(0.0, 2.0 * math.pi, 40)
    top = Z / 2.0                       # display height -z of the top face
    for (x, y), (qx, qy, qz) in zip(rho[:, :2], quads):
        up = -qz                                                      # display height
        ax3.plot([x, qx], [y, qy], [top, up], "k-", lw=1)             # link
        ax3.plot(qx + r_q * np.cos(ring), qy + r_q * np.sin(ring), np.full(ring.size, up),
                 color="tab:blue")                                    # propeller disc
        ax3.scatter([qx], [qy], [up], color="tab:blue", s=12)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("-z (m, up; e3 points down)")
    span = max(W, H, 2 * reach)
    ax3.set_box_aspect((span, span, top + l + Z / 2))
    ax3.set_xlim(-span / 2, span / 2)
    ax3.set_ylim(-span / 2, span / 2)
    ax3.set_zlim(-Z / 2, top + l * 1.05)
    ax3.set_title(f"quads at rho_i - l q_i, l = {l:g} m, tilt {result.link_tilt_deg:.2f} deg"
                  if tilt else f"quads at rho_i - l e3, l = {l:g} m", fontsize=9)
    fig.suptitle(result.message.splitlines()[0], fontsize=9, wrap=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _draw_box(ax, W: float, H: float, Z: float) -> None:
    """Edges of the payload box, display z = -body z."""
    xs, ys, zs = (-W / 2, W / 2), (-H / 2, H / 2), (-Z / 2, Z / 2)
    for y in ys:
        for z in zs:
            ax.plot(xs, (y, y), (z, z), color="0.4")
    for x in xs:
        for z in zs:
            ax.plot((x, x), ys, (z, z), color="0.4")
        for y in ys:
            ax.plot((x, x), (y, y), zs, color="0.4")
