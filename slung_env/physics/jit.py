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

``tests/test_borrow.py`` checks that stepping every task leaks no reference and (slow suite,
in a process with an empty numba cache: a caller loaded from the cache compiles none of its
callees) the results of every compiled ``BORROW`` signature.

numba's cache checks only each function's own file: after changing these options, delete
the caches (``find slung_env -name "*.nb[ic]" -delete``).
"""

JIT = dict(cache=True, fastmath={"contract"}, error_model="numpy")
BORROW = dict(JIT, _nrt=False)
