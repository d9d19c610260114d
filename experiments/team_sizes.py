"""One policy for any team size: success against n for a policy trained over several sizes.

For each n in ``--sizes`` (default 3..8), ``train.py eval DIR --set n=K`` on the evaluation
protocol (``--episodes`` seeded episodes from seed 10000; the policy, the geometric
controller and the constant-thrust baseline on the same episodes), beside every shipped
n-specific hover policy of that size (``agents/pretrained/*``: its own recorded
``eval.json``, which is the same protocol). The sizes the policy trained on come from its
``config.json`` (``team_sizes``). With ``--engine-out``, also the same policy on
``engine_out`` with ``release`` at each size of ``--engine-out-sizes``, where losing a
quad is a change of team size.

    PYTHONPATH=. python experiments/team_sizes.py agents/pretrained/shared_any_n

writes ``experiments/results/team_sizes/`` (one eval file per cell and ``summary.json``)
and the plot ``docs/team_sizes.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

from machine import machine_info, write_record  # noqa: E402  (benchmarks/machine.py)

PRETRAINED = os.path.join(ROOT, "agents", "pretrained")


def n_specific(n: int, directory: str) -> dict:
    """``{name: success rate}`` of the shipped hover policies trained for exactly n quads
    (their recorded protocol evaluation), other than ``directory``."""
    out = {}
    for d in sorted(os.listdir(PRETRAINED)):
        path = os.path.join(PRETRAINED, d)
        if os.path.realpath(path) == os.path.realpath(directory):
            continue
        try:
            with open(os.path.join(path, "config.json")) as fh:
                meta = json.load(fh)
            with open(os.path.join(path, "eval.json")) as fh:
                ev = json.load(fh)
        except OSError:
            continue
        env = meta["env"]
        if (env["task"] == "hover" and env["system"]["n"] == n and "team_sizes" not in meta
                and env["realism"]["preset"] == "none" and env["options"].get("neighbors") is None
                and env["system"]["link_model"] == "rigid"):
            key = next(k for k in ev if k.startswith("ppo_"))
            out[d] = ev[key]["success_rate"]
    return out


def early_collisions(policy, config, episodes: int, seed: int = 10000,
                     within_s: float = 0.32) -> list:
    """The protocol seeds whose episode under ``policy`` ends in ``quad_collision`` within
    ``within_s`` seconds of the start (8 control steps at 25 Hz)."""
    import numpy as np

    from slung_env.tasks import make_task

    task = make_task(config, episodes)
    task.reset(seeds=list(range(seed, seed + episodes)))
    policy.reset(task)
    ended = np.zeros(episodes, bool)
    hit = np.zeros(episodes, bool)
    coll = task.REASONS.index("quad_collision")
    for _ in range(int(round(within_s * config.control_hz))):
        term, _trunc = task.step(policy.act_task(task))
        new = term & ~ended
        hit |= new & (task.code == coll)
        ended |= term
    return [seed + int(b) for b in np.flatnonzero(hit)]


def _eval(directory, sets, path, episodes, task=None) -> dict:
    from agents.training.evaluate import run_eval

    if run_eval(directory, episodes, json_path=path, sets=sets, task=task) != 0:
        raise SystemExit(f"train.py eval {directory} --set {' '.join(sets)} was refused")
    with open(path) as fh:
        return json.load(fh)


def plot(summary: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["hover"]
    ns = [r["n"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    for n in summary["trained_on"]:
        ax.axvspan(n - 0.3, n + 0.3, color="0.9", lw=0)
    ax.plot(ns, [100 * r["policy"] for r in rows], "o-", color="C0",
            label=f"{summary['policy']} (one policy; grey: sizes it trained on)")
    ax.plot(ns, [100 * r["geometric"] for r in rows], "s--", color="C1", label="geometric controller")
    first = True
    for r in rows:
        for name, v in r["n_specific"].items():
            ax.plot([r["n"]], [100 * v], "^", color="C2", ms=8,
                    label="n-specific policies" if first else None)
            first = False
    if summary.get("engine_out"):
        eo = summary["engine_out"]
        ax.plot([r["n"] for r in eo], [100 * r["policy"] for r in eo], "d:", color="C3",
                label="same policy, engine_out release")
    ax.axhline(90, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("team size n")
    ax.set_ylabel("success (%)")
    ax.set_xticks(ns)
    ax.set_ylim(-3, 103)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8)
    ax.set_title(f"hover, {summary['episodes']} protocol episodes per point", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("directory")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(range(3, 9)))
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--engine-out", action="store_true",
                    help="also engine_out with release (20 N quads) at --engine-out-sizes")
    ap.add_argument("--engine-out-sizes", type=int, nargs="+", default=[4, 5, 6])
    ap.add_argument("--out", default=os.path.join(HERE, "results", "team_sizes"))
    ap.add_argument("--plot", default=os.path.join(ROOT, "docs", "team_sizes.png"))
    ap.add_argument("--plot-only", action="store_true",
                    help="redraw the plot from the record's summary.json, evaluating nothing")
    args = ap.parse_args(argv)
    if args.plot_only:
        with open(os.path.join(args.out, "summary.json")) as fh:
            plot(json.load(fh), args.plot)
        print(f"wrote {args.plot}")
        return 0
    if args.episodes < 1 or any(k < 1 for k in args.sizes + args.engine_out_sizes):
        ap.error("--episodes and every size must be >= 1")
    with open(os.path.join(args.directory, "config.json")) as fh:
        meta = json.load(fh)
    t0 = time.time()
    rows = []
    for n in args.sizes:
        res = _eval(args.directory, [f"n={n}"], os.path.join(args.out, f"hover_n{n}.json"),
                    args.episodes)
        key = next(k for k in res if k.startswith("ppo_"))
        rows.append({"n": n, "policy": res[key]["success_rate"],
                     "geometric": res["geometric"]["success_rate"],
                     "constant_thrust": res["constant_thrust"]["success_rate"],
                     "policy_terminations": res[key]["terminations"],
                     "n_specific": n_specific(n, args.directory)})
        print(rows[-1], flush=True)
    # the largest size: the starts that collide at once, under the policy and the controller
    from agents import GeometricController
    from agents.ppo import PPOPolicy
    from slung_env import EnvConfig

    big = EnvConfig.from_dict(meta["env"]).replace(n=max(args.sizes))
    early = {"n": big.n, "within_s": 0.32,
             "policy": early_collisions(PPOPolicy.load(args.directory), big, args.episodes),
             "geometric": early_collisions(GeometricController(big), big, args.episodes)}
    early["both"] = sorted(set(early["policy"]) & set(early["geometric"]))
    print("early collisions", early, flush=True)
    engine = []
    if args.engine_out:
        for n in args.engine_out_sizes:
            sets = [f"n={n}", "failure_mode=release", "max_thrust=20.0"]
            res = _eval(args.directory, sets, os.path.join(args.out, f"engine_out_release_n{n}.json"),
                        args.episodes, task="engine_out")
            key = next(k for k in res if k.startswith("ppo_"))
            engine.append({"n": n, "policy": res[key]["success_rate"],
                           "geometric": res["geometric"]["success_rate"],
                           "policy_terminations": res[key]["terminations"]})
            print(engine[-1], flush=True)
    summary = {"policy": os.path.basename(os.path.normpath(args.directory)),
               "trained_on": meta.get("team_sizes", [meta["env"]["system"]["n"]]),
               "episodes": args.episodes, "seed": 10000, "hover": rows,
               "early_collisions": early, "engine_out": engine,
               "engine_out_settings": {"failure_mode": "release", "max_thrust": 20.0},
               "seconds": round(time.time() - t0, 1), "machine": machine_info()}
    write_record(os.path.join(args.out, "summary.json"), json.dumps(summary, indent=2))
    plot(summary, args.plot)
    print(f"wrote {args.out}/summary.json and {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
