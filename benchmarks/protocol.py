"""The timing every speed benchmark runs at, unless told otherwise (one place).

The speed tables (``docs/benchmarks.md``, ``docs/vector.md``, ``docs/envs.md``) count env steps of **2 RK4 substeps of 5 ms** (100 Hz control): the
protocol of the speed targets and tables, so numbers stay comparable across
commits (``bench_vs_commit.py`` runs old trees whose default it was). The env's default
is 25 Hz control with 8 substeps of the same 5 ms: an env step then does 4x the physics
of a protocol step, and a simulated second has 4x fewer observations and rewards.
``--default-timing`` measures that default instead.
"""

from __future__ import annotations

#: The speed protocol's timing (``EnvConfig`` keywords): 100 Hz, 2 substeps of 5 ms.
SPEED_TIMING = {"control_hz": 100.0, "substeps": 2}


def add_timing_argument(ap) -> None:
    """``--default-timing``: time the env's default control rate, not ``SPEED_TIMING``."""
    ap.add_argument("--default-timing", action="store_true",
                    help="time the env's default timing (25 Hz, 8 substeps) instead of the "
                         "speed protocol's (100 Hz, 2 substeps of 5 ms)")


def timing(args=None) -> dict:
    """The ``EnvConfig`` keywords of the timing to measure (``{}``: the env's default)."""
    return {} if getattr(args, "default_timing", False) else dict(SPEED_TIMING)
