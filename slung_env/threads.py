"""Running the task's compiled pass on every core: one range of rows per thread.

``run_ranges(fn, B, args)`` calls the compiled, GIL-free ``fn(lo, hi, *args)`` on
``threads()`` contiguous ranges of rows (bounds on whole blocks of ``kernel.LANES``
systems): the first range in the calling thread, the others on a small pool of Python
threads that wait between calls; with one thread, one plain call. ``Task.update`` runs its
jobs this way (``slung_env.batch.run_jobs``) rather than through a numba ``prange``: measured
end to end (``SlungVecEnv`` and the SB3 VecEnv at B = 4096, n = 3, alternating runs of
both trees), this was 10-50 % faster, at 1 and at 2 threads. The caller then reads back
the rows it wrote itself from its own cache, and one thread means no thread hand-off at
all. The bare physics (``dynamics.advance``) stays on ``prange``, which is faster for it.

``threads()`` is numba's thread count (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``),
so the existing knobs keep their meaning. The pool is rebuilt after a ``fork`` (threads
do not survive it) and when the count changes.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

from .physics import kernel as K

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_key: tuple | None = None


def threads() -> int:
    """Threads a batched call uses (numba's current thread count)."""
    import numba

    return numba.get_num_threads()


def _executor(workers: int) -> ThreadPoolExecutor:
    global _pool, _pool_key
    key = (os.getpid(), workers)
    if _pool_key != key:
        with _lock:
            if _pool_key != key:
                if _pool is not None and _pool_key[0] == key[0]:
                    _pool.shutdown(wait=False)
                _pool = ThreadPoolExecutor(max_workers=workers,
                                           thread_name_prefix="slung_env")
                _pool_key = key
    return _pool


def ranges(B: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` contiguous ranges covering rows [0, B), bounds on multiples of
    ``kernel.LANES`` (the last one ends at B); empty ranges dropped."""
    nb = (B + K.LANES - 1) // K.LANES
    out = []
    for c in range(parts):
        lo = min(B, K.LANES * ((c * nb) // parts))
        hi = min(B, K.LANES * (((c + 1) * nb) // parts))
        if hi > lo:
            out.append((lo, hi))
    return out


def run_ranges(fn, B: int, args: tuple, parts: int | None = None) -> None:
    """``fn(lo, hi, *args)`` over rows [0, B) on ``parts`` threads (default
    ``threads()``). ``fn`` must be compiled with ``nogil=True`` and write only rows of
    its own range; an exception in any range is raised here, after every range ended."""
    parts = threads() if parts is None else parts
    rs = ranges(B, parts)
    if len(rs) <= 1:
        fn(0, B, *args)
        return
    pool = _executor(len(rs) - 1)
    futures = [pool.submit(fn, lo, hi, *args) for lo, hi in rs[1:]]
    try:
        fn(rs[0][0], rs[0][1], *args)
    finally:
        for f in futures:
            f.result()
