"""Number checks and rounding shared by the design modules (sizing, engine out, figure, CLI)."""

from __future__ import annotations

import math
import numbers


def _check_number(name: str, value, unit: str, minimum: float = 0.0,
                  inclusive: bool = False) -> float:
    """A finite real number > minimum (>= with ``inclusive``), else ValueError naming it."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    x = float(value) if ok else math.nan
    if not math.isfinite(x) or (x < minimum if inclusive else x <= minimum):
        bound = f"{'>=' if inclusive else '>'} {minimum:g}"
        raise ValueError(f"{name} must be a finite number {bound} ({unit}), got {value!r}")
    return x


def _ceil_to(x: float, decimals: int) -> float:
    """``x`` rounded UP to ``decimals`` places (a printed minimum stays sufficient)."""
    s = 10.0 ** decimals
    c = math.ceil(x * s) / s
    while c < x:  # the product x * s may have rounded down onto an integer
        c = (round(c * s) + 1) / s
    return c
