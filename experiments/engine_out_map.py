"""The engine-out map: the static LP against the dynamics.

For n in {3, ..., 8} at the paper's masses and layout, both ``dead_weight`` and
``release``, and three thrust capabilities around the LP's threshold ``s*`` (the least
capability that survives the loss of ANY one quad, ``failure_verdict`` maximised over k):
below (0.85 s*, but at least 1.03 x the hover share so the swarm can hover before the
failure), near (1.05 s*) and well above (1.3 s*). Where no thrust survives (``s* = inf``),
the capabilities are 2, 3 and 4 x the hover share. Each cell runs ``--episodes`` seeded
episodes of ``engine_out`` with the failure-aware ``GeometricController``: a random quad
fails at a random time in (1, 2.5) s of a 6 s episode, from small start perturbations
(0.25 x hover's reset ranges, so the cell measures the failure, not the reset).

A cell's "survived" is the task's success: no termination, and over the last 2 s the
payload within 0.3 m of the target and 10 degrees of level (the level hover the LP
certifies was reached). "no term" is the weaker rate of episodes without any termination;
"max tilt" the largest payload tilt in the last 2 s of the episodes that held the position
(no termination, within 0.3 m), tilt aside.

    PYTHONPATH=. python experiments/engine_out_map.py [--episodes 10] \
        [--out experiments/results/engine_out_map]

writes ``engine_out.md`` (the table) and ``engine_out_map.png`` (the heat map) there.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents import GeometricController  # noqa: E402
from slung_env import EnvConfig  # noqa: E402
from slung_env.design.engine_out import failure_verdict  # noqa: E402
from slung_env.evaluation import evaluate  # noqa: E402

NS = (3, 4, 5, 6, 7, 8)
MODES = ("dead_weight", "release")
LEVELS = ("below", "near", "above")
FACTORS = {"below": 0.85, "near": 1.05, "above": 1.3}
SEED = 20_000
#: The cells' timing (``EnvConfig`` keywords; ``--control-hz``): {} is the env's default.
TIMING: dict = {}
#: Episode lengths (s) of the longer dead_weight runs (``longer``).
LONGER_SECONDS = (10.0, 14.0)


def threshold(n: int, mode: str) -> tuple[float, float]:
    """(s*, hover share) for n quads at the paper's masses: s* = max_k required thrust."""
    cfg = EnvConfig.make(n=n)
    p = cfg.system_params
    s = max(failure_verdict(p.rho, p.m0, p.m, 100.0, k, mode, g=p.g).required_thrust
            for k in range(n))
    return s, float(np.max(cfg.hover_thrusts))


def thrusts(n: int, mode: str) -> dict:
    s, hover = threshold(n, mode)
    if math.isinf(s):
        return {"below": 2.0 * hover, "near": 3.0 * hover, "above": 4.0 * hover}
    return {"below": max(FACTORS["below"] * s, 1.03 * hover), "near": FACTORS["near"] * s,
            "above": FACTORS["above"] * s}


def run_cell(n: int, mode: str, thrust: float, episodes: int) -> dict:
    cfg = EnvConfig.make(task="engine_out", n=n, failure_mode=mode, max_thrust=thrust,
                         episode_seconds=6.0, failure_window=(1.0, 2.5),
                         reset=EnvConfig().reset.scaled(0.25), **TIMING)
    p = cfg.system_params
    verdicts = [failure_verdict(p.rho, p.m0, p.m, thrust, k, mode, g=p.g) for k in range(n)]
    worst = min(verdicts, key=lambda v: v.margin)
    m = evaluate(GeometricController(cfg), cfg, episodes=episodes, seed=SEED + 1000 * n)
    return {"n": n, "mode": mode, "thrust": thrust, "lp_feasible": worst.feasible,
            "required": worst.required_thrust, "margin_fraction": worst.margin_fraction,
            "tension_margin": min(v.tension_margin for v in verdicts),
            "degenerate": any(v.degenerate for v in verdicts),
            "survived": m["success_rate"], "no_termination": m["survival_rate"],
            "terminations": m["terminations"], "final_err": m["mean_final_position_error"],
            "held": m["held_rate"], "max_tilt": m["max_settled_tilt_deg"]}


