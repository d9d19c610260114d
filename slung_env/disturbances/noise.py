"""Counter-based random numbers for the realism models: one stream per system, seeded.

Every system gets a 64-bit ``key`` per episode (drawn at reset from a child of its own
seed sequence, ``slung_env.realism``), and a model asks for the normals of (key,
counter, stream): ``counter`` is the physics substep (or control step) since reset,
``stream`` names the model. The numbers depend on nothing else (not on the batch, nor on
the other systems, nor on partial resets), so a seeded system repeats exactly. The hash
is splitmix64; normals by Box-Muller.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = dict(cache=True, fastmath={"contract"}, error_model="numpy")

#: stream ids of the models
WIND, PUSH, SENSOR = 1, 2, 3


@njit(**_JIT)
def _mix(z):
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(**_JIT)
def base_hash(key, counter, stream):
    """The hash of (key, counter, stream) that a draw's numbers derive from."""
    return _mix(key ^ _mix(np.uint64(counter) * np.uint64(0x9E3779B97F4A7C15)
                           + np.uint64(stream) * np.uint64(0xD1B54A32D192ED03)))


@njit(**_JIT)
def uniform_from(h, j):
    """The j-th uniform in (0, 1) of base hash h."""
    z = _mix(h + np.uint64(j + 1) * np.uint64(0x8CB92BA72F3D8DD7))
    return (np.float64(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(**_JIT)
def _uniform(key, counter, stream, j):
    return uniform_from(base_hash(key, counter, stream), j)


@njit(**_JIT)
def fill_normals(key, counter, stream, z):
    """z[:] = the normals 0..len(z)-1 of (key, counter, stream) (Box-Muller pairs)."""
    h = base_hash(key, counter, stream)
    m = z.shape[0]
    for j in range(0, m, 2):
        u1 = uniform_from(h, j)
        u2 = uniform_from(h, j + 1)
        r = math.sqrt(-2.0 * math.log(u1))
        z[j] = r * math.cos(2.0 * math.pi * u2)
        if j + 1 < m:
            z[j + 1] = r * math.sin(2.0 * math.pi * u2)


@njit(parallel=False, **_JIT)
def _normals(keys, counters, stream, out):
    for b in range(out.shape[0]):
        fill_normals(keys[b], counters[b], stream, out[b])


@njit(parallel=False, **_JIT)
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
