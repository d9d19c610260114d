"""``hover_random_target``: hover at a target drawn per system at reset.

The plug-in proof of the task layer: this file plus one ``register_task`` line (in
``tests/conftest.py``) is the whole task. Everything else (observations relative to the
target, reward, termination, the PettingZoo/Gymnasium/vector adapters, the geometric
controller's setpoint) reads the per-system ``task.target`` the base class provides.

Options: ``target_range`` (m per axis): each reset draws the target uniformly in
``config.target +- target_range`` per axis, from the system's own stream, before the
hover task's own draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slung_env.config import TaskOptions
from slung_env.tasks.hover import HoverTask


@dataclass(frozen=True)
class RandomTargetOptions(TaskOptions):
    target_range: float = 0.5

    def __post_init__(self):
        super().__post_init__()
        if not (np.isfinite(self.target_range) and self.target_range >= 0):
            raise ValueError(f"EnvConfig.target_range must be a finite distance >= 0 (m), "
                             f"got {self.target_range!r}")


class RandomTargetHover(HoverTask):
    Options = RandomTargetOptions

    def sample_systems(self, idx):
        r = self.config.options.target_range
        base = np.asarray(self.config.target)
        for b in idx:
            self.target[b] = base + r * (2.0 * self.rngs[b].random(3) - 1.0)
