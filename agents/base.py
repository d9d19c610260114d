"""The policy interface shared by every baseline, controller and trained agent.

A policy acts on a task (``slung_env.tasks``, B systems) and returns actions of shape
(B, n, 4) in the task's action mode (``config.action_mode``: normalized or physical).
Classical controllers read the full state ``task.S``; learned ones read ``task.obs`` or
``task.global_state``. ``act_parallel`` and ``act_gym`` adapt it to the PettingZoo and
Gymnasium envs (which expose their task as ``env.task``).
"""

from __future__ import annotations

import numpy as np


class Policy:
    """Base class: override ``act_task`` (and ``reset`` if the policy keeps state)."""

    name = "policy"

    def reset(self, task, idx=None) -> None:
        """Called when systems ``idx`` (default all) of ``task`` start an episode."""

    def act_task(self, task) -> np.ndarray:
        raise NotImplementedError

    def act_parallel(self, env) -> dict:
        """Actions dict {agent: (4,)} for a PettingZoo env of ours (float64: exact)."""
        a = self.act_task(env.task)[0]
        return {agent: a[i] for i, agent in enumerate(env.possible_agents)}

    def act_gym(self, env) -> np.ndarray:
        """Flat (n * 4,) action for the single-agent Gymnasium env of ours (float64: exact)."""
        return self.act_task(env.unwrapped.task)[0].ravel()
