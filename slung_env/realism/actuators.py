"""Actuator models, run by ``slung_env.realism`` when switched on in ``realism``.

* **Action latency** of k control steps (``action_latency``): the command applied during
  control period t is the one the policy sent at step t - k. First steps after a reset:
  the hover command (each quad's hover share, zero moments / rates) until the first
  action arrives.
* **First-order motor lag** (``motor_tau``, per quad ``tau_i`` if randomised): the
  applied input ``u`` follows the command ``c`` at the physics rate, exactly discretised
  for a command held over a physics step: ``u <- u + (1 - exp(-dt / tau)) (c - u)``. It
  acts on all four inputs ``(f, M1, M2, M3)``, which is the same as lagging each of the
  four rotor thrusts (the mixer is linear). At reset ``u`` is the hover input.
* **Thrust coefficient** (``thrust_coeff_range``): the applied input of quad i is
  ``k_i u`` (the same command gives +-x % thrust, and the moments made of it).
"""

from __future__ import annotations

import numpy as np


class CommandDelay:
    """The ring of a k-step delay of command arrays (B, ...): ``buf`` (k + 1, B, ...),
    written at slot t and read at slot t - k (``kernels.command_row``)."""

    def __init__(self, k: int, shape: tuple):
        self.k = int(k)
        self.buf = np.zeros((self.k + 1,) + tuple(shape))

    def reset(self, idx, value: np.ndarray) -> None:
        self.buf[:, idx] = value[None]


def lag_factor(dt: float, tau: np.ndarray) -> np.ndarray:
    """``1 - exp(-dt / tau)`` (1 where tau = 0: no lag)."""
    tau = np.asarray(tau, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.where(tau > 0, -np.expm1(-dt / np.where(tau > 0, tau, 1.0)), 1.0)
