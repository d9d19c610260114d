"""Tasks (scenarios) over the one batched core, registered by name.

A task is one file: a ``Task`` subclass (``slung_env.tasks.base``, the template with its
hooks) plus one registration, here or in user code::

    from slung_env.tasks import register_task
    register_task("my_task", "my_package.my_task:MyTask")     # or the class itself

Then every constructor takes ``task="my_task"``: ``parallel_env``, ``env``,
``gymnasium.make("SlungPayload-v0", task=...)``, ``SlungVecEnv``, the SB3 VecEnvs, the
Gymnasium ``VectorEnv``, ``evaluation.evaluate`` and ``train.py --task``. The registry holds
``"module:Class"`` strings, so ``task_names()`` imports nothing.

================ =================================================================
name             scenario
================ =================================================================
``hover``        hold the payload at ``config.target`` from a perturbed hover
``engine_out``   hover while one quad fails mid-flight (dead weight, release, partial)
``track``        the payload follows a moving reference (circle, figure-eight, random)
================ =================================================================
"""

from __future__ import annotations

import importlib

_REGISTRY: dict = {
    "hover": "slung_env.tasks.hover:HoverTask",
    "engine_out": "slung_env.tasks.engine_out:EngineOutTask",
    "track": "slung_env.tasks.track:TrackTask",
}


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
    from .base import Task

    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise ValueError(f"task {name!r} must be a Task subclass, got {cls!r}")
    cls.name = name


def task_names() -> tuple:
    """The registered task names."""
    return tuple(_REGISTRY)


def task_class(name: str):
    """The ``Task`` subclass registered as ``name``."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise KeyError(f"unknown task {name!r}; registered: {list(task_names())}")
    entry = _REGISTRY[name]
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        entry = getattr(importlib.import_module(module), attr)
        _check(name, entry)
        _REGISTRY[name] = entry
    return entry


def make_task(config=None, num_envs: int = 1, **config_kwargs):
    """The task of ``config`` (an ``EnvConfig``, a dict or None, plus flat keywords, e.g.
    ``make_task(task="hover", n=4)``) over ``num_envs`` systems."""
    from ..config import EnvConfig

    cfg = EnvConfig.make(config, **config_kwargs)
    return task_class(cfg.task)(cfg, num_envs)


__all__ = ["make_task", "register_task", "task_class", "task_names"]
