"""Evaluation of a run: PPO against the registered baselines (``agents.registry``), the
learning-curve plot and the episode GIF."""

from __future__ import annotations

import importlib
import os
import sys
import time
import warnings

import numpy as np

from slung_env.config import EnvConfig
from slung_env.evaluation import EVAL_SEED, evaluate, format_table
from slung_env.tasks import make_task

from .config_io import write_json

#: Seeds of the periodic (validation) evaluation during training: disjoint from the test
#: seeds EVAL_SEED, EVAL_SEED + 1, ... of the final evaluation, so picking the best
#: checkpoint does not peek at the test episodes.
VALIDATION_SEED = EVAL_SEED + 500_000


def _baselines(config: EnvConfig) -> dict:
    """``{name: policy}`` of every registered baseline; one that fails to build is skipped
    with a warning."""
    from agents.registry import baseline_names, make_baseline

    found = {}
    for name in baseline_names():
        try:
            found[name] = make_baseline(name, config)
        except Exception as exc:
            warnings.warn(f"baseline {name} could not be built, skipped: {exc}")
    return found


def evaluate_all(ppo_policy, config: EnvConfig, episodes: int, seed: int,
                 baselines: bool = True, verbose: bool = True) -> dict:
    """``{name: evaluate(...)}`` for the PPO policy and every registered baseline."""
    results = {}
    policies = {ppo_policy.name: ppo_policy} if ppo_policy is not None else {}
    if baselines:
        policies.update(_baselines(config))
    for name, pol in policies.items():
        t0 = time.perf_counter()
        try:
            results[name] = evaluate(pol, config, episodes=episodes, seed=seed)
        except Exception as exc:
            if pol is ppo_policy:
                raise
            warnings.warn(f"evaluation of {name} failed, skipped: {exc}")
            continue
        results[name]["eval_seconds"] = round(time.perf_counter() - t0, 2)
    if verbose:
        print(f"\n{episodes} evaluation episodes, seeds {seed}..{seed + episodes - 1}")
        print(format_table(results))
    return results


class EvalError(ValueError):
    """``train.py eval`` is refused (the message names the file or flag); nothing ran."""


