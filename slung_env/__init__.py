"""slung_env: n quadrotors carrying a rigid-body payload on rigid links, as RL environments."""

from .params import PayloadParams, QuadParams, SystemParams
from .dynamics import (SlungState, derivatives, energy, hover_state, hover_tensions,
                       hover_thrusts, quad_positions, step, tensions)

__all__ = ["PayloadParams", "QuadParams", "SystemParams", "SlungState", "derivatives",
           "energy", "hover_state", "hover_tensions", "hover_thrusts", "quad_positions",
           "step", "tensions"]
__version__ = "0.1.0"
