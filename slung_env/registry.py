"""The task registry: task names to ``Task`` subclasses (``slung_env.tasks.base``).

An entry is a class or a ``"module:Class"`` string, imported on its first lookup, so
``task_names()`` imports nothing. ``EnvConfig`` looks its task up here (for the task's
config groups: ``Reward``, ``Options``, ``default_groups()``), and so do the task layer and
the adapters (``slung_env.tasks`` re-exports these functions). The registry imports no
task: it sits below the config, which sits below the tasks.
"""

from __future__ import annotations

import importlib

_REGISTRY: dict = {
    "hover": "slung_env.tasks.hover:HoverTask",
    "engine_out": "slung_env.tasks.engine_out:EngineOutTask",
    "track": "slung_env.tasks.track:TrackTask",
}

#: What a registered class provides (the config reads the first three; ``Task`` has all).
_TASK_API = ("Options", "Reward", "default_groups", "REASONS", "REWARD_TERMS",
             "observation_dim", "sample_state", "observe", "compute_reward", "terminate")


def register_task(name: str, entry=None):
    """Register a ``Task`` subclass (or a ``"module:Class"`` string) as ``name``; sets the
    class's ``name``. Usable as a decorator: ``@register_task("name")``."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"task name must be an identifier string, got {name!r}")
    if entry is None:
        def deco(cls):
            register_task(name, cls)
            return cls
        return deco
    if not isinstance(entry, str):
        _check(name, entry)
    _REGISTRY[name] = entry
    return entry


def _check(name, cls):
    if not (isinstance(cls, type) and all(hasattr(cls, a) for a in _TASK_API)):
        raise ValueError(f"task {name!r} must be a Task subclass, got {cls!r}")
    cls.name = name


def task_names() -> tuple:
    """The registered task names."""
    return tuple(_REGISTRY)


def task_class(name: str):
    """The ``Task`` subclass registered as ``name``."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise KeyError(f"unknown task {name!r}; registered: {list(task_names())}")
    return resolve(_REGISTRY, name, _check)


def resolve(registry: dict, name: str, check):
    """The class registered as ``name`` in ``registry`` (a name -> class or ``"module:Class"``
    table, this one or the action maps'): a string is imported, passed to ``check(name,
    cls)`` and kept in its place on first use."""
    entry = registry[name]
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        entry = getattr(importlib.import_module(module), attr)
        check(name, entry)
        registry[name] = entry
    return entry


__all__ = ["register_task", "task_class", "task_names"]