def eval_config(directory: str, task: str | None = None,
                preset: str | None = None) -> tuple[dict, EnvConfig]:
    """(config.json record, the EnvConfig to evaluate on) of a run directory: its own
    task and realism, or ``task`` / ``preset``. ``EvalError`` naming what is missing or
    malformed (``agents.ppo.read_policy_meta``: model.zip, vecnormalize.pkl, config.json
    and its ``mode``; here also its ``env`` record) or the flag that does not apply."""
    from agents.ppo import PolicyDirError, read_policy_meta

    try:
        meta = read_policy_meta(directory)
    except PolicyDirError as exc:
        raise EvalError(str(exc)) from None
    cfg_path = os.path.join(directory, "config.json")
    try:
        config = EnvConfig.from_dict(meta["env"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise EvalError(f"{cfg_path}: no valid 'env' record (EnvConfig.to_dict()): "
                        f"{type(exc).__name__}: {exc}") from None
    for flag, key, value in (("--task", "task", task), ("--preset", "preset", preset)):
        current = config.task if key == "task" else config.realism.preset
        if value is None or value == current:
            continue
        try:
            config = config.replace(**{key: value}).check()
        except (ValueError, KeyError, TypeError) as exc:
            raise EvalError(f"{flag} {value}: {exc}") from None
    return meta, config


def _check_json(path: str) -> None:
    """``EvalError`` unless ``--json`` may be written (``flags.json_path``)."""
    import argparse

    from .flags import json_path

    try:
        json_path(path)
    except argparse.ArgumentTypeError as exc:
        raise EvalError(f"--json: {exc}") from None


def _load_checked(directory: str, config: EnvConfig):
    """The directory's ``PPOPolicy``, refused (``EvalError``) unless its observation and
    action sizes are those of ``config``'s task."""
    from agents.ppo import PolicyDirError, PPOPolicy

    try:
        policy = PPOPolicy.load(directory)
        policy.check_task(make_task(config, 1))
    except (PolicyDirError, ValueError) as exc:
        raise EvalError(str(exc)) from None
    return policy


def run_eval(directory: str, episodes: int = 100, seed: int = EVAL_SEED, json_path=None,
             gif: bool = False, baselines: bool = True, task: str | None = None,
             preset: str | None = None) -> int:
    """Evaluate the run directory ``directory`` (on its own task, or on ``task``; with its own
    realism, or under the realism ``preset``, e.g. a policy trained without it); write the
    results (default ``directory/eval.json``) and optionally ``episode.gif``. Returns an
    exit status: 2, with the reason, where ``eval_config``, the policy's sizes or the
    ``json_path`` refuse (checked before any episode runs)."""
    try:
        if json_path is not None:
            _check_json(json_path)
        meta, config = eval_config(directory, task, preset)
        policy = _load_checked(directory, config)
    except EvalError as exc:
        print(f"train.py eval: error: {exc}", file=sys.stderr)
        return 2
    own_preset = EnvConfig.from_dict(meta["env"]).realism.preset
    results = evaluate_all(policy, config, episodes, seed, baselines=baselines)
    # the run's recorded eval.json holds the protocol's own evaluation only; any other gets
    # a file of its own (never silently replacing the published numbers)
    protocol = (episodes == 100 and seed == EVAL_SEED and preset in (None, own_preset)
                and task in (None, meta["env"].get("task", "hover")))
    tag = config.task if preset in (None, own_preset) else f"{config.task}_{preset}"
    default = "eval.json" if protocol else f"eval_{tag}_seed{seed}_episodes{episodes}.json"
    path = json_path or os.path.join(directory, default)
    write_json(path, results)
    print(f"wrote {path}")
    if gif:
        p = record_gif(policy, config, os.path.join(directory, "episode.gif"), seed=seed)
        if p:
            print(f"wrote {p}")
    return 0


def plot_learning_curve(out: str, history: dict, path: str) -> str | None:
    """Validation success and returns (and the training episodes' returns from
    ``out/progress.csv``) against timesteps, saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    ev = history.get("evals", [])
    if ev:
        ts = [e["timesteps"] for e in ev]
        axes[0].plot(ts, [100 * e["success_rate"] for e in ev], "o-")
    axes[0].set(xlabel="timesteps", ylabel="validation success (%)", ylim=(-3, 103),
                title=f"success ({history.get('eval_episodes', '?')} validation episodes)")
    csv = os.path.join(out, "progress.csv")
    if os.path.exists(csv):
        import csv as csvmod

        with open(csv) as fh:
            rows = list(csvmod.DictReader(fh))
        pts = [(float(r["time/total_timesteps"]), float(r["rollout/ep_rew_mean"])) for r in rows
               if r.get("rollout/ep_rew_mean") not in (None, "") and r.get("time/total_timesteps")]
        if pts:
            axes[1].plot(*zip(*pts), label="training episodes (shaped reward)")
    if ev:
        axes[1].plot(ts, [e["mean_return"] for e in ev], "o-", label="validation (env reward)")
    axes[1].set(xlabel="timesteps", ylabel="episode return", title="return (max = episode steps)")
    axes[1].legend(loc="lower right")
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def record_gif(policy, config: EnvConfig, path: str, seed: int = EVAL_SEED, size: int = 200,
               fps: float = 10.0) -> str | None:
    """A GIF of one evaluation episode (``slung_env.rendering``); None if no renderer."""
    try:
        rendering = importlib.import_module("slung_env.rendering")
    except Exception as exc:
        warnings.warn(f"slung_env.rendering not importable, no GIF: {exc}")
        return None
    task = make_task(config, 1)
    if hasattr(rendering, "record_episode"):
        rendering.record_episode(task, policy, path, seed=seed, width=size, height=size, fps=fps)
        return path
    import imageio.v3 as iio

    task.reset(seeds=[seed])
    policy.reset(task)
    skip = max(1, int(round(config.control_hz / fps)))
    frames = [rendering.render_frame(config, task.state(0), size, size)]
    for t in range(config.max_steps):
        term, _ = task.step(policy.act_task(task))
        if (t + 1) % skip == 0 or term[0]:
            frames.append(rendering.render_frame(config, task.state(0), size, size))
        if term[0]:
            break
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 * skip / config.control_hz,
                loop=0)
    return path
