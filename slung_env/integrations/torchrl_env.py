"""A native batched TorchRL environment over the task (extra ``torchrl``).

``SlungTorchRLEnv(num_envs, **config)`` is a ``torchrl.envs.EnvBase`` with
``batch_size = [B]`` (B systems of n quads, one ``Task``, stepped in one compiled call,
as VMAS does for its scenarios). It is not a wrapper of the PettingZoo env. Keys
(``n`` quads, ``obs_dim = task.obs_dim``, ``state_dim = task.state_dim``):

=================================== ============ =============================================
key                                 shape        meaning
=================================== ============ =============================================
``("quads", "observation")``        (B, n, obs)  each quad's own observation (float32)
``"state"``                         (B, state)   the global state (centralised critics)
``("quads", "action")``             (B, n, 4)    each quad's action, in the action box
``("quads", "reward")``             (B, n, 1)    the team reward, given to every quad
``("quads", "done" | "terminated"   (B, n, 1)    per-quad flags (all quads of a system end
| "truncated")``                                 together)
``"done" | "terminated" |           (B, 1)       the same flags per system
"truncated"``
=================================== ============ =============================================

Resets follow TorchRL's conventions: the env never resets by itself; ``reset()`` resets
every system, and ``reset(td)`` with ``"_reset"`` (B, 1) or ``("quads", "_reset")``
(B, n, 1) masks resets only those systems (what ``rollout`` and the collectors do through
``step_and_maybe_reset`` after a ``done``), the others keep their episodes. Truncation is
the task's time limit (``episode_seconds``).

Seeding: ``set_seed(s)`` seeds the next full ``reset()`` with system b on ``s + b`` (the
stream of ``parallel_env().reset(seed=s + b)``); partial resets continue each system's
stream.

Without the extra, importing this module works (``import slung_env`` never imports
torchrl) and constructing the env raises ``ImportError`` naming
``pip install -e ".[torchrl]"``.
"""

from __future__ import annotations

import numpy as np

from . import MissingExtraError, require

_EXTRA = "torchrl"
try:                                 # the module imports without the extra
    import torch
    from tensordict import TensorDict
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase

    _MISSING = None
except ImportError as exc:           # reported on construction, naming the extra
    EnvBase = object
    _MISSING = exc

GROUP = "quads"


