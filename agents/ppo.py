"""A trained Stable-Baselines3 PPO policy as an ``agents.Policy`` (for evaluation).

``PPOPolicy.load(dir)`` reads what ``train.py`` writes into a run directory:

* ``model.zip``        the SB3 PPO model (only its policy network is read: a slim zip
  without the optimizer, ``slim_model_zip``, loads too);
* ``vecnormalize.pkl`` the ``VecNormalize`` statistics: observations are normalised with
  the saved running mean / variance and clip, frozen (no updates);
* ``config.json``      ``{"env": EnvConfig.to_dict(), "mode": "shared" | "central", ...}``.

Actions are deterministic (the Gaussian's mean), clipped to the action box. In ``shared``
mode (parameter sharing) one network acts for every quad on its own observation
``task.obs`` reshaped to (B n, obs_dim); in ``central`` mode it acts on
``task.global_state`` (B, state_dim) and outputs all quads' actions (B, 4 n); in ``mappo``
mode (``agents.mappo``) it acts on ``[obs_i | state]`` rows and its actor reads ``obs_i`` only.
"""

from __future__ import annotations

import json
import os
import pickle

import numpy as np

from .base import Policy

MODES = ("shared", "central", "mappo")


class PolicyDirError(ValueError):
    """A policy directory lacks a file its policy needs, or holds a malformed one (the
    message names the file)."""


def read_policy_meta(directory: str, model_file: str = "model.zip",
                     stats_file: str | None = "vecnormalize.pkl") -> dict:
    """The ``config.json`` record of a run or exported policy ``directory``, once it is
    known to hold ``model_file``, ``stats_file`` (None: not needed) and a ``config.json``
    object whose ``mode`` is one of ``MODES``; else ``PolicyDirError`` naming the file."""
    if not os.path.isdir(directory):
        raise PolicyDirError(f"{directory}: no such directory")
    needed = [f for f in (model_file, stats_file, "config.json") if f is not None]
    for name in needed:
        if not os.path.isfile(os.path.join(directory, name)):
            raise PolicyDirError(f"{directory}: no {name} (its policy needs "
                                 f"{', '.join(needed)})")
    path = os.path.join(directory, "config.json")
    try:
        with open(path) as fh:
            meta = json.load(fh)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise PolicyDirError(f"{path}: not a readable JSON file ({exc})") from None
    if not isinstance(meta, dict):
        raise PolicyDirError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    if meta.get("mode") not in MODES:
        got = f"got {meta['mode']!r}" if "mode" in meta else "it has none"
        raise PolicyDirError(f"{path}: 'mode' must be one of {MODES}, {got}")
    return meta


class ObsNormalizer:
    """Frozen ``VecNormalize`` observation normalisation: clip((x - mean) / sqrt(var + eps))."""

    def __init__(self, mean, var, epsilon: float = 1e-8, clip: float = 10.0, enabled: bool = True):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.std = np.sqrt(np.asarray(var, dtype=np.float64) + epsilon)
        self.clip = float(clip)
        self.enabled = bool(enabled)

    @classmethod
    def from_vecnormalize(cls, vn) -> "ObsNormalizer":
        """From a ``VecNormalize`` (live or unpickled); a snapshot, later updates not seen."""
        return cls(vn.obs_rms.mean.copy(), vn.obs_rms.var.copy(), vn.epsilon, vn.clip_obs,
                   vn.norm_obs)

    @classmethod
    def load(cls, path: str) -> "ObsNormalizer":
        """From a ``vecnormalize.pkl``; ``PolicyDirError`` naming it where it is none."""
        # VecNormalize pickles without its venv; unpickling needs no env.
        try:
            with open(path, "rb") as fh:
                return cls.from_vecnormalize(pickle.load(fh))
        except Exception as exc:        # unpickling raises almost anything on a bad file
            raise PolicyDirError(f"{path}: not VecNormalize statistics "
                                 f"({type(exc).__name__}: {exc})") from None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if not self.enabled:
            return np.asarray(obs, dtype=np.float32)
        z = (np.asarray(obs, dtype=np.float64) - self.mean) / self.std
        return np.clip(z, -self.clip, self.clip).astype(np.float32)


