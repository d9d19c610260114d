"""The Gymnasium spaces of the task, built from an ``EnvConfig`` (one place for all envs).

Per quad: observation ``Box(-inf, inf, (obs_dim,))`` and action ``Box(-1, 1, (4,))``
(normalized) or ``[0, thrust_limit] x [-moment_limits, moment_limits]`` (physical); the
centralised task uses the global state and all quads' actions concatenated.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .config import EnvConfig
from .task import obs_dim, state_dim


def action_bounds(config: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (4,) float32 of one quad's action in ``config.action_mode``
    (physical limits beyond float32's range are capped at its largest finite value)."""
    if config.action_mode == "physical":
        m = config.moment_limits
        lo = np.array([0.0, -m[0], -m[1], -m[2]])
        hi = np.array([config.thrust_limit, m[0], m[1], m[2]])
        big = float(np.finfo(np.float32).max)
        return (np.clip(lo, -big, big).astype(np.float32),
                np.clip(hi, -big, big).astype(np.float32))
    return -np.ones(4, dtype=np.float32), np.ones(4, dtype=np.float32)


def action_box(config: EnvConfig) -> spaces.Box:
    """One quad's action space."""
    lo, hi = action_bounds(config)
    return spaces.Box(lo, hi, dtype=np.float32)


def central_action_box(config: EnvConfig) -> spaces.Box:
    """All quads' actions concatenated: (4 n,), quad i at ``[4 i, 4 i + 4)``."""
    lo, hi = action_bounds(config)
    return spaces.Box(np.tile(lo, config.n), np.tile(hi, config.n), dtype=np.float32)


def observation_box(config: EnvConfig) -> spaces.Box:
    """One quad's observation space."""
    return spaces.Box(-np.inf, np.inf, (obs_dim(config.n),), dtype=np.float32)


def state_box(config: EnvConfig) -> spaces.Box:
    """The global state space (centralised critics and the centralised task)."""
    return spaces.Box(-np.inf, np.inf, (state_dim(config.n),), dtype=np.float32)
