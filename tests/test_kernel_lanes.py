"""The kernel's two instantiations of the one set of equations (``slung_env.physics.lanes``): a
block of ``LANES`` systems (SIMD) and a single row give the same bits, so a system's
trajectory does not depend on the batch size, the chunking or the thread count."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from scipy.spatial.transform import Rotation

from slung_env.batch import run_rows
from slung_env.physics import dynamics as dyn
from slung_env.physics import kernel
from slung_env.params import SystemParams


@njit
def _gather_block(X, Xb, b0):
    kernel.gather(X, Xb, b0, kernel.LANES, True)


@njit
def _scatter_block(X, Xb, b0):
    kernel.scatter(X, Xb, b0, kernel.LANES)


@njit
def _scatter_part(X, Xb, b0, cnt):
    kernel.scatter(X, Xb, b0, cnt)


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
    P.setflags(write=False)                   # read-only, as every P the package builds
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
    cab = kernel.link_arg_of(P)
    run_rows(kernel.step_measure, B, (S1, U, P, 0.005, 2, E, A, *out, cab))
    kernel.step_serial(S2, U, P, 0.005, 2, E, A)
    run_rows(kernel.step_measure_rows, B, (S2, U, P, 0.005, 0, E, A, *ref, cab))   # measure
    np.testing.assert_array_equal(S1, S2)
    for x, y in zip(out, ref):
        np.testing.assert_array_equal(x, y)
    assert out[0][1] == 1 and (out[1][1] == -1.0).all() and (out[0][np.arange(B) != 1] == 0).all()
    ok = np.arange(B) != 1                    # the measurement is the batched functions'
    T, X, V = np.empty((B, n)), np.empty((B, n, 3)), np.empty((B, n, 3))
    kernel.tensions_batch(S2, U, P, T, E, A)
    kernel.quad_pos_vel_batch(S2, P, X, V)
    for x, y in zip(out[1:], (T, X, V)):
        np.testing.assert_array_equal(x[ok], y[ok])


@pytest.mark.parametrize("D", [72, 126, 5, 3])
def test_full_block_transposition_moves_exactly_its_rows(D):
    """``gather`` / ``scatter`` of a full block (the 4 x 4 transposes of ``lanes``) copy the
    block's LANES rows and nothing else, also where D is not a multiple of 4."""
    L = kernel.LANES
    rng = np.random.default_rng(D)
    X = rng.normal(size=(3 * L + 1, D))
    Xb = np.full((D, L), np.nan)
    _gather_block(X, Xb, L)
    np.testing.assert_array_equal(Xb, X[L:2 * L].T)
    Y = np.zeros_like(X)
    _scatter_block(Y, Xb, 2 * L + 1)
    np.testing.assert_array_equal(Y[2 * L + 1:], X[L:2 * L])
    assert not Y[:2 * L + 1].any()
    part = np.zeros_like(X)                  # a partial block: the first cnt lanes only
    _scatter_part(part, Xb, 1, 3)
    np.testing.assert_array_equal(part[1:4], X[L:L + 3])
    assert not part[0].any() and not part[4:].any()


@pytest.mark.parametrize("n", [3, 6])
def test_fused_rk4_stages_are_the_classical_step(n):
    """``rk4_row`` folds each stage's derivative into the step as it is written; the result
    is the classical RK4 step built from separately stored derivatives (``derivatives_batch``)
    followed by the same re-projection, to rounding (the kernel contracts multiply-adds)."""
    B, dt = 13, 0.005
    S, U, P, E, A = _batch(n, B, seed=n)
    k = [np.empty_like(S) for _ in range(4)]

    def f(Y, i):
        kernel.derivatives_batch(Y, U, P, k[i], E, A)
        return k[i]
    k1 = f(S, 0)
    k2 = f(S + 0.5 * dt * k1, 1)
    k3 = f(S + 0.5 * dt * k2, 2)
    k4 = f(S + dt * k3, 3)
    ref = S + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    for b in range(B):
        kernel.project_row(ref[b], kernel.row(P, b))
    got = S.copy()
    kernel.step_serial(got, U, P, dt, 1, E, A)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)
    assert np.abs(got - S).max() > 1e-4               # it moved: the check is not vacuous