def load_sb3_policy(path: str, device: str = "cpu"):
    """The actor-critic network of an SB3 model zip, without its optimizer or buffers.

    Works on a full ``model.save`` zip and on a slim one (``slim_model_zip``) that keeps
    only ``data`` and ``policy.pth``, so shipped policies stay small."""
    from stable_baselines3.common.save_util import load_from_zip_file

    if not os.path.isfile(path):        # SB3 would look for PATH.zip and name that
        raise PolicyDirError(f"{path}: no such file")
    try:
        data, params, _ = load_from_zip_file(path, device=device, print_system_info=False)
    except Exception as exc:            # a truncated or foreign zip fails in many ways
        raise PolicyDirError(f"{path}: not an SB3 model zip ({type(exc).__name__}: "
                             f"{exc})") from None
    if data is None or "policy" not in params:
        raise ValueError(f"{path}: not an SB3 model zip (no data / policy parameters)")
    policy = data["policy_class"](data["observation_space"], data["action_space"],
                                  lambda _: 0.0, **data.get("policy_kwargs", {}))
    policy.load_state_dict(params["policy"])
    policy.to(device)
    policy.set_training_mode(False)
    return policy


#: ``data`` entries of an SB3 zip that only matter to continue training.
_TRAINING_ONLY = ("_last_obs", "_last_original_obs", "_last_episode_starts", "ep_info_buffer",
                  "ep_success_buffer", "rollout_buffer")


def slim_model_zip(src: str, dst: str) -> str:
    """Copy an SB3 model zip keeping what evaluation needs (``load_sb3_policy``): the
    optimizer state and the rollout-time buffers are dropped (about 3x smaller). ``dst``
    is written atomically (a temporary file beside it, then renamed); ``dst`` naming
    ``src`` itself is refused (``ValueError``), as writing it would destroy the model."""
    from .training.files import atomic_write

    if os.path.exists(dst) and os.path.samefile(src, dst):
        raise ValueError(f"{dst}: the slim copy of {src} cannot replace the model itself")
    atomic_write(dst, lambda fh: _write_slim(src, fh))
    return dst


def _write_slim(src: str, out) -> None:
    """The slim zip of ``slim_model_zip`` written to the binary file ``out``."""
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in zin.namelist():
            if name == "policy.optimizer.pth":
                continue
            blob = zin.read(name)
            if name == "data":
                d = json.loads(blob)
                for k in _TRAINING_ONLY:
                    d.pop(k, None)
                blob = json.dumps(d, indent=1).encode()
            zout.writestr(name, blob)


def mode_sizes(mode: str, task) -> tuple[int, int]:
    """(observation size, action size) of a policy of ``mode`` (``MODES``) acting on
    ``task``: its own observation and action (shared), ``[obs_i | state]`` and its own
    action (mappo), or the global state and all quads' actions (central)."""
    act = int(task.action_map.action_dim)
    if mode == "shared":
        return int(task.obs_dim), act
    if mode == "mappo":
        return int(task.obs_dim + task.state_dim), act
    if mode == "central":
        return int(task.state_dim), act * int(task.n)
    raise ValueError(f"mode must be one of {MODES}, got {mode!r}")


def size_mismatch(mode: str, sizes: tuple[int, int], task) -> str:
    """The words for a ``mode`` policy of (observation, action) ``sizes`` that does not fit
    ``task`` (whose sizes are ``mode_sizes(mode, task)``)."""
    theirs = mode_sizes(mode, task)
    return (f"the policy takes observations of size {sizes[0]} and gives actions of size "
            f"{sizes[1]}; task {getattr(task, 'name', '?')!r} (n = {task.n}) has "
            f"observations of size {theirs[0]} and actions of size {theirs[1]} in {mode} mode")


