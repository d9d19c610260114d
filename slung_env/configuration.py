"""Geometric hover layout of the attachment points (spec: configuration.md, section 1).

Points are in the payload body frame: origin at the payload centre of mass, e3 DOWN, so the
top face of a box of height Z is at ``z = -Z/2``. Lengths in metres.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

LAYOUTS = ("paper",)


def _check_n(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    return int(n)


def _check_dims(dims) -> tuple[float, float, float]:
    d = np.asarray(dims, dtype=np.float64)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise ValueError(f"dims must be three finite sizes > 0 (x, y, z) in metres, got {dims!r}")
    return float(d[0]), float(d[1]), float(d[2])


def _check_layout(layout: str) -> str:
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    return layout


def attachment_points(n: int, dims: Sequence[float], layout: str = "paper") -> np.ndarray:
    """Attachment points ``rho`` (n, 3) of the hover layout on the payload's top face.

    ``dims = (W, H, Z)`` are the payload box's x, y, z sizes (m). ``layout="paper"`` is the
    seed paper's regular polygon (spec section 1): n = 1 at the centre; n = 3 with
    circumradius ``min(W, H) / 2 / cos(ang/2)`` and vertices ``(r sin t, r cos t)``; any
    other n with circumradius ``min(W, H) / 2`` and vertices ``(r cos t, r sin t)``, where
    ``ang = (n - 2) pi / n`` and ``t_k = -ang/2 + 2 pi k / n``.
    """
    n = _check_n(n)
    W, H, Z = _check_dims(dims)
    _check_layout(layout)
    rho = np.zeros((n, 3))
    rho[:, 2] = -Z / 2.0
    if n == 1:
        return rho
    ang = (n - 2) * math.pi / n
    theta = -ang / 2.0 + np.arange(n) * 2.0 * math.pi / n
    if n == 3:
        r = min(W, H) / 2.0 / math.cos(ang / 2.0)
        rho[:, 0], rho[:, 1] = r * np.sin(theta), r * np.cos(theta)
    else:
        r = min(W, H) / 2.0
        rho[:, 0], rho[:, 1] = r * np.cos(theta), r * np.sin(theta)
    return rho


def side_length(n: int, dims: Sequence[float], layout: str = "paper") -> float:
    """Distance (m) between adjacent attachment points of the layout (0 for n = 1)."""
    rho = attachment_points(n, dims, layout)
    if n == 1:
        return 0.0
    return float(np.linalg.norm(rho[1, :2] - rho[0, :2]))
