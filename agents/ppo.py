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
        # VecNormalize pickles without its venv; unpickling needs no env.
        with open(path, "rb") as fh:
            vn = pickle.load(fh)
        return cls.from_vecnormalize(vn)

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

    data, params, _ = load_from_zip_file(path, device=device, print_system_info=False)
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
    optimizer state and the rollout-time buffers are dropped (about 3x smaller)."""
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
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
    return dst


class PPOPolicy(Policy):
    """A PPO actor acting on a task (see the module docstring).

    ``policy``: an SB3 ``ActorCriticPolicy`` (``model.policy`` during training, or
    ``load_sb3_policy``); ``normalizer``: the frozen observation normalisation."""

    def __init__(self, policy, normalizer: ObsNormalizer | None, mode: str = "shared",
                 name: str | None = None):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.policy = policy
        self.normalizer = normalizer
        self.mode = mode
        self.name = name or f"ppo_{mode}"

    @classmethod
    def load(cls, directory: str, model_file: str = "model.zip",
             stats_file: str = "vecnormalize.pkl", device: str = "cpu") -> "PPOPolicy":
        with open(os.path.join(directory, "config.json")) as fh:
            meta = json.load(fh)
        mode = meta.get("mode", "shared")
        policy = load_sb3_policy(os.path.join(directory, model_file), device=device)
        stats = os.path.join(directory, stats_file)
        norm = ObsNormalizer.load(stats) if os.path.exists(stats) else None
        return cls(policy, norm, mode)

    def _observations(self, task) -> np.ndarray:
        if self.mode == "shared":
            return task.obs.reshape(task.B * task.n, -1)
        if self.mode == "mappo":        # [obs_i | state]; the actor reads only obs_i
            from slung_env.envs.vector import mappo_observations

            return mappo_observations(task)
        return task.global_state

    def act_task(self, task) -> np.ndarray:
        obs = self._observations(task)
        if self.normalizer is not None:
            obs = self.normalizer(obs)
        actions, _ = self.policy.predict(obs, deterministic=True)
        return np.asarray(actions, dtype=np.float64).reshape(task.B, task.n, 4)


__all__ = ["ObsNormalizer", "PPOPolicy", "load_sb3_policy", "slim_model_zip"]
