"""Natively batched vector environments: B systems stepped in one call, no per-env loop.

* ``SlungVecEnv(num_envs, **config)``: the batched multi-agent env. ``reset`` returns
  ``(obs (B, n, obs_dim), info)``; ``step(actions (B, n, 4))`` returns
  ``(obs, reward (B,), terminated (B,), truncated (B,), info)``. A system that ends is reset
  on its own in the same call (Gymnasium's "same-step" autoreset): its returned ``obs`` row
  is the first of the new episode, and ``info["final_obs"]`` / ``info["final_info"]`` hold
  the end of the old one (masked by ``info["_final_obs"]``).
* ``SB3SharedVecEnv``: a Stable-Baselines3 ``VecEnv`` with parameter sharing: every
  (system b, quad i) pair is one SB3 sub-env ``k = b n + i`` (``num_envs = B n``) and one
  policy drives all quads from their own observations.
* ``SB3CentralVecEnv``: an SB3 ``VecEnv`` for the centralised task: one sub-env per system,
  observation = global state, action = all quads' actions concatenated (4 n).

All of them are adapters over ``slung_env.task.HoverTask``: the same config, reward,
termination, reset perturbations and observations as the PettingZoo env, not a copy.

They replace SuperSuit's ``pettingzoo_env_to_vec_env_v1`` route, which with current SB3
crashes when seeded and drops the ``TimeLimit.truncated`` flag. Here SB3 gets a correct
``terminal_observation`` per sub-env, ``TimeLimit.truncated`` on time-limit ends only, and
per-sub-env seeding through ``seed()`` and ``reset()``.

Seeding: ``SlungVecEnv.reset(seed=s)`` seeds system b with ``s + b`` (a list gives one seed
per system), the same stream ``parallel_env().reset(seed=s + b)`` uses. In the SB3 shared
env, system b takes the seed of its first sub-env ``b n``.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .config import EnvConfig
from .task import REASONS, HoverTask, obs_dim, state_dim


def action_box(config: EnvConfig) -> spaces.Box:
    """One quad's action space: normalized Box(-1, 1, (4,)) or the physical limits."""
    if config.action_mode == "physical":
        m = config.moment_limits
        return spaces.Box(np.array([0.0, *-m], dtype=np.float32),
                          np.array([config.thrust_limit, *m], dtype=np.float32), dtype=np.float32)
    return spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)


def observation_box(config: EnvConfig) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, (obs_dim(config.n),), dtype=np.float32)


def state_box(config: EnvConfig) -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, (state_dim(config.n),), dtype=np.float32)


def _seeds_for(seed, B: int) -> list:
    if seed is None:
        return [None] * B
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + b for b in range(B)]
    seeds = list(seed)
    if len(seeds) != B:
        raise ValueError(f"seed must be an int, None or a list of {B} seeds, got {len(seeds)}")
    return seeds


class SlungVecEnv:
    """B independent slung-payload systems (n quads each) stepped together.

    ``config`` (an ``EnvConfig`` or dict) and keyword arguments configure every system.
    """

    metadata = {"autoreset_mode": "same_step"}

    def __init__(self, num_envs: int, config: EnvConfig | dict | None = None, **config_kwargs):
        self.config = EnvConfig.make(config, **config_kwargs)
        self.task = HoverTask(self.config, num_envs)
        self.num_envs = self.task.B
        self.n = self.config.n
        self.single_action_space = action_box(self.config)
        self.single_observation_space = observation_box(self.config)
        self.state_space = state_box(self.config)
        self._needs_reset = True

    # ------------------------------------------------------------------ API
    def reset(self, seed=None, options: dict | None = None):
        """Reset every system. ``options`` as in the ParallelEnv: ``{"perturb": False}``
        or ``{"state": SlungState}`` (the same start for all)."""
        options = options or {}
        self.task.reset(seeds=_seeds_for(seed, self.num_envs), state=options.get("state"),
                        perturb=options.get("perturb", True))
        self._needs_reset = False
        return self.task.obs.copy(), self._info(np.arange(self.num_envs), np.zeros(self.num_envs, bool))

    def step(self, actions):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        terminated, truncated = self.task.step(actions)
        ended = np.flatnonzero(terminated | truncated)
        info = {}
        if ended.size:
            final_obs = np.zeros_like(self.task.obs)
            final_obs[ended] = self.task.obs[ended]
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[ended] = True
            final_info = self._info(None, truncated)
            info = {"final_obs": final_obs, "_final_obs": mask, "final_info": final_info,
                    "_final_info": mask}
        reward = self.task.reward.copy()
        if ended.size:
            self.task.reset(ended)
        obs = self.task.obs.copy()
        info.update(self._info(None, truncated))
        return obs, reward, terminated, truncated, info

    def _info(self, idx, truncated) -> dict:
        """Per-system info arrays (rows ``idx``, or all rows when None)."""
        t = self.task
        rows = slice(None) if idx is None else idx
        codes = t.code[rows]
        tr = truncated[rows]
        reason = np.array([REASONS[c] if c else ("time_limit" if x else "")
                           for c, x in zip(codes, tr)], dtype=object) if (codes.any() or tr.any()) \
            else np.full(len(codes), "", dtype=object)
        return {"reason": reason, "tensions": t.tensions[rows].copy(),
                "thrusts": t.inputs[rows, :, 0].copy(), "moments": t.inputs[rows, :, 1:].copy(),
                "quad_positions": t.quad_pos[rows].copy(), "payload_position": t.S[rows, 0:3].copy()}

    def state(self) -> np.ndarray:
        """Global states (B, state_dim) for centralised critics."""
        return self.task.global_state.copy()

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- SB3
def _indices(indices, num_envs: int) -> Sequence[int]:
    if indices is None:
        return range(num_envs)
    if isinstance(indices, (int, np.integer)):
        return [int(indices)]
    return list(indices)


