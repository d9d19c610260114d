"""Action maps: how a policy's action becomes the thrust and moments ``(f, M)`` of a quad.

One file per abstraction, each an ``ActionMap`` registered by name; ``action_mode`` in the
config picks one (``EnvConfig.actuation.action_mode``):

=============== ============================================================= ==========
name            action of one quad                                            module
=============== ============================================================= ==========
``normalized``  ``Box(-1, 1, (4,))``: thrust (-1 / 0 / +1 -> 0 N / hover     normalized
                share / capability) and moments as fractions of the limits
``physical``    ``(f, M1, M2, M3)`` in N and N m, clipped to the limits      physical
``ctbr``        ``Box(-1, 1, (4,))``: thrust as ``normalized``, body-rate     ctbr
                commands tracked by an onboard rate loop (physics rate)
``ctatt``       ``Box(-1, 1, (4,))``: thrust as ``normalized``, thrust-axis    ctatt
                tilt (world x, y) and yaw setpoints tracked by an onboard
                attitude loop over the ``ctbr`` rate loop
``rotor_thrusts`` ``Box(-1, 1, (4,))``: four rotor thrusts through an X-frame rotor_thrusts
                mixer (moment limits from the geometry)
=============== ============================================================= ==========

A new abstraction is one file with an ``ActionMap`` subclass plus one ``register_action_map``
line (here, or in the user's own code). The registry holds ``"module:Class"`` strings, so
listing the names imports nothing heavy.
"""

from __future__ import annotations

from ..registry import resolve

_REGISTRY = {
    "normalized": "slung_env.actions.normalized:NormalizedActions",
    "physical": "slung_env.actions.physical:PhysicalActions",
    "ctbr": "slung_env.actions.ctbr:CTBRActions",
    "ctatt": "slung_env.actions.ctatt:CTATTActions",
    "rotor_thrusts": "slung_env.actions.rotor_thrusts:RotorThrustActions",
}


def register_action_map(name: str, entry) -> None:
    """Register an ``ActionMap`` subclass (or a ``"module:Class"`` string, checked when first
    used) under ``name``, an identifier; anything else is refused by name."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"action map name must be an identifier string, got {name!r}")
    if isinstance(entry, str):
        module, sep, attr = entry.partition(":")
        if not (sep and module and attr.isidentifier()):
            raise ValueError(f"action map {name!r}: a string entry must be 'module:Class', "
                             f"got {entry!r}")
    else:
        _check(name, entry)
    _REGISTRY[name] = entry


def _check(name: str, cls) -> None:
    from .base import ActionMap

    if not (isinstance(cls, type) and issubclass(cls, ActionMap)):
        raise ValueError(f"action map {name!r} must be an ActionMap subclass, got {cls!r}")


def action_map_names() -> tuple:
    """The registered action-map names (values of ``action_mode``)."""
    return tuple(_REGISTRY)


def action_map_class(name: str):
    """The ``ActionMap`` class registered as ``name``."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"action_mode must be one of {action_map_names()}, got {name!r}")
    return resolve(_REGISTRY, name, _check)


def normalized_to_physical(action, config):
    """Normalized actions (..., n, 4) -> physical ``(f, M1, M2, M3)`` (N, N m), clipped,
    with the config's nominal limits."""
    from .base import convert

    return convert(action, config, "normalized")[0]


def physical_to_normalized(action, config):
    """Physical actions ``(f, M1, M2, M3)`` (..., n, 4) -> normalized, clipped to the box,
    with the config's nominal limits."""
    from .base import convert

    return convert(action, config, "physical")[1]


__all__ = ["action_map_class", "action_map_names", "normalized_to_physical",
           "physical_to_normalized", "register_action_map"]
