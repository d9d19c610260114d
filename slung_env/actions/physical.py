"""``physical``: collective thrust and body moments in SI units.

Per quad ``(f, M1, M2, M3)`` in N and N m (quad body frame), in
``Box([0, -M_max], [f_max, M_max])``; out-of-range values are clipped to it. The
observation's last action is its normalized form (as in ``normalized``).
"""

from __future__ import annotations

from .base import ActionMap, float32_bounds, map_ctbm


class PhysicalActions(ActionMap):
    name = "physical"

    def bounds(self):
        m = self.config.moment_limits
        return float32_bounds([0.0, -m[0], -m[1], -m[2]],
                              [self.config.thrust_limit, m[0], m[1], m[2]])

    def apply(self, actions, task) -> bool:
        return map_ctbm(actions, True, task.hover_f, task.f_max, task.M_max, task.thrust_cap,
                        task.moment_cap, task.inputs, task.last_action)
