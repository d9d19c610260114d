"""Draw docs/architecture.png: the layers of slung-env, bottom up (matplotlib only).

Run from the repository root::

    .venv/bin/python tools/make_architecture_figure.py

The figure is 9 in wide at 150 dpi (1350 px); every label is at least 9 pt, so it stays
legible shown 900 px wide. Arrows point from a layer to what it calls or reads.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

OUT = Path(__file__).resolve().parent.parent / "docs" / "architecture.png"

# colours by role
C_CORE = "#dbe9f6"      # physics
C_TABLE = "#fff2cc"     # layouts and configuration
C_TASK = "#e2f0d9"      # tasks and action maps
C_ADAPT = "#fce4d6"     # adapters
C_AGENT = "#ead1f5"     # agents
C_SIDE = "#e8e8e8"      # design tools
EDGE = "#404040"
FONT = "DejaVu Sans"


class Box:
    def __init__(self, ax, x, y, w, h, title, body, color, body_size=9.5):
        self.x, self.y, self.w, self.h = x, y, w, h
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0,rounding_size=0.12",
                                    fc=color, ec=EDGE, lw=1.2))
        ax.text(x + w / 2, y + h - 0.14, title, ha="center", va="top", fontsize=11,
                fontweight="bold", family=FONT)
        if body:
            ax.text(x + w / 2, y + h - 0.50, body, ha="center", va="top", fontsize=body_size,
                    linespacing=1.35, family=FONT)

    def top(self, f=0.5):
        return (self.x + f * self.w, self.y + self.h)

    def bottom(self, f=0.5):
        return (self.x + f * self.w, self.y)

    def left(self, f=0.5):
        return (self.x, self.y + f * self.h)

    def right(self, f=0.5):
        return (self.x + self.w, self.y + f * self.h)


def arrow(ax, start, end, label=None, dx=0.1, ha="left"):
    """A straight arrow, its label beside its middle."""
    ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=14, lw=1.3,
                                 color=EDGE, shrinkA=1, shrinkB=1))
    if label:
        mx, my = (start[0] + end[0]) / 2, (start[1] + end[1]) / 2
        ax.text(mx + (dx if ha == "left" else -dx), my, label, ha=ha, va="center",
                fontsize=9.5, style="italic", family=FONT)


def lane(ax, start, x_lane, end, label):
    """An elbow arrow in the left margin: from ``start`` across to x = x_lane (no step if
    start is already on it), down the lane, then right into ``end``."""
    ax.plot([start[0], x_lane, x_lane], [start[1], start[1], end[1]],
            color=EDGE, lw=1.3, solid_capstyle="butt")
    ax.add_patch(FancyArrowPatch((x_lane, end[1]), end, arrowstyle="-|>", mutation_scale=14,
                                 lw=1.3, color=EDGE, shrinkA=0, shrinkB=1))
    ax.text(x_lane - 0.09, (start[1] + end[1]) / 2, label, ha="right", va="center",
            rotation=90, fontsize=9.5, style="italic", family=FONT)


def main() -> None:
    W, H = 12.0, 11.5
    fig = plt.figure(figsize=(9.0, 9.0 * H / W))
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(0, W)
    ax.set_ylim(0, H)
    ax.axis("off")

    L, R = 1.35, 11.85          # main column (left lanes carry the long arrows)
    M = 8.75                    # main column's right edge on the rows with a side box
    S = M + 0.35                # side column

    agents = Box(ax, 0.15, 9.55, R - 0.15, 1.5, "agents/   policies act on a Task: act_task(task)",
                 "agents.registry BASELINES: constant_thrust, geometric  ·  ppo.PPOPolicy\n"
                 "agents.training: PPO runs, equilibrium gate, evaluation, export  ·  "
                 "train.py --task <name>", C_AGENT)
    adapters = Box(ax, L, 7.45, R - L, 1.6,
                   "adapters   thin; every constructor takes task=\"<name>\" (default \"hover\")",
                   "parallel_env / env (PettingZoo)  ·  SlungPayload-v0 (Gymnasium)  ·  rendering\n"
                   "vector: SlungVecEnv, SB3SharedVecEnv, SB3CentralVecEnv, SlungGymVectorEnv;\n"
                   "teams: SB3MixedTeamVecEnv (several n)  ·  "
                   "evaluation.evaluate", C_ADAPT)
    tasks = Box(ax, L, 4.75, 5.9, 2.2, "tasks/   Task template (registry.py)",
                "make_task(config, B) = task_class(config.task)(config, B)\n"
                "hooks: sample_systems, sample_state, before_physics,\n"
                "observe, compute_reward, terminate\n"
                "REASONS, REWARD_TERMS, Options, Reward\n"
                "registered: hover, track, engine_out", C_TASK)
    actions = Box(ax, L + 6.65, 4.75, R - L - 6.65, 2.2, "actions/   ActionMap",
                  "bounds(), apply(actions, task)\n"
                  "writes task.inputs (f, M)\nand task.last_action\n"
                  "registered: normalized,\nphysical, ctbr, ctatt,\nrotor_thrusts", C_TASK)
    config = Box(ax, L, 3.05, M - L, 1.2, "config.py   EnvConfig",
                 "system · timing · actuation · reset · termination · reward · options · realism\n"
                 "flat keywords: parallel_env(n=4, w_position=4.0, target=(0, 0, -1))", C_TABLE)
    design = Box(ax, S, 3.05, R - S, 1.2, "design/",
                 "layouts · sizing\nengine-out LP", C_SIDE)
    dynamics = Box(ax, L, 1.65, M - L, 0.95, "physics/dynamics.py   SlungState API",
                   "advance(S, U, P, dt, substeps, wrench, attached)  ·  step, tensions, hover_*",
                   C_CORE)
    kernel = Box(ax, L, 0.15, M - L, 1.05, "physics/kernel.py   compiled physics (numba)",
                 "pure functions over packed arrays: RK4, re-projection onto SO(3) and S²;\n"
                 "rigid links or cables  ·  "
                 "P: 1 or B rows  ·  wrench E, attached flags A", C_CORE)
    Box(ax, S, 0.15, R - S, 2.45, "fields.py",
        "the one table of\narray layouts, read\nby every layer:\nstate, obs, global\n"
        "state, wrench", C_TABLE)

    # calls, top down
    arrow(ax, agents.bottom(0.62), adapters.top(0.58), "SB3 VecEnvs, act_parallel, act_gym")
    arrow(ax, adapters.bottom(0.28), tasks.top(0.33), "make_task")
    arrow(ax, tasks.right(0.5), actions.left(0.5))
    ax.text((tasks.x + tasks.w + actions.x) / 2, tasks.y + 0.5 * tasks.h + 0.2, "apply",
            ha="center",
            fontsize=9.5, style="italic", family=FONT)
    arrow(ax, tasks.bottom(0.5), config.top(0.4), "config groups")
    arrow(ax, actions.bottom(0.3), config.top(0.87), "limits", ha="right")
    arrow(ax, design.left(0.5), config.right(0.5))
    arrow(ax, config.bottom(0.5), dynamics.top(0.5), "hover thrusts, check()")
    arrow(ax, dynamics.bottom(0.5), kernel.top(0.5), "step_serial / step_parallel")
    lane(ax, (0.62, agents.y), 0.62, tasks.left(0.75), "act_task(task)")
    lane(ax, tasks.left(0.2), 1.0, dynamics.left(0.5), "advance(...)")

    ax.text(0.15, 11.42, "slung-env: layers, bottom up (arrows: calls / reads)", fontsize=10,
            color="#404040", va="top", family=FONT)
    fig.savefig(OUT, dpi=150)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
