"""Episode lengths in control steps, whatever the default control rate."""

from slung_env import EnvConfig

#: The default control rate (Hz) the tests' short episodes are counted in.
HZ = EnvConfig().control_hz


def seconds(steps: int) -> float:
    """``episode_seconds`` for an episode of ``steps`` control steps at the default rate."""
    return steps / HZ
