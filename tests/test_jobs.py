"""The batch runner (``slung_env.batch``) and its calls by address (``physics.jit``): every
row once and in order, errors that propagate, bad jobs refused, a job compiled once for
every combination of jobs it runs in, and linked libraries emitted only where an address
is asked for."""

import numpy as np
import pytest
from numba import njit

from slung_env import batch
from slung_env.physics import jit
from slung_env.physics.jit import inner_jit


@inner_jit
def _add_row_index(lo, hi, args):
    """X[b] += b + s on rows [lo, hi)."""
    X, s = args
    for b in range(lo, hi):
        X[b] += b + s


@njit(**jit.BORROW)
def _double_into(lo, hi, args):
    """Y[b] = 2 X[b] on rows [lo, hi); past row 1000 ValueError."""
    X, Y = args
    if hi > 1000:
        raise ValueError("rows past 1000")
    for b in range(lo, hi):
        Y[b] = 2.0 * X[b]


# Uncached, so that each run of the suite compiles them here (a job loaded from the cache
# would compile none of its callees).
_UNCACHED_INNER = dict(jit.INNER, cache=False)


@njit(**_UNCACHED_INNER)
def _scaled(x, s):
    return x * s


@njit(**_UNCACHED_INNER)
def _scale_rows(lo, hi, args):
    """X[b] = s X[b] on rows [lo, hi), through ``_scaled`` (linked in)."""
    X, s = args
    for b in range(lo, hi):
        X[b] = _scaled(X[b], s)


@njit(**jit.JIT)
def _returns_a_value(lo, hi, args):
    return args[0][lo]


@pytest.mark.parametrize("B, parts", [(1, None), (5, 1), (700, None), (700, 3)])
@pytest.mark.parametrize("resolved", [False, True], ids=["run_jobs", "Pass"])
def test_every_row_runs_each_job_once_in_order(B, parts, resolved):
    """``run_jobs``, and a ``Pass`` of the same jobs run twice (resolved once)."""
    X = np.zeros(B)
    Y = np.full(B, np.nan)
    jobs = ((_add_row_index, (X, 0.5)), (_double_into, (X, Y)))
    rows = np.arange(B) + 0.5
    run = batch.Pass(jobs).run if resolved else lambda B, parts: batch.run_jobs(jobs, B, parts)
    for k in (1, 2):
        run(B, parts)
        np.testing.assert_array_equal(X, k * rows)       # once per row: not twice, not skipped
        np.testing.assert_array_equal(Y, 2.0 * k * rows)  # after the first job, row by row


@pytest.mark.parametrize("parts", [1, 2])
def test_an_exception_in_a_job_reaches_the_caller(parts):
    X, Y = np.zeros(1200), np.zeros(1200)
    with pytest.raises(ValueError, match="rows past 1000"):
        batch.run_rows(_double_into, 1200, (X, Y), parts=parts)
    with pytest.raises(ValueError, match="rows past 1000"):
        batch.Pass(((_double_into, (X, Y)),)).run(1200, parts)


def test_bad_jobs_are_refused_before_any_row_runs():
    X = np.zeros(4)
    with pytest.raises(TypeError, match="returns nothing"):
        batch.run_jobs(((_add_row_index, (X, 1.0)), (_returns_a_value, (X,))), 4)
    with pytest.raises(TypeError, match="compiled numba function"):
        batch.run_jobs(((_add_row_index, (X, 1.0)), (lambda lo, hi, a: None, (X,))), 4)
    np.testing.assert_array_equal(X, 0.0)
    with pytest.raises(ValueError, match="1 to 12 jobs"):
        batch.run_jobs((), 4)


def test_a_job_compiles_once_for_every_combination_it_runs_in():
    X, Y = np.zeros(8), np.zeros(8)
    batch.run_jobs(((_add_row_index, (X, 1.0)), (_double_into, (X, Y))), 8)
    compiled = len(_add_row_index.overloads), len(_double_into.overloads)
    batch.run_jobs(((_double_into, (X, Y)), (_add_row_index, (X, 1.0))), 8)
    batch.run_rows(_double_into, 8, (X, Y))
    batch.run_rows(_add_row_index, 8, (X, 1.0))
    assert (len(_add_row_index.overloads), len(_double_into.overloads)) == compiled
    assert {1, 2} <= set(batch._RUNNERS)           # one runner per number of jobs
    batch.run_rows(_double_into, 8, (X, Y.astype(np.float32)))   # a new argument type
    assert len(_double_into.overloads) == compiled[1] + 1


@pytest.mark.skipif(not jit._LINKED_PIPELINE, reason="this numba lacks the library hooks")
def test_linked_helpers_get_machine_code_only_where_an_address_is_asked_for():
    """An ``INNER`` helper is linked into its caller and never emitted on its own; an
    ``INNER`` job called by address is emitted when its address is asked for, and runs."""
    X = np.arange(6.0)
    batch.run_rows(_scale_rows, 6, (X, 2.0))
    np.testing.assert_array_equal(X, 2.0 * np.arange(6.0))
    (helper,), (job,) = _scaled.overloads.values(), _scale_rows.overloads.values()
    engine = helper.library._codegen._engine
    assert isinstance(helper.library, jit._LinkedLibrary)
    assert not engine.is_symbol_defined(helper.fndesc.llvm_func_name)
    assert engine.is_symbol_defined(job.fndesc.llvm_func_name)
    assert jit.job_address(_scale_rows, (X, 2.0)) != 0
    batch.run_rows(_scale_rows, 6, (X, 0.5))                # again, by the same address
    np.testing.assert_array_equal(X, np.arange(6.0))
