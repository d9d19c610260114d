"""Counter-based random numbers for the realism models: one stream per system, seeded.

Every system gets a 64-bit ``key`` per episode (drawn at reset from a child of its own
seed sequence, ``slung_env.realism``), and a model asks for the normals of (key,
counter, stream): ``counter`` is the physics substep (or control step) since reset,
``stream`` names the model. The numbers depend on nothing else (not on the batch, nor on
the other systems, nor on partial resets), so a seeded system repeats exactly. The hash
is splitmix64; normals by a ziggurat (``normal_from``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...physics.jit import JIT

#: stream ids of the models
WIND, PUSH, SENSOR, RESET, BIAS = 1, 2, 3, 4, 5


@njit(**JIT)
def _mix(z):
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(**JIT)
def base_hash(key, counter, stream):
    """The hash of (key, counter, stream) that a draw's numbers derive from."""
    return _mix(key ^ _mix(np.uint64(counter) * np.uint64(0x9E3779B97F4A7C15)
                           + np.uint64(stream) * np.uint64(0xD1B54A32D192ED03)))


@njit(**JIT)
def uniform_from(h, j):
    """The j-th uniform in (0, 1) of base hash h."""
    z = _mix(h + np.uint64(j + 1) * np.uint64(0x8CB92BA72F3D8DD7))
    return (np.float64(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(**JIT)
def _uniform(key, counter, stream, j):
    return uniform_from(base_hash(key, counter, stream), j)


# ----------------------------------------------------------------------------- normals
# Ziggurat of 128 layers over the standard normal density f(x) = exp(-x^2 / 2) (Marsaglia
# and Tsang 2000, in Doornik's 2005 form): layer i is a rectangle [0, X[i]] x [f(X[i]),
# f(X[i+1])] of equal area ZIG_V, the base layer (i = 0) holding the tail beyond ZIG_R.
# A draw picks a layer and a point in it from one 64-bit hash; 98.8 % of draws fall where
# the rectangle lies under the curve and cost one hash and a multiply (Box-Muller costs a
# log, a square root, a sine and a cosine per pair). The rest test the wedge with exp, or
# sample the tail with logs, using further hashes of the same draw: exact, not an
# approximation. Normal j of a (key, counter, stream) draws from its own hash chain.
ZIG_LAYERS = 128
ZIG_R = 3.442619855899
ZIG_V = 9.91256303526217e-3


def _ziggurat_tables():
    f = lambda x: math.exp(-0.5 * x * x)  # noqa: E731
    X = np.zeros(ZIG_LAYERS + 1)
    X[0], X[1] = ZIG_V / f(ZIG_R), ZIG_R
    for i in range(2, ZIG_LAYERS):
        X[i] = math.sqrt(-2.0 * math.log(ZIG_V / X[i - 1] + f(X[i - 1])))
    ratio = X[1:] / X[:-1]
    fx = np.exp(-0.5 * X * X)
    return X, ratio, fx


ZIG_X, ZIG_RATIO, ZIG_F = _ziggurat_tables()


@njit(inline="always", **JIT)
def _bits(hj, k):
    """The k-th 64-bit number of normal draw hj's chain (k = 0: hj itself)."""
    if k == 0:
        return hj
    return _mix(hj + np.uint64(k) * np.uint64(0x9E3779B97F4A7C15))


@njit(inline="always", **JIT)
def _u01(z):
    return (np.float64(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(inline="always", **JIT)
def normal_from(h, j):
    """The j-th standard normal of base hash h (ziggurat, see above)."""
    hj = _mix(h + np.uint64(j + 1) * np.uint64(0x8CB92BA72F3D8DD7))
    k = 0
    while True:
        z = _bits(hj, k)
        k += 1
        i = np.int64(z & np.uint64(ZIG_LAYERS - 1))
        u = 2.0 * _u01(z) - 1.0                         # (-1, 1)
        if abs(u) < ZIG_RATIO[i]:
            return u * ZIG_X[i]                         # inside: under the curve
        if i == 0:                                      # the tail beyond R (Marsaglia)
            while True:
                a = -math.log(_u01(_bits(hj, k))) / ZIG_R
                c = -math.log(_u01(_bits(hj, k + 1)))
                k += 2
                if c + c >= a * a:
                    return -(ZIG_R + a) if u < 0 else ZIG_R + a
        x = u * ZIG_X[i]                                # the wedge
        y = ZIG_F[i + 1] + _u01(_bits(hj, k)) * (ZIG_F[i] - ZIG_F[i + 1])
        k += 1
        if y < math.exp(-0.5 * x * x):
            return x


@njit(**JIT)
def fill_normals(key, counter, stream, z):
    """z[:] = the standard normals 0..len(z)-1 of (key, counter, stream)."""
    h = base_hash(key, counter, stream)
    for j in range(z.shape[0]):
        z[j] = normal_from(h, j)


@njit(parallel=False, **JIT)
def _normals(keys, counters, stream, out):
    for b in range(out.shape[0]):
        fill_normals(keys[b], counters[b], stream, out[b])


@njit(parallel=False, **JIT)
def _uniforms(keys, counters, stream, out):
    B, m = out.shape
    for b in range(B):
        for j in range(m):
            out[b, j] = _uniform(keys[b], counters[b], stream, j)


def normals(keys: np.ndarray, counters: np.ndarray, stream: int, m: int) -> np.ndarray:
    """Standard normals (B, m) of each system's (key, counter, stream)."""
    out = np.empty((keys.shape[0], m))
    _normals(keys, np.ascontiguousarray(counters, dtype=np.int64), int(stream), out)
    return out


def uniforms(keys: np.ndarray, counters: np.ndarray, stream: int, m: int) -> np.ndarray:
    """Uniforms in (0, 1), (B, m), of each system's (key, counter, stream)."""
    out = np.empty((keys.shape[0], m))
    _uniforms(keys, np.ascontiguousarray(counters, dtype=np.int64), int(stream), out)
    return out