class SlungTorchRLEnv(EnvBase):
    """TorchRL ``EnvBase`` over B systems of a task (see the module docstring).

    ``num_envs`` systems; ``config`` (``EnvConfig`` or dict), ``task`` (registered name)
    and flat config keywords as every other adapter; ``device``: where the tensors live
    (the physics runs on the CPU in numpy)."""

    batch_locked = True

    def __init__(self, num_envs: int = 1, config=None, task: str | None = None,
                 device="cpu", **config_kwargs):
        if _MISSING is not None:
            require(["tensordict", "torchrl"], _EXTRA, "SlungTorchRLEnv")
            raise MissingExtraError(f"SlungTorchRLEnv needs torchrl ({_MISSING}); install "
                                    f"the '{_EXTRA}' extra: pip install -e \".[{_EXTRA}]\"")
        from ..envs.spaces import action_box
        from ..envs.vector import build_task

        self.task = build_task(config, num_envs, config_kwargs, task)
        self.config = self.task.config
        B, n = self.task.B, self.task.n
        self.n = n
        super().__init__(device=device, batch_size=torch.Size([B]))
        self._seeds = None
        self._started = False
        box = action_box(self.task)
        dev = self.device
        low = torch.as_tensor(np.broadcast_to(box.low, (B, n, box.shape[0])).copy(), device=dev)
        high = torch.as_tensor(np.broadcast_to(box.high, (B, n, box.shape[0])).copy(), device=dev)
        self.observation_spec = Composite(
            {GROUP: Composite(
                observation=Unbounded((B, n, self.task.obs_dim), dtype=torch.float32, device=dev),
                shape=(B, n), device=dev),
             "state": Unbounded((B, self.task.state_dim), dtype=torch.float32, device=dev)},
            shape=(B,), device=dev)
        self.action_spec = Composite(
            {GROUP: Composite(action=Bounded(low, high, (B, n, box.shape[0]), dtype=torch.float32,
                                             device=dev),
                              shape=(B, n), device=dev)},
            shape=(B,), device=dev)
        self.reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded((B, n, 1), dtype=torch.float32, device=dev),
                              shape=(B, n), device=dev)},
            shape=(B,), device=dev)
        flags = ("done", "terminated", "truncated")
        self.done_spec = Composite(
            {**{k: Categorical(2, (B, 1), dtype=torch.bool, device=dev) for k in flags},
             GROUP: Composite({k: Categorical(2, (B, n, 1), dtype=torch.bool, device=dev)
                               for k in flags}, shape=(B, n), device=dev)},
            shape=(B,), device=dev)

    # ------------------------------------------------------------------ helpers
    def _t(self, a, dtype=None):
        return torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=self.device)

    def _out(self, reward, terminated, truncated) -> "TensorDict":
        B, n = self.batch_size[0], self.n
        term = self._t(terminated, torch.bool).reshape(B, 1)
        trunc = self._t(truncated, torch.bool).reshape(B, 1)
        done = term | trunc
        group = {"observation": self._t(self.task.obs.copy()),
                 "done": done.unsqueeze(1).expand(B, n, 1).clone(),
                 "terminated": term.unsqueeze(1).expand(B, n, 1).clone(),
                 "truncated": trunc.unsqueeze(1).expand(B, n, 1).clone()}
        if reward is not None:
            r = self._t(np.asarray(reward, dtype=np.float32)).reshape(B, 1, 1)
            group["reward"] = r.expand(B, n, 1).clone()
        return TensorDict({GROUP: TensorDict(group, batch_size=(B, n), device=self.device),
                           "state": self._t(self.task.global_state.copy()),
                           "done": done, "terminated": term, "truncated": trunc},
                          batch_size=(B,), device=self.device)

    def _reset_mask(self, tensordict) -> np.ndarray | None:
        """The systems a partial reset asks for (None: all of them)."""
        if tensordict is None:
            return None
        mask = None
        for key in ("_reset", (GROUP, "_reset")):
            m = tensordict.get(key, None)
            if m is None:
                continue
            m = m.reshape(self.batch_size[0], -1).any(-1).cpu().numpy()
            mask = m if mask is None else (mask | m)
        return mask

    # ------------------------------------------------------------------ EnvBase
    def _reset(self, tensordict=None, **kwargs) -> "TensorDict":
        B = self.batch_size[0]
        mask = self._reset_mask(tensordict)
        if mask is None or mask.all() or not self._started:
            seeds = self._seeds if self._seeds is not None else [None] * B
            self.task.reset(seeds=seeds)
            self._seeds = None
            self._started = True
        elif mask.any():
            self.task.reset(np.flatnonzero(mask))
        z = np.zeros(B, dtype=bool)
        return self._out(None, z, z)

    def _step(self, tensordict) -> "TensorDict":
        a = tensordict.get((GROUP, "action")).detach().cpu().numpy().astype(np.float64)
        terminated, truncated = self.task.step(a)
        return self._out(self.task.reward, terminated, truncated & ~terminated)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._seeds = None
        else:
            self._seeds = [int(seed) + b for b in range(self.batch_size[0])]


def make_env(num_envs: int = 64, **config_kwargs) -> "SlungTorchRLEnv":
    """``SlungTorchRLEnv(num_envs, **config_kwargs)`` (a BenchMARL task's ``get_env_fun``
    returns ``lambda: make_env(num_envs, **config)``; see docs/marl.md)."""
    return SlungTorchRLEnv(num_envs, **config_kwargs)


__all__ = ["GROUP", "SlungTorchRLEnv", "make_env"]
