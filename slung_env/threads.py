"""Running compiled row kernels on every core: one range of rows per thread.

Numba's ``prange`` (the parfor machinery) runs a loop body as a generated gufunc, and on
this code that body is measurably slower than the same function compiled on its own: at
B = 4096, n = 3, one thread, the task's fused step took ~20 % longer through a one-chunk
``prange`` than called directly (``benchmarks/bench_vs_commit.py`` shows the effect).
So the batch is split here instead: ``run_ranges(fn, B, args)`` calls the compiled,
GIL-free ``fn(lo, hi, *args)`` on ``threads()`` contiguous ranges of rows (bounds on
whole blocks of ``kernel.LANES`` systems), the first range in the calling thread and
the others on a small pool of Python threads that wait between calls.

``threads()`` is numba's thread count (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``),
so the existing knobs keep their meaning. The pool is rebuilt after a ``fork`` (threads
do not survive it) and when the count changes.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

from . import kernel as K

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
