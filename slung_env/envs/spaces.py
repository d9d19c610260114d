"""The Gymnasium spaces of a task (one place for all envs).

Per quad: observation ``Box(-inf, inf, (obs_dim,))`` and the action map's box (``normalized``:
``Box(-1, 1, (4,))``; ``physical``: ``[0, thrust_limit] x [-moment_limits, moment_limits]``);
the centralised task uses the global state and all quads' actions concatenated. Each builder
takes the task (its ``obs_dim``, ``state_dim`` and ``action_map``).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces


def action_bounds(task) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds float32 of one quad's action (the task's action map)."""
    return task.action_map.bounds()


def action_box(task) -> spaces.Box:
    """One quad's action space."""
    lo, hi = action_bounds(task)
    return spaces.Box(lo, hi, dtype=np.float32)


def central_action_box(task) -> spaces.Box:
    """All quads' actions concatenated: (k n,), quad i at ``[k i, k i + k)``."""
    lo, hi = action_bounds(task)
    return spaces.Box(np.tile(lo, task.n), np.tile(hi, task.n), dtype=np.float32)


def observation_box(task) -> spaces.Box:
    """One quad's observation space."""
    return spaces.Box(-np.inf, np.inf, (task.obs_dim,), dtype=np.float32)


def state_box(task) -> spaces.Box:
    """The global state space (centralised critics and the centralised task)."""
    return spaces.Box(-np.inf, np.inf, (task.state_dim,), dtype=np.float32)