def undamped(episodes: int) -> list:
    """dead_weight with ``dead_link_damping=0`` (the undamped rigid link) for n = 6..8 at
    1.3 s* and 2 s*: the transient the statics do not see."""
    rows = []
    for n in (6, 7, 8):
        s, _ = threshold(n, "dead_weight")
        for f in (1.3, 2.0):
            cfg = EnvConfig.make(task="engine_out", n=n, failure_mode="dead_weight",
                                 max_thrust=f * s, episode_seconds=6.0,
                                 failure_window=(1.0, 2.5), dead_link_damping=0.0,
                                 reset=EnvConfig().reset.scaled(0.25), **TIMING)
            m = evaluate(GeometricController(cfg), cfg, episodes=episodes, seed=SEED + 1000 * n)
            rows.append((n, f, f * s, m["success_rate"], m["terminations"]))
    return rows


def longer(episodes: int) -> list:
    """dead_weight (damped, the default) for n = 5..8 at the map's thrusts, in episodes of
    10 and 14 s instead of 6 (the same failure window): does the 6 s survival last?"""
    rows = []
    for n in (5, 6, 7, 8):
        for level, thrust in thrusts(n, "dead_weight").items():
            if n == 5 and level == "above":
                continue
            for secs in LONGER_SECONDS:
                cfg = EnvConfig.make(task="engine_out", n=n, failure_mode="dead_weight",
                                     max_thrust=thrust, episode_seconds=secs,
                                     failure_window=(1.0, 2.5),
                                     reset=EnvConfig().reset.scaled(0.25), **TIMING)
                m = evaluate(GeometricController(cfg), cfg, episodes=episodes,
                             seed=SEED + 1000 * n)
                rows.append((n, level, thrust, secs, m["success_rate"], m["terminations"]))
    return rows


def verdict_class(r: dict) -> str:
    """What the acceptance expects of the cell: ``survive`` (feasible with a thrust margin
    >= 10% and a positive tension margin), ``fail`` (infeasible), ``degenerate``
    (thrust-feasible, but every static hover after some failure needs a slack link:
    ``FailureVerdict.degenerate``; explained), ``margin<10%`` (feasible but marginal:
    explained)."""
    if not r["lp_feasible"]:
        return "fail"
    if r["degenerate"]:
        return "degenerate"
    return "survive" if r["margin_fraction"] >= 0.10 else "margin<10%"


def agrees(r: dict) -> bool:
    c = verdict_class(r)
    return (r["survived"] >= 0.95) if c == "survive" else (r["survived"] == 0.0) if c == "fail" else True


def _mark(r: dict) -> str:
    c = verdict_class(r)
    if c in ("margin<10%", "degenerate"):
        return "(marginal)" if c == "margin<10%" else "(degenerate)"
    return "yes" if agrees(r) else "**NO**"


def table(rows: list) -> str:
    head = ("| n | mode | level | thrust (N) | LP s* (N) | LP verdict | margin | tension margin "
            "(N) | survived | no term | max tilt | terminations | agrees |")
    out = [head, "|" + "---|" * 13]
    for r in rows:
        req = "never" if math.isinf(r["required"]) else f"{r['required']:.2f}"
        mar = "-" if math.isinf(r["margin_fraction"]) else f"{100 * r['margin_fraction']:+.0f}%"
        ten = "-" if math.isinf(r["tension_margin"]) else f"{r['tension_margin']:.2f}"
        term = ", ".join(f"{k} {v}" for k, v in r["terminations"].items())
        tilt = "-" if not np.isfinite(r["max_tilt"]) else f"{r['max_tilt']:.1f}°"
        out.append(f"| {r['n']} | {r['mode']} | {r['level']} | {r['thrust']:.2f} | {req} | "
                   f"{'feasible' if r['lp_feasible'] else 'infeasible'} | {mar} | {ten} | "
                   f"{100 * r['survived']:.0f}% | {100 * r['no_termination']:.0f}% | {tilt} | "
                   f"{term} | "
                   f"{_mark(r)} |")
    return "\n".join(out)


