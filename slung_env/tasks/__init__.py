"""Tasks (scenarios) over the one batched core, registered by name.

A task is one file: a ``Task`` subclass (``slung_env.tasks.base``, the template with its
hooks) plus one registration, here or in user code::

    from slung_env.tasks import register_task
    register_task("my_task", "my_package.my_task:MyTask")     # or the class itself

Then every constructor takes ``task="my_task"``: ``parallel_env``, ``env``,
``gymnasium.make("SlungPayload-v0", task=...)``, ``SlungVecEnv``, the SB3 VecEnvs, the
Gymnasium ``VectorEnv``, ``evaluation.evaluate`` and ``train.py --task``. The registry
(``slung_env.registry``, re-exported here) holds ``"module:Class"`` strings, so
``task_names()`` imports nothing.

================ =================================================================
name             scenario
================ =================================================================
``hover``        hold the payload at ``config.target`` from a perturbed hover
``engine_out``   hover while one quad fails mid-flight (dead weight, release, partial)
``track``        the payload follows a moving reference (circle, figure-eight, random)
================ =================================================================
"""

from __future__ import annotations

from ..config import EnvConfig
from ..registry import register_task, task_class, task_names


def make_task(config=None, num_envs: int = 1, **config_kwargs):
    """The task of ``config`` (an ``EnvConfig``, a dict or None, plus flat keywords, e.g.
    ``make_task(task="hover", n=4)``) over ``num_envs`` systems."""
    cfg = EnvConfig.make(config, **config_kwargs)
    return task_class(cfg.task)(cfg, num_envs)


__all__ = ["make_task", "register_task", "task_class", "task_names"]
