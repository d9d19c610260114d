"""Output arrays that are reused once their caller lets go of them.

Every ``step`` of a vector env hands out new arrays (observations, rewards, infos), as
Gymnasium and SB3 expect: the caller owns them and may keep them. Allocating megabytes
afresh every step is not free, though. glibc serves such sizes with ``mmap``, so every
step's new arrays are new pages, and each page costs a fault when it is first written: on
the project's 2-core VM a fresh (4096, 3, 55) float32 copy took 0.5-1.5 ms inside the
env's step, against 0.16 ms into warm memory.

``Recycler`` keeps the last few arrays it handed out, per shape and dtype, and hands one
out again only when nothing else refers to it: no variable, list, view (a numpy view
holds its base), ``torch.from_numpy`` tensor or buffer export. The check is the
reference count, so a caller that keeps an array (or any view of it) keeps its contents:
the semantics are those of a new array. A caller that keeps every array gets a new
array each step.

``zeros(shape, dtype, rows)`` serves arrays that are zero except in the few rows the
producer then writes (a vector env's ``final_obs`` of the systems that ended): a reused
one has the rows written at its previous use zeroed again, O(rows) instead of a fresh
``np.zeros`` of the whole batch. Its rows outside ``rows`` are zero as far as the producer
wrote them; a consumer that writes into such an array outside the rows it was told are
valid, and then lets it go, may see those writes in a later array of the same producer.
"""

from __future__ import annotations

import sys

import numpy as np


def _count(pool: list, i: int) -> int:
    return sys.getrefcount(pool[i])


def _free_count() -> int:
    """The reference count of a pooled array that nothing else holds (measured, so that it
    is right for this interpreter)."""
    pool = [np.empty(1)]
    return _count(pool, 0)


_FREE = _free_count()


class Recycler:
    """Arrays for one producer's results, reused when released (see the module docstring).

    ``empty(shape, dtype)`` returns an array with unspecified contents that nobody else
    holds; ``copy(a)`` a copy of ``a``. ``keep`` arrays per (shape, dtype) are remembered
    (oldest replaced first).
    """

    def __init__(self, keep: int = 4):
        if keep < 1:
            raise ValueError(f"keep must be >= 1, got {keep}")
        self.keep = int(keep)
        self._pools: dict = {}
        self._next: dict = {}
        self._dirty: dict = {}              # (key, slot) -> rows written (``zeros``)

    def _take(self, key, new):
        """(array, slot, reused) for ``key``: a pooled one nobody holds, else ``new()``
        remembered in a slot (the oldest one's once ``keep`` are held)."""
        pool = self._pools.get(key)
        if pool is None:
            pool = self._pools[key] = []
            self._next[key] = 0
        for i in range(len(pool)):
            if _count(pool, i) == _FREE:
                return pool[i], i, True
        a = new()
        if len(pool) < self.keep:
            pool.append(a)
            j = len(pool) - 1
        else:                               # every kept one is held: forget the oldest
            j = self._next[key]
            pool[j] = a
            self._next[key] = (j + 1) % self.keep
        self._dirty.pop((key, j), None)
        return a, j, False

    def empty(self, shape, dtype) -> np.ndarray:
        key = (tuple(shape), np.dtype(dtype))
        return self._take(key, lambda: np.empty(key[0], key[1]))[0]

    def zeros(self, shape, dtype, rows) -> np.ndarray:
        """An array of zeros for a producer that writes only ``rows`` (an index array into
        the first axis) of it (see the module docstring)."""
        key = (tuple(shape), np.dtype(dtype), "zeros")
        a, slot, reused = self._take(key, lambda: np.zeros(key[0], key[1]))
        if reused:
            a[self._dirty[(key, slot)]] = 0
        self._dirty[(key, slot)] = np.array(rows, dtype=np.intp, copy=True)
        return a

    def copy(self, a: np.ndarray) -> np.ndarray:
        out = self.empty(a.shape, a.dtype)
        np.copyto(out, a)
        return out
