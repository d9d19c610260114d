"""``slung_env.threads``: the task's pass split into one range of rows per thread."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from slung_env.physics import kernel
from slung_env import threads
from slung_env.config import EnvConfig
from slung_env.tasks.hover import HoverTask


def test_ranges_cover_the_batch_on_block_bounds():
    for B, parts in ((1, 2), (7, 2), (8, 3), (4097, 2), (300, 16)):
        rs = threads.ranges(B, parts)
        assert rs[0][0] == 0 and rs[-1][1] == B and len(rs) <= parts
        assert all(a[1] == b[0] for a, b in zip(rs, rs[1:]))
        assert all(lo % kernel.LANES == 0 and hi > lo for lo, hi in rs)


def test_a_worker_error_is_raised_after_every_range_ran():
    seen = []

    def fn(lo, hi):
        seen.append((lo, hi))
        if lo > 0:
            raise RuntimeError("worker failed")

    with pytest.raises(RuntimeError, match="worker failed"):
        threads.run_ranges(fn, 64, (), parts=2)
    assert sorted(seen) == threads.ranges(64, 2)


def test_task_step_is_the_same_on_one_and_on_all_threads():
    """The split into ranges changes nothing: 1 thread and all threads give the same
    buffers bit for bit (B above the parallel threshold)."""
    out = []
    full = numba.get_num_threads()
    for nt in (1, full):
        numba.set_num_threads(nt)
        try:
            task = HoverTask(EnvConfig(n=3), 300)
            task.reset(seeds=list(range(300)))
            rng = np.random.default_rng(0)
            for _ in range(20):
                task.step(rng.uniform(-0.3, 0.3, (300, 3, 4)))
            out.append([task.S.copy(), task.obs.copy(), task.reward.copy(), task.code.copy()])
        finally:
            numba.set_num_threads(full)
    for a, b in zip(*out):
        assert np.array_equal(a, b)
