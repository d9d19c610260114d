"""How many examples a property test draws: its full count ``n`` under the ``thorough``
Hypothesis profile (``make test-all`` sets ``HYPOTHESIS_PROFILE=thorough``), a fifth of it
(at least 5) in the unit suite (``make test``), so the quick suite still exercises every
property and the full one searches as far as before."""

import os

from hypothesis import settings

settings.register_profile("unit", deadline=None)
settings.register_profile("thorough", deadline=None)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "unit")
settings.load_profile(PROFILE)


def examples(n: int) -> int:
    """``n`` under the ``thorough`` profile, else ``max(5, n // 5)``."""
    return n if PROFILE == "thorough" else max(5, n // 5)
