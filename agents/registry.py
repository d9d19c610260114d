"""The baselines every evaluation compares against, by name (``train.py eval``).

``BASELINES`` maps a baseline's name (its ``Policy.name``, the key of its results in
``eval.json``) to a factory ``config -> Policy``; the factories import their module only
when called. Add a baseline here to have it evaluated.
"""

from __future__ import annotations


def _constant_thrust(config):
    from .constant_thrust import ConstantThrustPolicy

    return ConstantThrustPolicy()          # the task's own parameters are used on an env


def _geometric(config):
    from .geometric import GeometricController

    return GeometricController(config)     # picks the gains that fit the config (realism)


#: name -> factory(config) -> Policy
BASELINES = {
    "constant_thrust": _constant_thrust,
    "geometric": _geometric,
}


def baseline_names() -> tuple:
    """The registered baseline names, in evaluation order."""
    return tuple(BASELINES)


def make_baseline(name: str, config):
    """The baseline ``name`` built for ``config`` (an ``EnvConfig``)."""
    try:
        factory = BASELINES[name]
    except KeyError:
        raise ValueError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}") from None
    return factory(config)
