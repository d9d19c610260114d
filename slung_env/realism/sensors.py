"""Sensor models: what the policy (observation) and the baselines (``task.S_measured``)
see instead of the true state, when ``realism`` switches them on.

A measurement is a packed state (``slung_env.fields`` layout) built from the true one,
per group (std ``noise_<group>``, per-episode constant bias of std ``bias_<group>``):

============ ======================================== ===================================
group        fields                                   model
============ ======================================== ===================================
position     payload ``x0``                           ``x0 + b + n``
velocity     payload ``v0``                           ``v0 + b + n``
attitude     ``R0``, every ``R_i``                    ``R exp(hat(b + n))`` (body frame)
rate         ``Omega0``, every ``Omega_i``            ``Omega + b + n``
link         every ``q_i``                            ``exp(hat(b + n)) q_i`` (inertial)
link_rate    every ``omega_i``                        ``omega + b + n``, then made
                                                      perpendicular to the measured q_i
============ ======================================== ===================================

Each group with a zero noise and zero bias is copied exactly (so with everything zero the
measurement IS the state, bit for bit). Noise: counter-based normals (stream ``SENSOR``,
counter = control step since reset; ``disturbances.noise``), biases drawn at reset from
the system's realism stream. The quad positions and velocities in the observation follow
from the measured state (``realism.kernels.sense_rows``), so every field is consistent.

**Latency** of k control steps (``obs_latency``): the observation after step t is built
from the measurement of step t - k. First-step behaviour: at reset the whole delay line
is filled with the reset's measurement, so the first k observations after a reset repeat
the reset's observation (``obs[t] = obs[0]`` for t <= k, then ``obs[t] = obs'[t - k]``
where ``obs'`` is the undelayed stream). The last-action part of the observation is not
delayed (the policy knows what it sent). The global state is built from the same
measurement (the critic sees what the actors see).
"""

from __future__ import annotations

import numpy as np

from .disturbances import noise

GROUPS = ("position", "velocity", "attitude", "rate", "link", "link_rate")


def noise_dim(n: int) -> int:
    """Normals per measurement: 12 payload + 12 per quad."""
    return 12 + 12 * n


def _sigmas(rc) -> dict:
    return {g: (getattr(rc, f"noise_{g}"), getattr(rc, f"bias_{g}")) for g in GROUPS}


def draw_biases(keys: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The constant biases (k, 12 + 12 n) of the systems with episode keys ``keys``:
    normals of (key, 0, ``noise.BIAS``) scaled by ``bias_<group>`` (``scale``:
    ``bias_scale(rc, n)``)."""
    return noise.normals(keys, np.zeros(len(keys), dtype=np.int64), noise.BIAS,
                         scale.shape[0]) * scale


def bias_scale(rc, n: int) -> np.ndarray:
    """The bias std of every measured component (12 + 12 n)."""
    sig = _sigmas(rc)
    scale = np.empty(noise_dim(n))
    payload = ("position", "velocity", "attitude", "rate")
    for k, g in enumerate(payload):
        scale[3 * k:3 * k + 3] = sig[g][1]
    per = ("link", "link_rate", "attitude", "rate")
    for i in range(n):
        for k, g in enumerate(per):
            scale[12 + 12 * i + 3 * k:12 + 12 * i + 3 * k + 3] = sig[g][1]
    return scale


class DelayLine:
    """k-step delay of measured states (B, D): the ring ``buf`` (k + 1, B, D) that the
    compiled measurement (``realism.kernels.sense_rows``) writes the newest into and reads
    the delayed from."""

    def __init__(self, k: int, B: int, D: int):
        self.k = int(k)
        self.buf = np.zeros((self.k + 1, B, D))
