"""Disturbance models (``slung_env.realism`` runs them when switched on in ``realism``):

* ``wind``: mean wind plus Dryden turbulence (MIL-HDBK-1797), seeded per system, stepped
  at the physics rate;
* ``drag``: box drag on the payload (face areas from ``dims``, a drag coefficient) and
  linear rotor drag per quad; wind acts through them;
* impulsive pushes on the payload (``slung_env.realism``: Poisson arrivals at
  ``push_rate``, impulse ``push_impulse`` in a uniformly random direction, delivered as a
  constant force over one control period);
* ``noise``: the counter-based per-system random streams they draw from.
"""

from .drag import face_areas
from .wind import Dryden

__all__ = ["Dryden", "face_areas"]
