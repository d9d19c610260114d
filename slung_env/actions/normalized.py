"""``normalized``: collective thrust and body moments as fractions of the quad's limits.

Per quad ``Box(-1, 1, (4,))``: ``a[0]`` thrust, -1 -> 0 N, 0 -> this quad's hover share
(``task.hover_f``), +1 -> its capability (``task.f_max``), piecewise linear in between;
``a[1:4]`` body moments ``M = a[1:4] * M_max`` (N m, quad body frame). So the zero action is
the constant-thrust hover.
"""

from __future__ import annotations

import numpy as np

from .base import ActionMap, map_ctbm


class NormalizedActions(ActionMap):
    name = "normalized"

    def bounds(self):
        return -np.ones(4, dtype=np.float32), np.ones(4, dtype=np.float32)

    def apply(self, actions, task) -> bool:
        return map_ctbm(actions, False, task.hover_f, task.f_max, task.M_max, task.thrust_cap,
                        task.moment_cap, task.inputs, task.last_action)