def figure(rows: list, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.8), constrained_layout=True)
    for ax, mode in zip(axes, MODES):
        grid = np.zeros((len(NS), len(LEVELS)))
        for r in rows:
            if r["mode"] == mode:
                grid[NS.index(r["n"]), LEVELS.index(r["level"])] = r["survived"]
        im = ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", origin="lower", aspect="auto")
        for r in rows:
            if r["mode"] != mode:
                continue
            i, j = NS.index(r["n"]), LEVELS.index(r["level"])
            lp = ("LP: never" if math.isinf(r["required"]) else "LP: slack" if r["degenerate"]
                  else f"LP {'ok' if r['lp_feasible'] else 'no'} {100 * r['margin_fraction']:+.0f}%")
            ax.text(j, i, f"{100 * r['survived']:.0f}%\n{lp}\n{r['thrust']:.1f} N",
                    ha="center", va="center", fontsize=7.5)
        ax.set_xticks(range(len(LEVELS)), ["below s*", "near s*", "above s*"])
        ax.set_yticks(range(len(NS)), [f"n = {n}" for n in NS])
        ax.set_title(f"{mode}: survived (geometric) vs LP")
    fig.colorbar(im, ax=axes, shrink=0.8, label="survived (success rate)")
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    results = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--out", default=os.path.join(results, "engine_out_map"))
    ap.add_argument("--n", type=int, nargs="*", default=list(NS))
    ap.add_argument("--control-hz", type=float, default=None,
                    help="the cells' control rate (a divisor of 200 Hz: 5 ms physics steps); "
                         "default: the env's")
    args = ap.parse_args(argv)
    if args.control_hz is not None:
        if not (args.control_hz > 0 and (200 / args.control_hz).is_integer()):
            ap.error(f"--control-hz must divide 200 (5 ms physics steps), got {args.control_hz:g}")
        TIMING.update(control_hz=args.control_hz, substeps=int(round(200 / args.control_hz)))
    t0 = time.time()
    rows = []
    for n in args.n:
        for mode in MODES:
            for level, thrust in thrusts(n, mode).items():
                r = run_cell(n, mode, thrust, args.episodes)
                r["level"] = level
                rows.append(r)
                print(f"n={n} {mode:<11} {level:<5} {thrust:6.2f} N  LP "
                      f"{'feasible' if r['lp_feasible'] else 'infeasible':<10} "
                      f"margin {100 * r['margin_fraction']:+6.1f}%  survived "
                      f"{100 * r['survived']:3.0f}%  no-term {100 * r['no_termination']:3.0f}%  "
                      f"{r['terminations']}", flush=True)
    elapsed = time.time() - t0
    print(f"{len(rows)} cells x {args.episodes} episodes in {elapsed:.0f} s")
    und = undamped(args.episodes)
    lon = longer(args.episodes)
    elapsed = time.time() - t0
    os.makedirs(args.out, exist_ok=True)
    figure(rows, os.path.join(args.out, "engine_out_map.png"))
    with open(os.path.join(args.out, "engine_out.md"), "w") as fh:
        fh.write(report(rows, und, lon, args.episodes, elapsed))
    return 0


def explain(r: dict, lon: list = ()) -> str | None:
    """One line on a cell the acceptance does not simply pass (None: nothing to explain)."""
    c = verdict_class(r)
    if c == "survive" and r["survived"] >= 0.95:
        return None
    tilted = (f"; {100 * r['held']:.0f}% held the position (no termination, within 0.3 m), "
              f"{100 * (r['held'] - r['survived']):.0f}% only further than 10° off level (up to "
              f"{r['max_tilt']:.1f}°): not the level hover the LP certifies"
              if r["held"] > r["survived"] else "")
    if c == "fail" and r["survived"] == 0.0:
        if r["held"] > 0:
            return (f"n = {r['n']} {r['mode']} {r['level']}: infeasible, and no episode "
                    f"reached a level hover, as the LP says{tilted}. With the payload tilted, "
                    "the surviving cables' lines of action move, and a load the level statics "
                    "rule out can be carried for a while"
                    + (" (here while the dead quad still stands on its link, a damped inverted "
                       "pendulum that takes seconds to fall)" if r["mode"] == "dead_weight"
                       else "") + ".")
        if r["no_termination"] > 0:
            return (f"n = {r['n']} {r['mode']} {r['level']}: infeasible and never settled, as "
                    f"the LP says; {100 * r['no_termination']:.0f}% of the episodes were not "
                    "terminated within 6 s (the payload sags or drifts slowly: too little "
                    "thrust or an unbalanced moment, but not yet past a termination bound).")
        return None
    if c == "degenerate":
        return (f"n = {r['n']} {r['mode']} {r['level']} (survived {100 * r['survived']:.0f}%): "
                f"**thrust-feasible ({100 * r['margin_fraction']:+.0f}%) but degenerate.** "
                f"Every static hover leaves a surviving link at zero tension (tension margin "
                f"{r['tension_margin']:.2f} N)"
                + (": losing one corner of the square leaves the centre of mass ON the "
                   "diagonal between its two neighbours, so the third quad can carry no "
                   "tension at all" if r["n"] == 4 else "")
                + ". The hover sits on the slack boundary, and any transient slackens that "
                "link (``link_slack``; a cable cannot push). The LP reports it "
                f"(`FailureVerdict.degenerate`): no survival claim{tilted}.")
    if c == "margin<10%":
        return (f"n = {r['n']} {r['mode']} {r['level']}: feasible with a margin under 10% "
                f"({100 * r['margin_fraction']:+.1f}%): no claim; survived "
                f"{100 * r['survived']:.0f}%{tilted}.")
    if c == "fail" and r["mode"] == "dead_weight":
        later = {secs: sr for n, level, _, secs, sr, _ in lon
                 if (n, level) == (r["n"], r["level"])}
        gone = [secs for secs, sr in sorted(later.items()) if sr == 0.0]
        after = ("in " + ", ".join(f"{secs:.0f} s episodes {100 * sr:.0f}%"
                                   for secs, sr in sorted(later.items()))
                 + (f": none survives by {gone[0]:.0f} s" if gone else "") if later else
                 "not run in longer episodes")
        return (f"n = {r['n']} {r['mode']} {r['level']}: **LP infeasible, survived "
                f"{100 * r['survived']:.0f}%** ({r['terminations']}): the dead quad still "
                "stands on its link when the 6 s episode ends (a damped inverted pendulum "
                "that takes seconds to fall), so the hanging dead weight the LP has no hover "
                f"for is not reached yet; {after} (below).")
    return (f"n = {r['n']} {r['mode']} {r['level']}: LP {verdict_class(r)}, survived "
            f"{100 * r['survived']:.0f}% ({r['terminations']}): a transient the statics do not "
            "see.")


