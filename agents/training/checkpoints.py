"""Crash-safe checkpoints of a training run: save atomically, verify, resume exactly.

A checkpoint is a directory ``checkpoints/step_<timesteps>/`` holding

* ``model.zip`` (SB3 ``PPO.save``: the policy AND its optimizer state, the timestep count),
* ``vecnormalize.pkl`` (the observation / return normalisation statistics),
* ``rng.pkl`` (the numpy, torch and Python generators, and every env system's stream),
* ``manifest.json`` (the timesteps and a SHA-256 per file), written last.

It is written into a temporary directory and renamed into place in one step, so a run
killed at any moment (SIGKILL included) leaves either a complete checkpoint or none; at
most one checkpoint interval of training is lost. On ``--resume`` the newest checkpoint
whose manifest and hashes check out is used; a corrupt or partial one is reported (by
name and reason) and the one before it is taken. SIGINT saves a checkpoint before the run
stops. The newest ``KEEP`` checkpoints are kept.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import random
import re
import shutil

import numpy as np

#: Checkpoints kept (older ones are deleted after a successful save).
KEEP = 3
FILES = ("model.zip", "vecnormalize.pkl", "rng.pkl")
_NAME = re.compile(r"^step_(\d+)$")


class CheckpointError(Exception):
    """A checkpoint is missing, partial or corrupt."""


def checkpoint_dir(out: str) -> str:
    return os.path.join(out, "checkpoints")


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _rng_state(env) -> dict:
    import torch

    return {"numpy": np.random.get_state(), "python": random.getstate(),
            "torch": torch.get_rng_state(),
            "env": [g.bit_generator.state for g in env.task.rngs] if env is not None else None}


def _set_rng_state(state: dict, env) -> None:
    import torch

    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    torch.set_rng_state(state["torch"])
    if env is not None and state.get("env") is not None:
        if len(state["env"]) != len(env.task.rngs):
            raise CheckpointError(f"the checkpoint has {len(state['env'])} env systems, the run "
                                  f"{len(env.task.rngs)}")
        for g, s in zip(env.task.rngs, state["env"]):
            g.bit_generator.state = s


def save(out: str, model, env=None) -> str:
    """Write a checkpoint of ``model`` (with its VecNormalize env) at its current timestep
    count, atomically; ``env`` is the slung_env vector env whose streams are saved. Returns
    the checkpoint directory."""
    steps = int(model.num_timesteps)
    root = checkpoint_dir(out)
    os.makedirs(root, exist_ok=True)
    final = os.path.join(root, f"step_{steps:012d}")
    tmp = os.path.join(root, f".tmp_step_{steps:012d}_{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    model.save(os.path.join(tmp, "model.zip"))
    vn = model.get_vec_normalize_env()
    if vn is None:
        raise CheckpointError("the model has no VecNormalize env to checkpoint")
    vn.save(os.path.join(tmp, "vecnormalize.pkl"))
    with open(os.path.join(tmp, "rng.pkl"), "wb") as fh:
        pickle.dump(_rng_state(env), fh)
    manifest = {"version": 1, "timesteps": steps,
                "files": {f: _sha256(os.path.join(tmp, f)) for f in FILES}}
    with open(os.path.join(tmp, "manifest.json"), "w") as fh:
        json.dump(manifest, fh, indent=1)
        fh.flush()
        os.fsync(fh.fileno())
    if os.path.exists(final):
        shutil.rmtree(final)
    os.replace(tmp, final)
    for old in checkpoints(out)[KEEP:]:
        shutil.rmtree(old[1], ignore_errors=True)
    return final


def checkpoints(out: str) -> list:
    """``[(timesteps, directory)]`` of every checkpoint directory, newest first (not
    verified)."""
    root = checkpoint_dir(out)
    if not os.path.isdir(root):
        return []
    found = []
    for name in os.listdir(root):
        m = _NAME.match(name)
        if m:
            found.append((int(m.group(1)), os.path.join(root, name)))
    return sorted(found, reverse=True)


def verify(directory: str) -> dict:
    """The manifest of checkpoint ``directory``; ``CheckpointError`` saying what is wrong if
    it is partial or corrupt."""
    path = os.path.join(directory, "manifest.json")
    try:
        with open(path) as fh:
            manifest = json.load(fh)
    except FileNotFoundError:
        raise CheckpointError(f"{directory}: no manifest.json (a partial checkpoint)") from None
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{directory}: unreadable manifest.json ({exc})") from None
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict) or set(files) != set(FILES):
        raise CheckpointError(f"{directory}: manifest.json does not list {list(FILES)}")
    for name, digest in files.items():
        p = os.path.join(directory, name)
        if not os.path.exists(p):
            raise CheckpointError(f"{directory}: {name} is missing")
        if _sha256(p) != digest:
            raise CheckpointError(f"{directory}: {name} does not match its SHA-256 in the "
                                  "manifest (corrupt or truncated)")
    return manifest


def latest_valid(out: str, report=print):
    """``(directory, manifest)`` of the newest checkpoint that verifies, or None. Each newer
    one that does not is reported through ``report`` with its reason."""
    for _, d in checkpoints(out):
        try:
            return d, verify(d)
        except CheckpointError as exc:
            report(f"checkpoint refused: {exc}; trying the one before it")
    return None


def load(directory: str, venv, device: str = "cpu", tensorboard_log=None, env=None):
    """Resume from a verified checkpoint: ``(model, vecnormalize_env)`` with the optimizer,
    the normalisation statistics, the timestep count and every generator restored.
    ``venv`` is the (unnormalised) training env stack, ``env`` the slung_env vector env."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    verify(directory)
    vn = VecNormalize.load(os.path.join(directory, "vecnormalize.pkl"), venv)
    vn.training = True
    model = PPO.load(os.path.join(directory, "model.zip"), env=vn, device=device,
                     tensorboard_log=tensorboard_log)
    with open(os.path.join(directory, "rng.pkl"), "rb") as fh:
        _set_rng_state(pickle.load(fh), env)
    return model, vn
