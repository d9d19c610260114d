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


def eval_config(directory: str, task: str | None = None, preset: str | None = None,
                sets=None) -> tuple[dict, EnvConfig, dict]:
    """(config.json record, the EnvConfig to evaluate on, its changes) of a run directory:
    its own config, or that with another ``task`` / realism ``preset`` and the ``--set
    FIELD=VALUE`` items ``sets`` (parsed and validated as ``train.py --set`` is:
    ``config_io.parse_sets``, ``config_io.configured``). The changes are ``{"task": ...,
    "preset": ..., field: value}`` for those that differ from the run's own. ``EvalError``
    naming what is missing or malformed (``agents.ppo.read_policy_meta``: model.zip,
    vecnormalize.pkl, config.json and its ``mode``; here also its ``env`` record) or the
    flag that does not apply."""
    from agents.ppo import PolicyDirError, read_policy_meta

    from .config_io import configured, parse_sets
    from .gate import GateError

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
    changes = {}
    for flag, key, value in (("--task", "task", task), ("--preset", "preset", preset)):
        current = config.task if key == "task" else config.realism.preset
        if value is None or value == current:
            continue
        try:
            config = config.replace(**{key: value}).check()
        except (ValueError, KeyError, TypeError) as exc:
            raise EvalError(f"{flag} {value}: {exc}") from None
        changes[key] = value
    try:
        over = parse_sets(sets)
    except GateError as exc:
        raise EvalError(str(exc)) from None
    if over:
        try:
            config = configured(config.to_dict(), over)
        except GateError as exc:
            raise EvalError(f"--set: {exc}") from None
    changes.update(over)
    return meta, config, changes


def _set_text(field: str, value) -> str:
    """``FIELD=VALUE`` as given to ``--set`` (strings bare, other values as compact JSON)."""
    import json

    text = value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))
    return f"{field}={text}"


def _flag(field: str, value) -> str:
    """The flag that makes the change ``field: value`` (``eval_config``'s changes)."""
    return f"--{field} {value}" if field in ("task", "preset") else f"--set {_set_text(field, value)}"


def check_sizes(mode: str, saved: EnvConfig, config: EnvConfig, changes: dict) -> None:
    """``EvalError`` naming the changes (``eval_config``'s) that give a ``mode`` policy
    trained on ``saved`` another observation or action size under ``config``: both sizes
    are computed from the tasks the two configs build (``agents.ppo.mode_sizes``). Each
    change that alters the sizes on its own is named; where none does alone, all are."""
    from agents.ppo import mode_sizes, size_mismatch

    from .config_io import configured
    from .gate import GateError

    def sizes(cfg):
        return mode_sizes(mode, make_task(cfg, 1))

    before, task = sizes(saved), make_task(config, 1)
    if mode_sizes(mode, task) == before:
        return
    alone = []
    for k, v in changes.items():
        try:
            if sizes(configured(saved.to_dict(), {k: v})) != before:
                alone.append(k)
        except GateError:               # valid only together with another change
            pass
    named = ", ".join(_flag(k, changes[k]) for k in (alone or changes))
    raise EvalError(f"{named} would change the policy's observation or action size: "
                    f"{size_mismatch(mode, before, task)} (its run's config gives its "
                    "sizes; change fields that keep them, or train a policy for that config)")


def result_name(config: EnvConfig, changes: dict, seed: int, episodes: int) -> str:
    """The file name of an evaluation that is not the run's recorded ``eval.json``:
    ``eval_<task>[_<preset>][_<field>=<value>...]_seed<S>_episodes<N>.json``."""
    import re

    parts = [config.task] + ([changes["preset"]] if "preset" in changes else [])
    parts += [_set_text(k, v) for k, v in changes.items() if k not in ("task", "preset")]
    tag = re.sub(r"[^A-Za-z0-9._=+-]", "_", "_".join(parts))
    return f"eval_{tag}_seed{seed}_episodes{episodes}.json"


def _check_json(path: str) -> None:
    """``EvalError`` unless ``--json`` may be written (``flags.json_path``)."""
    import argparse

    from .flags import json_path

    try:
        json_path(path)
    except argparse.ArgumentTypeError as exc:
        raise EvalError(f"--json: {exc}") from None


def _check_not_record(path: str, directory: str) -> None:
    """``EvalError`` where ``--json`` ``path`` is the run ``directory``'s recorded
    ``eval.json`` (refused for an evaluation under a changed config)."""
    if os.path.realpath(path) == os.path.realpath(os.path.join(directory, "eval.json")):
        raise EvalError(f"--json {path}: that is the run's recorded eval.json, which holds "
                        "its own config's evaluation only; an evaluation with --set, --task "
                        "or --preset goes to a file of its own (leave --json out for "
                        "DIR/eval_<changes>_seed<S>_episodes<N>.json)")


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
             preset: str | None = None, sets=None) -> int:
    """Evaluate the run directory ``directory`` (on its own config, or with another
    ``task``, realism ``preset`` and ``--set FIELD=VALUE`` items ``sets``: ``eval_config``);
    write the results (default ``directory/eval.json``) and optionally ``episode.gif``.

    An evaluation under a changed config goes to its own file (``result_name`` beside the
    run's, or ``json_path``; never the run's ``eval.json``), with the GIF beside it, and
    records the config (``"config"``: the changes and ``EnvConfig.to_dict()``). Returns an
    exit status: 2, with the reason, where ``eval_config``, ``check_sizes`` (a change that
    alters the policy's observation or action size), the policy's files or ``json_path``
    refuse; all are checked before any episode runs."""
    try:
        if json_path is not None:
            _check_json(json_path)
        meta, config, changes = eval_config(directory, task, preset, sets)
        if changes:
            if json_path is not None:
                _check_not_record(json_path, directory)
            check_sizes(meta["mode"], EnvConfig.from_dict(meta["env"]), config, changes)
        policy = _load_checked(directory, config)
    except EvalError as exc:
        print(f"train.py eval: error: {exc}", file=sys.stderr)
        return 2
    results = evaluate_all(policy, config, episodes, seed, baselines=baselines)
    # the run's recorded eval.json holds the protocol's own evaluation only; any other gets
    # a file of its own (never silently replacing the published numbers)
    protocol = episodes == 100 and seed == EVAL_SEED and not changes
    default = "eval.json" if protocol else result_name(config, changes, seed, episodes)
    path = json_path or os.path.join(directory, default)
    if changes:
        results["config"] = {"changes": changes, "env": config.to_dict()}
    write_json(path, results)
    print(f"wrote {path}")
    if gif:
        gif_path = (os.path.splitext(path)[0] + ".gif" if changes
                    else os.path.join(directory, "episode.gif"))
        p = record_gif(policy, config, gif_path, seed=seed)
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
