"""``LinearLR``: PPO's learning rate, annealed linearly over the run's step budget and, when
the run has a wall-time cap (``--max-minutes``), over that budget too, whichever ends
first. A capped run thus ends with a quiet policy instead of being cut off mid-anneal.
Picklable (SB3 stores the schedule in ``model.zip``)."""

from __future__ import annotations

import time


class LinearLR:
    """``lr * max(remaining, floor)``: ``remaining`` is SB3's ``progress_remaining`` (1 -> 0
    over ``total_timesteps``), or the remaining fraction of the wall-time budget set by
    ``set_time_budget`` if that is smaller."""

    def __init__(self, lr: float, floor: float = 0.05):
        if not lr > 0 or not 0 <= floor <= 1:
            raise ValueError(f"LinearLR needs lr > 0 and floor in [0, 1], got {lr!r}, {floor!r}")
        self.lr, self.floor = float(lr), float(floor)
        self.budget = self.deadline = None

    def set_time_budget(self, seconds: float | None) -> None:
        """Anneal over ``seconds`` of wall time from now too (None or 0: steps only)."""
        self.budget = float(seconds) if seconds else None
        self.deadline = time.monotonic() + self.budget if self.budget else None

    def remaining(self, progress_remaining: float) -> float:
        if self.deadline is None:
            return progress_remaining
        return min(progress_remaining, (self.deadline - time.monotonic()) / self.budget)

    def __call__(self, progress_remaining: float) -> float:
        return self.lr * max(self.remaining(progress_remaining), self.floor)
