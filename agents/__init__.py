"""Policies for the slung-payload environments: baselines and controllers.

Imports are lazy so ``python -m agents.<module>`` runs cleanly.
"""

import importlib

_EXPORTS = {"Policy": "base", "ConstantThrustPolicy": "constant_thrust",
            "GeometricController": "geometric", "GeometricGains": "geometric",
            "hover_check": "constant_thrust"}
__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
