"""The batch runner's calls by address (``slung_env.batch``, ``physics.jit.call_job``): every
row once, errors that propagate, bad jobs refused, and no job compiled again for a new
combination of jobs."""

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
    """Y[b] = 2 X[b] on rows [lo, hi); more than 1000 rows raise ValueError."""
    X, Y = args
    if hi > 1000:
        raise ValueError("rows past 1000")
    for b in range(lo, hi):
        Y[b] = 2.0 * X[b]


@njit(**jit.JIT)
def _returns_a_value(lo, hi, args):
    return args[0][lo]


@pytest.mark.parametrize("B, parts", [(1, None), (5, 1), (700, None), (700, 3)])
def test_every_row_runs_each_job_once_in_order(B, parts):
    X = np.zeros(B)
    Y = np.full(B, np.nan)
    batch.run_jobs(((_add_row_index, (X, 0.5)), (_double_into, (X, Y))), B, parts)
    rows = np.arange(B) + 0.5
    np.testing.assert_array_equal(X, rows)           # once per row: not twice, not skipped
    np.testing.assert_array_equal(Y, 2.0 * rows)     # after the first job, row by row


def test_an_exception_in_a_job_reaches_the_caller():
    X, Y = np.zeros(1200), np.zeros(1200)
    with pytest.raises(ValueError, match="rows past 1000"):
        batch.run_rows(_double_into, 1200, (X, Y), parts=1)


def test_bad_jobs_are_refused_before_any_row_runs():
    X = np.zeros(4)
    with pytest.raises(TypeError, match="returns nothing"):
        batch.run_jobs(((_add_row_index, (X, 1.0)), (_returns_a_value, (X,))), 4)
    with pytest.raises(TypeError, match="compiled numba function"):
        batch.run_jobs(((_add_row_index, (X, 1.0)), (lambda lo, hi, a: None, (X,))), 4)
    np.testing.assert_array_equal(X, 0.0)
    with pytest.raises(ValueError, match="1 to 12 jobs"):
        batch.run_jobs((), 4)


def test_a_new_combination_of_jobs_compiles_no_job_again():
    X, Y = np.zeros(8), np.zeros(8)
    batch.run_jobs(((_add_row_index, (X, 1.0)), (_double_into, (X, Y))), 8)
    compiled = (len(_add_row_index.overloads), len(_double_into.overloads))
    batch.run_jobs(((_double_into, (X, Y)), (_add_row_index, (X, 1.0))), 8)
    batch.run_jobs(((_add_row_index, (X, 1.0)),), 8)
    assert (len(_add_row_index.overloads), len(_double_into.overloads)) == compiled
    assert set(batch._RUNNERS) >= {1, 2}       # one runner per number of jobs
    # a new argument type is a new signature of that job alone
    batch.run_jobs(((_add_row_index, (X, 1)),), 8)
    assert len(_add_row_index.overloads) == compiled[0] + 1