def report(rows, und, lon, episodes, elapsed) -> str:
    timing = EnvConfig(**TIMING)
    surv = [r for r in rows if verdict_class(r) == "survive"]
    fail = [r for r in rows if verdict_class(r) == "fail"]
    ok_s = sum(r["survived"] >= 0.95 for r in surv)
    ok_f = sum(r["survived"] == 0.0 for r in fail)
    lines = [
        "# The engine-out map: the LP against the dynamics",
        "",
        "![survival per cell, beside the LP verdict](engine_out_map.png)",
        "",
        "*(Written by `experiments/engine_out_map.py`: `PYTHONPATH=. python "
        f"experiments/engine_out_map.py --episodes {episodes}"
        + (f" --control-hz {TIMING['control_hz']:g}" if TIMING else "")
        + f"`, {elapsed:.0f} s on one core.)*",
        "",
        "Each cell: n quads at the paper's masses and layout (`EnvConfig(n=n)`, "
        f"{'the env' + chr(39) + 's default ' if not TIMING else ''}{timing.control_hz:g} Hz "
        f"control with {timing.substeps} substeps of {1000 * timing.physics_dt:g} ms), one "
        "failure mode, one thrust capability "
        "(per quad), "
        f"{episodes} seeded episodes of the `engine_out` task with the failure-aware "
        "`GeometricController`: a random quad fails at a random time in (1, 2.5) s of a 6 s "
        "episode, from small start perturbations (0.25 x hover's reset ranges: the cell "
        "measures the failure, not the reset). The thrust levels are around the LP threshold "
        "s* (the least capability that survives the loss of ANY quad, "
        "`failure_verdict` maximised over k): 0.85 s* (at least 1.03 x the hover share), "
        "1.05 s* and 1.3 s*; where no thrust survives (s* = never), 2, 3 and 4 x the hover "
        "share. Margin: the worst failed quad's `margin_fraction` = (thrust - s*) / thrust. "
        "Tension margin: the smallest over the failed quads of `FailureVerdict.tension_margin`, "
        "the largest minimum working-link tension of a static hover at that thrust (how far "
        "the best hover keeps every cable from going slack); 0 = `degenerate`.",
        "",
        "**survived** = the task's success: no termination, and over the last 2 s the "
        "payload within 0.3 m of the target and within 10° of level (`settle_tol`, "
        "`settle_tilt_deg`: the level static hover the LP certifies was reached). **no "
        "term** = the weaker rate of episodes with no termination at all. **max tilt** = the "
        "largest payload tilt in the last 2 s of the episodes that held the position (no "
        "termination, within 0.3 m), tilt aside: the feasible cells hover within a few "
        "degrees of level, where the episodes that hold an infeasible dead weight do so far "
        "off level. `dead_weight` runs at the "
        "task's default `dead_link_damping = 15` 1/s (joint friction at the dead link; see "
        "`slung_env/tasks/engine_out.py`); the undamped case is below.",
        "",
        f"**Acceptance.** Cells the LP calls feasible with >= 10% thrust margin (and not "
        f"degenerate): {ok_s} of {len(surv)} survive >= 95%. Cells the LP calls infeasible: "
        f"{ok_f} of {len(fail)} survive in no episode. Every other cell (degenerate, or a "
        "margin under 10%) is explained below.",
        "",
        table(rows),
        "",
        *([] if TIMING else [
            "The same map with the controller at 100 Hz (2 substeps of the same 5 ms; "
            "`--control-hz 100 --out experiments/results/engine_out_map_100hz`): "
            "[../engine_out_map_100hz/engine_out.md](../engine_out_map_100hz/engine_out.md).", ""]),
        "## The cells that need a word",
        "",
    ]
    for r in rows:
        e = explain(r, lon)
        if e:
            lines += [f"- {e}"]
    lines += [
        "",
        "## The undamped dead weight (`dead_link_damping = 0`): a transient kills the statics",
        "",
        "With rigid links and no joint friction, a dead quad sitting on top of its link is an "
        "inverted pendulum released from its unstable equilibrium: it falls, swings down "
        "(through the payload's box where its arc crosses it: `quad_payload_contact` ends "
        "the episode there) and, with no dissipation, loops round its attachment point for "
        "ever, pulling up to about 5 m_k g at the bottom of each loop and sweeping through "
        "the formation. The LP's static picture (the quad "
        "hanging still below its attachment point) is never reached:",
        "",
        "| n | thrust | survived | terminations |",
        "|---|---|---|---|",
    ]
    for n, f, t, sr, term in und:
        lines.append(f"| {n} | {t:.2f} N ({f:.1f} s*) | {100 * sr:.0f}% | "
                     + ", ".join(f"{k} {v}" for k, v in term.items()) + " |")
    lines += [
        "",
        "These cells are statically feasible with a 23% and a 50% margin and are all lost "
        "(survivors' links go slack, or quads collide with the looping one's neighbours): the "
        "transient, not the static load, decides. A real failed quad on a cable would drop "
        "and hang, which the damped default is meant to model; the next table shows it does "
        "not do so fast enough.",
        "",
        "## Longer episodes: the damped dead weight falls later, and then the hover is lost",
        "",
        "The map's 6 s episode leaves 3.5-5 s after the failure. In that time the damped dead "
        "quad (`dead_link_damping = 15` 1/s) has not finished falling from the top of its "
        "link, which the rigid link holds up in compression while the survivors carry the "
        "rest. The same dead_weight cells in longer episodes (same seeds and failure window):",
        "",
        "| n | level | thrust (N) | " + " | ".join(f"survived, {s:.0f} s" for s in
                                                   LONGER_SECONDS) + " |",
        "|---|---|---|" + "---|" * len(LONGER_SECONDS),
    ]
    by_cell = {}
    for n, level, thrust, secs, sr, term in lon:
        by_cell.setdefault((n, level, thrust), {})[secs] = (sr, term)
    for (n, level, thrust), per in by_cell.items():
        cells = [f"{100 * per[s][0]:.0f}% (" + ", ".join(f"{k} {v}" for k, v in
                                                          per[s][1].items()) + ")"
                 for s in LONGER_SECONDS]
        lines.append(f"| {n} | {level} | {thrust:.2f} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "**What this means for the map.** The dead_weight rows above measure the first "
        "seconds after the failure, not the static hover the LP certifies: once the dead "
        "quad falls (here 5-10 s after the failure), the fall ends most episodes of the "
        "cells the LP calls feasible too. In a traced n = 6 episode at 1.3 s* the payload "
        "tilted with the leaning quad (20° off level by 35° of lean, with the survivor "
        "opposite the dead quad at the allocation's minimum lift) until that survivor's link "
        "went slack; other episodes end by `payload_tilt` or, after the swing, "
        "`quad_collision`. Stiffer payload-attitude gains (kR0 8 and 16 instead of 4) lost "
        "the same cells at 14 s. The `release` rows do not have this transient. A dead weight "
        "that ends hanging still (a cable, or a controller that lowers it deliberately) is "
        "what the LP's verdict needs; neither is modelled yet.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
