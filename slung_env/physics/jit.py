"""The compile options of every numba function in the package, in one place.

``JIT``: cached, ``fastmath={"contract"}`` (LLVM may fuse a multiply and an add into one
FMA; no reassociation, so a result does not depend on the batch, the chunking or the
thread count) and numpy's error model (a division by zero gives inf / nan, no exception:
blow-up is caught by the finiteness checks and ends the episode with a reason).

``BORROW``: ``JIT`` without NRT reference counting (numba's ``_nrt`` option), for functions
that only read and write the arrays they are handed. Otherwise numba wraps each array
argument, view (``S[b]``) and tuple of arrays in an atomic incref / decref pair: 16 per
``kernel.derivatives_row`` call on a block, each a locked instruction that drains the store
buffer. The arithmetic, and so every bit, is the same. Rules for a ``BORROW`` function:

* it allocates nothing (numba refuses to compile an allocation without NRT);
* it returns no array: a reference-counting caller would release a reference it was never
  given (numba refuses a view; an argument handed back it lets through);
* it takes no array from a reference-counting call, whose reference it would never release:
  it reads a per-system row as ``X[kernel.ri(X, b)]``, not through ``kernel.row``.

``INNER``: ``BORROW`` without the CPython wrapper, for the equations' helpers that only
compiled code calls (``inner``); ``JIT`` and so every option set also drop the C-callback
(cfunc) wrapper, which nothing here uses. numba builds both wrappers for every function by
default: boxing and unboxing code for each argument and result, lowered and compiled
for each signature, about half the cold compile of the physics. The equations' own code,
and so every bit, is the same.

``tests/test_borrow.py`` checks that stepping every task leaks no reference and (slow suite,
in a process with an empty numba cache: a caller loaded from the cache compiles none of its
callees) the results of every compiled ``BORROW`` signature.

**The cache.** numba's cache checks only each function's own file, so a cached caller keeps
the code of a callee in another file that has since changed. Every cached function of the
package therefore lives in a cache directory named by a digest of the whole package's
sources (``package_digest``): ``$SLUNG_CACHE_DIR/numba/<digest>`` (default
``~/.cache/slung_env``). An edited or upgraded package compiles afresh; an unchanged one
starts from its cache. A ``NUMBA_CACHE_DIR`` set by the user is left as it is.
"""

import functools
import hashlib
import os

from numba import njit
from numba.core.registry import CPUDispatcher

JIT = dict(cache=True, fastmath={"contract"}, error_model="numpy", no_cfunc_wrapper=True)
BORROW = dict(JIT, _nrt=False)
INNER = dict(BORROW, no_cpython_wrapper=True)


class CompiledOnlyDispatcher(CPUDispatcher):
    """A dispatcher compiled without its CPython wrapper (``INNER``): callable from
    compiled code only. A call from Python raises ``TypeError`` (numba would jump to the
    missing wrapper)."""

    def __call__(self, *args, **kwargs):
        raise TypeError(f"{self.py_func.__qualname__} is compiled without a Python entry "
                        "(jit.INNER): call it from a compiled function")


def _compiled_only(fn, opts: dict):
    disp = njit(**opts, no_cpython_wrapper=True)(fn)
    if isinstance(disp, CPUDispatcher):         # not under NUMBA_DISABLE_JIT
        disp.__class__ = CompiledOnlyDispatcher
    return disp


def inner(fn):
    """``njit(**INNER)``: a ``BORROW`` function that only compiled code calls."""
    return _compiled_only(fn, BORROW)


def inner_jit(fn):
    """``JIT`` without the CPython wrapper: a reference-counting function that only
    compiled code calls (e.g. a row job of ``slung_env.batch.run_jobs``, which its compiled
    runner calls)."""
    return _compiled_only(fn, JIT)


@functools.lru_cache(maxsize=None)
def package_digest() -> bytes:
    """SHA-1 of every ``slung_env`` source file (names and contents)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    h = hashlib.sha1()
    for dirpath, dirnames, files in sorted(os.walk(root)):
        dirnames.sort()
        for f in sorted(files):
            if f.endswith(".py"):
                with open(os.path.join(dirpath, f), "rb") as fh:
                    h.update(f.encode() + fh.read())
    return h.digest()


def cache_root() -> str:
    """The package's cache directory (``SLUNG_CACHE_DIR``, default ``~/.cache/slung_env``)."""
    return os.environ.get("SLUNG_CACHE_DIR") or os.path.join(os.path.expanduser("~"),
                                                             ".cache", "slung_env")


def _versioned_numba_cache() -> None:
    """Point numba's cache at ``cache_root()/numba/<digest>`` (see the module docstring),
    before any function of the package is compiled; a directory that cannot be made
    leaves numba's default (``__pycache__`` beside each file)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    d = os.path.join(cache_root(), "numba", package_digest().hex()[:16])
    try:
        os.makedirs(d, exist_ok=True)
    except OSError:
        return
    import numba

    numba.config.CACHE_DIR = d


_versioned_numba_cache()
