"""slung_env: n quadrotors carrying a rigid-body payload on rigid links, as RL environments.

Physics (``dynamics``, ``kernel``), parameters (``params``), layout and sizing
(``configuration``), the task (``config``, ``task``) and its adapters: PettingZoo
(``parallel_env``), Gymnasium (``gym_env``) and batched vector envs (``vector``).
"""

from .params import PayloadParams, QuadParams, SystemParams
from .dynamics import (SlungState, derivatives, energy, hover_state, hover_tensions,
                       hover_thrusts, quad_positions, step, tensions)
from .config import EnvConfig
from .task import HoverTask, normalized_to_physical, physical_to_normalized
from .vector import SB3CentralVecEnv, SB3SharedVecEnv, SlungVecEnv

__all__ = ["PayloadParams", "QuadParams", "SystemParams", "SlungState", "derivatives",
           "energy", "hover_state", "hover_tensions", "hover_thrusts", "quad_positions",
           "step", "tensions", "EnvConfig", "HoverTask", "normalized_to_physical",
           "physical_to_normalized", "SlungVecEnv", "SB3SharedVecEnv", "SB3CentralVecEnv"]
__version__ = "0.1.0"
