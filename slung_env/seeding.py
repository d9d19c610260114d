"""Checks of the public ``seed`` arguments (task and vector-env resets, SB3 ``seed()``,
``SlungVecEnv(seed=)``, ``train.py --seed``).

A seed is what ``numpy.random.default_rng`` takes: None, an integer >= 0, a sequence of
them, a ``SeedSequence`` or a ``BitGenerator`` / ``Generator``. A bool is refused (numpy
reads ``True`` as 1; here it is taken for a mistake). A *base* seed, from which
consecutive seeds ``s + k`` are made, must be None or an integer >= 0.

Every check raises a ``ValueError`` naming the argument before any generator changes, so
a refused reset leaves every system's stream as it was.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: What a seed may be, for the error messages.
SEED_RULE = ("None, an integer >= 0, a sequence of integers >= 0 or a numpy SeedSequence / "
             "Generator")


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def check_base_seed(seed, name: str = "seed") -> int | None:
    """``seed`` as an int (or None) where consecutive seeds ``seed + k`` are derived from
    it; ``ValueError`` naming ``name`` unless it is None or an integer >= 0."""
    if seed is None:
        return None
    if not _is_int(seed) or int(seed) < 0:
        raise ValueError(f"{name} must be None or an integer >= 0, got {seed!r}")
    return int(seed)


def generator(seed, name: str = "seed") -> np.random.Generator:
    """``numpy.random.default_rng(seed)``, with a ``ValueError`` naming ``name`` (and the
    accepted forms) for a seed numpy refuses or a bool."""
    if isinstance(seed, (bool, np.bool_)):
        raise ValueError(f"{name} must be {SEED_RULE}, got {seed!r}")
    try:
        return np.random.default_rng(seed)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name} must be {SEED_RULE}, got {seed!r} ({exc})") from None


def generators(seeds: Sequence, count: int, name: str = "seeds") -> list:
    """One fresh generator per entry of ``seeds`` (None where the entry is None: that
    stream is kept), all checked before any is used; ``ValueError`` where ``seeds`` does
    not hold ``count`` entries or an entry is not a seed (named ``name[i]``)."""
    if isinstance(seeds, (str, bytes)) or not isinstance(seeds, (Sequence, np.ndarray)):
        raise ValueError(f"{name} must be a sequence of {count} seeds, got {seeds!r}")
    if len(seeds) != count:
        raise ValueError(f"{name} must hold {count} seeds (one per reset system), "
                         f"got {len(seeds)}")
    return [None if s is None else generator(s, f"{name}[{i}]") for i, s in enumerate(seeds)]


__all__ = ["SEED_RULE", "check_base_seed", "generator", "generators"]