class _SB3Adapter(VecEnv):
    """Shared SB3 plumbing over one ``HoverTask``; subclasses say how sub-envs map to it.

    Each system is viewed by ``per_system`` sub-envs (n with parameter sharing, else 1).
    """

    shared: bool = False

    def __init__(self, num_systems: int, config: EnvConfig | dict | None = None,
                 render_mode: str | None = None, **config_kwargs):
        self.config = EnvConfig.make(config, **config_kwargs)
        self.task = HoverTask(self.config, num_systems)
        self.num_systems = self.task.B
        self.n = self.config.n
        self.per_system = self.n if self.shared else 1
        self.render_mode = render_mode
        obs_space, act_space = self._spaces()
        super().__init__(self.num_systems * self.per_system, obs_space, act_space)
        self._actions = None

    # --- subclass hooks
    def _spaces(self):
        raise NotImplementedError

    def _obs(self) -> np.ndarray:
        """(num_envs, obs_dim) view of the task's buffers (copied on return)."""
        raise NotImplementedError

    def _to_task_actions(self, actions: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    # --- VecEnv
    def reset(self):
        seeds = [self._seeds[b * self.per_system] for b in range(self.num_systems)]
        opts = self._options[0] if self._options else {}
        self.task.reset(seeds=seeds, state=opts.get("state"), perturb=opts.get("perturb", True))
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs().copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_async() must be called before step_wait()")
        terminated, truncated = self.task.step(self._to_task_actions(self._actions))
        self._actions = None
        k = self.per_system
        rewards = np.repeat(self.task.reward, k).astype(np.float32)
        dones = np.repeat(terminated | truncated, k)
        infos = [{} for _ in range(self.num_envs)]
        ended = np.flatnonzero(terminated | truncated)
        if ended.size:
            final = self._obs().copy()
            for b in ended:
                reason = self.task.reason(b, truncated[b])
                for j in range(b * k, (b + 1) * k):
                    infos[j] = {"terminal_observation": final[j],
                                "TimeLimit.truncated": bool(truncated[b] and not terminated[b]),
                                "reason": reason}
            self.task.reset(ended)
        return self._obs().copy(), rewards, dones, infos

    def close(self) -> None:
        pass

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next ``reset``: sub-env k gets ``seed + k`` (SB3's convention);
        system b uses its first sub-env's seed."""
        return super().seed(seed)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in _indices(indices, self.num_envs)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        out = getattr(self, method_name)(*method_args, **method_kwargs)
        return [out for _ in _indices(indices, self.num_envs)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in _indices(indices, self.num_envs)]

    def get_images(self):
        from .rendering import render_frame

        return [render_frame(self.config, self.task.state(b)) for b in range(self.num_systems)
                for _ in range(self.per_system)]


class SB3SharedVecEnv(_SB3Adapter):
    """SB3 VecEnv with parameter sharing: sub-env ``k = b n + i`` is quad i of system b.

    Observations are each quad's own (``obs_dim``); actions are one quad's (4,). The team
    reward is given to every quad of a system; all quads of a system end together.
    """

    shared = True

    def _spaces(self):
        return observation_box(self.config), action_box(self.config)

    def _obs(self):
        return self.task.obs.reshape(self.num_envs, -1)

    def _to_task_actions(self, actions):
        return np.asarray(actions).reshape(self.num_systems, self.n, 4)


class SB3CentralVecEnv(_SB3Adapter):
    """SB3 VecEnv for the centralised task: one sub-env per system, observation = global
    state (``state_dim``), action = every quad's action concatenated (4 n)."""

    def _spaces(self):
        a = action_box(self.config)
        return state_box(self.config), spaces.Box(np.tile(a.low, self.n), np.tile(a.high, self.n),
                                                  dtype=np.float32)

    def _obs(self):
        return self.task.global_state

    def _to_task_actions(self, actions):
        return np.asarray(actions).reshape(self.num_systems, self.n, 4)