class PPOPolicy(Policy):
    """A PPO actor acting on a task (see the module docstring).

    ``policy``: an SB3 ``ActorCriticPolicy`` (``model.policy`` during training, or
    ``load_sb3_policy``); ``normalizer``: the frozen observation normalisation."""

    def __init__(self, policy, normalizer: ObsNormalizer | None, mode: str = "shared",
                 name: str | None = None, residual: dict | None = None):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.policy = policy
        self.normalizer = normalizer
        self.mode = mode
        self.name = name or f"ppo_{mode}"
        self._checked = None            # id of the last task whose sizes matched
        #: ``{"teacher": name, "scale": s}`` of a residual policy (``train.py
        #: --residual-scale``): the action is clip(teacher + s x network), else None
        self.residual = dict(residual) if residual else None
        self._teacher = None            # (task, teacher built for its config)

    @classmethod
    def load(cls, directory: str, model_file: str = "model.zip",
             stats_file: str | None = "vecnormalize.pkl", device: str = "cpu") -> "PPOPolicy":
        """The policy of a run or exported policy ``directory`` (``read_policy_meta``:
        ``PolicyDirError`` naming a missing or malformed file). ``stats_file=None`` loads
        it without observation normalisation (only right for a policy trained so)."""
        meta = read_policy_meta(directory, model_file, stats_file)
        policy = load_sb3_policy(os.path.join(directory, model_file), device=device)
        norm = None
        if stats_file is not None:
            stats = os.path.join(directory, stats_file)
            norm = ObsNormalizer.load(stats)
            size = int(policy.observation_space.shape[0])
            if norm.mean.shape != (size,):
                raise PolicyDirError(f"{stats}: statistics of {norm.mean.shape} observations, "
                                     f"the model in {model_file} takes {size}")
        return cls(policy, norm, meta["mode"], residual=meta.get("residual"))

    def sizes(self) -> tuple[int, int]:
        """(observation size, action size) of the network."""
        return (int(self.policy.observation_space.shape[0]),
                int(self.policy.action_space.shape[0]))

    def task_sizes(self, task) -> tuple[int, int]:
        """(observation size, action size) this policy's mode reads from / gives ``task``."""
        return mode_sizes(self.mode, task)

    def check_task(self, task) -> None:
        """``ValueError`` with both sizes unless the network fits ``task``'s observations
        and actions (another task, n or action mode gives other sizes)."""
        mine, theirs = self.sizes(), self.task_sizes(task)
        if mine != theirs:
            raise ValueError(f"{self.name}: {size_mismatch(self.mode, mine, task)} (another "
                             "task, n or action mode?)")
        self._checked = id(task)

    def _observations(self, task) -> np.ndarray:
        if self.mode == "shared":
            return task.obs.reshape(task.B * task.n, -1)
        if self.mode == "mappo":        # [obs_i | state]; the actor reads only obs_i
            from slung_env.envs.vector import mappo_observations

            return mappo_observations(task)
        return task.global_state

    def act_task(self, task) -> np.ndarray:
        if self._checked != id(task):
            self.check_task(task)
        obs = self._observations(task)
        if self.normalizer is not None:
            obs = self.normalizer(obs)
        actions, _ = self.policy.predict(obs, deterministic=True)
        actions = np.asarray(actions, dtype=np.float64)
        if self.residual is not None:
            actions = self._residual(task, actions)
        return actions.reshape(task.B, task.n, 4)

    def _residual(self, task, actions: np.ndarray) -> np.ndarray:
        """clip(teacher(task) + scale x actions) in the network's layout; the teacher is
        built for ``task``'s own config (once per task: it keeps per-system memory)."""
        from .training.teacher import make_teacher

        if self._teacher is None or self._teacher[0] is not task:
            self._teacher = (task, make_teacher(self.residual["teacher"], task.config))
        base = np.asarray(self._teacher[1].act_task(task), dtype=np.float64)
        low, high = self.policy.action_space.low, self.policy.action_space.high
        base = np.clip(base.reshape(actions.shape), low, high)
        return np.clip(base + float(self.residual["scale"]) * actions, low, high)


__all__ = ["ObsNormalizer", "PPOPolicy", "PolicyDirError", "load_sb3_policy", "mode_sizes",
           "read_policy_meta", "size_mismatch", "slim_model_zip"]
