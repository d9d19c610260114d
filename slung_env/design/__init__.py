"""Hover configuration and swarm sizing (spec: ``shared/spec/configuration.md``).

Units: SI throughout. Forces in newtons (N), lengths in metres (m), masses in kilograms
(kg), gravity in m/s^2. ``thrust`` always means the *capability* of one quadrotor (its
maximum total thrust), never its hover thrust.

Frames: attachment points ``rho`` are in the payload body frame: origin at the payload
centre of mass, x along the box's W side, y along its H side, **e3 pointing DOWN**, so the
top face of a box ``dims = (W, H, Z)`` is at ``z = -Z/2`` and a quad hovering on a vertical
link of length l sits at ``rho_i - l e3``.

Modules
-------
``layouts``: ``attachment_points``, ``side_length``, ``link_directions``, ``fit_tilt``
    The hover layouts: ``"paper"`` (spec section 1, the default) and ``"max_spread"`` (the
    largest centred regular polygon, over rotations, inside the top face; section 3); links
    tilted outward and the least tilt at which n quads fit (``docs/tilted_links.md``).
``sizing``: ``size_swarm``
    The seed paper's count rules made exact (section 2) -> ``SizingResult``, which also
    carries the least thrust that really gives "ok" and an engine-out verdict.
``engine_out``: ``engine_out``
    Does a static hover survive the loss of any one quad (section 3)? One LP per failure.
``plots``: ``plot_sizing``
    The layout figure.
``cli``: ``main``
    The ``slung-size`` command line (``python -m slung_env.design --help``).

Names are imported lazily, so ``import slung_env.design.layouts`` (which ``params`` does)
costs numpy only, and nothing here imports ``params`` until sizing is used. The function
``engine_out`` shares its name with its module, which is what ``slung_env.design.engine_out``
is: call ``slung_env.design.engine_out.engine_out`` (or import it from there).
"""

import importlib

_EXPORTS = {
    "layouts": ("LAYOUTS", "attachment_points", "check_link_tilt", "fit_tilt",
                "link_directions", "quad_polygon_side", "side_length"),
    "sizing": ("MAX_COUNT", "RADIUS_DIVISOR", "SCENARIOS", "THRUST_MARGIN", "SizingResult",
               "n_min_count", "n_safety_count", "round_half_up", "size_swarm", "thrust_need"),
    "engine_out": ("EngineOutResult", "FailureCase"),
    "plots": ("plot_sizing",),
    "cli": ("main",),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name):
    if name in _EXPORTS:  # a submodule, e.g. slung_env.design.engine_out
        return importlib.import_module(f".{name}", __name__)
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'slung_env.design' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
