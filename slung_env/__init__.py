"""slung_env: n quadrotors carrying a rigid-body payload on rigid links, as RL environments.

Physics (``physics``: ``dynamics``, ``kernel``; layouts in ``fields``), parameters
(``params``), design (``design``), the tasks (``config``, ``actions``, ``tasks``), the
sim-to-real models (``realism``) and the adapters (``envs``): PettingZoo (``parallel_env``),
Gymnasium (``gym_env``) and batched vector envs (``vector``).

Names are imported lazily, so ``slung-size`` or ``import slung_env.params`` does not pay
for numba, torch or Stable-Baselines3.
"""

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "params": ("PayloadParams", "QuadParams", "SystemParams"),
    "physics.dynamics": ("SlungState", "derivatives", "energy", "hover_state", "hover_tensions",
                         "hover_thrusts", "quad_positions", "static_tensions", "step",
                         "tensions"),
    "config": ("EnvConfig",),
    "tasks": ("make_task", "register_task", "task_names"),
    "tasks.base": ("Task",),
    "tasks.hover": ("HoverTask",),
    "actions": ("normalized_to_physical", "physical_to_normalized", "register_action_map"),
    "envs.vector": ("SlungVecEnv", "SB3SharedVecEnv", "SB3CentralVecEnv", "SlungGymVectorEnv"),
    "envs.parallel_env": ("SlungParallelEnv", "raw_env", "env"),
    "envs.gym_env": ("SlungGymEnv",),
    "envs.teams": ("SB3MixedTeamVecEnv",),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE) + ["parallel_env", "register_envs"]

from .envs.registration import register_envs  # noqa: E402

register_envs()


def __getattr__(name):
    if name == "parallel_env":  # the factory function (the submodule of the same name is callable too)
        from .envs.parallel_env import parallel_env

        return parallel_env
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'slung_env' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
