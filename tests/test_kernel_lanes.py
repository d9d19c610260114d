"""The kernel's two instantiations of the one set of equations (``slung_env.lanes``): a
block of ``LANES`` systems (SIMD) and a single row give the same bits, so a system's
trajectory does not depend on the batch size, the chunking or the thread count."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from slung_env import dynamics as dyn
from slung_env import kernel
from slung_env.params import SystemParams
from slung_env.tasks.base import measure_rows


def _batch(n, B, seed):
    """Far-from-hover states, inputs, per-system params, wrenches and released quads."""
    rng = np.random.default_rng(seed)
    p = SystemParams.paper_example(n)
    s = dyn.SlungState.stack([dyn.hover_state(p)] * B)
    s.v0[...] = 0.5 * rng.normal(size=(B, 3))
    s.R0[...] = Rotation.from_rotvec(0.3 * rng.normal(size=(B, 3))).as_matrix()
    s.Omega0[...] = 0.5 * rng.normal(size=(B, 3))
    q = s.q + 0.2 * rng.normal(size=(B, n, 3))
    s.q[...] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w = 0.5 * rng.normal(size=(B, n, 3))
    s.omega[...] = w - np.sum(w * s.q, axis=-1, keepdims=True) * s.q
    s.Omega[...] = 0.5 * rng.normal(size=(B, n, 3))
    U = np.zeros((B, n, 4))
    U[..., 0] = dyn.hover_thrusts(p) * (1 + 0.1 * rng.normal(size=(B, n)))
    U[..., 1:] = 0.01 * rng.normal(size=(B, n, 3))
    P = np.repeat(dyn.packed_params(p), B, axis=0)
    P[:, kernel.PM0] *= 1 + 0.05 * rng.uniform(size=B)
    E = 0.3 * rng.normal(size=(B, 6 + 6 * n))
    A = np.ones((B, n))
    A[::3, n - 1] = 0.0
    return s.data.copy(), U, P, E, A


@pytest.mark.parametrize("extras", [False, True], ids=["plain", "params+wrench+released"])
@pytest.mark.parametrize("B", [1, 2, 10, 13, 21])
def test_block_and_row_paths_agree_bitwise(B, extras):
    n = 3
    S, U, P, E, A = _batch(n, B, seed=B)
    args = (P, E, A) if extras else (P[:1], None, None)
    alone = S.copy()
    for b in range(B):                       # every system alone: the row path
        one = (args[0][b:b + 1] if extras else args[0],
               *(None if x is None else x[b:b + 1] for x in args[1:]))
        for _ in range(20):
            kernel.step_serial(alone[b:b + 1], U[b:b + 1], one[0], 0.005, 1, one[1], one[2])
    batch = S.copy()
    for _ in range(10):
        kernel.step_serial(batch, U, args[0], 0.005, 2, args[1], args[2])
    np.testing.assert_array_equal(batch, alone)
    par = S.copy()
    for _ in range(10):
        kernel.step_parallel(par, U, args[0], 0.005, 2, 3, args[1], args[2])
    np.testing.assert_array_equal(par, alone)


def test_all_attached_flags_equal_no_flags_bitwise():
    S, U, P, _, _ = _batch(3, 11, seed=0)
    a, b = S.copy(), S.copy()
    for _ in range(10):
        kernel.step_serial(a, U, P[:1], 0.005, 1, None, None)
        kernel.step_serial(b, U, P[:1], 0.005, 1, None, np.ones((11, 3)))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("B", [2, 13])
def test_step_measure_equals_step_then_measure(B):
    n = 3
    S, U, P, E, A = _batch(n, B, seed=7)
    S[1, 5] = np.nan                          # a blown-up system: code 1, buffers kept
    out = [np.zeros(B, np.int64), np.full((B, n), -1.0), np.full((B, n, 3), -1.0),
           np.full((B, n, 3), -1.0)]
    ref = [x.copy() for x in out]
    S1, S2 = S.copy(), S.copy()
    kernel.step_measure(0, B, (S1, U, P, 0.005, 2, E, A, *out))
    kernel.step_serial(S2, U, P, 0.005, 2, E, A)
    measure_rows(0, B, (S2, U, P, E, A, *ref))
    np.testing.assert_array_equal(S1, S2)
    for x, y in zip(out, ref):
        np.testing.assert_array_equal(x, y)
    assert out[0][1] == 1 and (out[1][1] == -1.0).all() and (out[0][np.arange(B) != 1] == 0).all()
