"""Sim-to-real models for any task (the ``realism`` config group; all off by default).

``pipeline`` is the per-step order of the models and the ``Realism`` object a ``Task``
builds when a model is on; ``kernels`` holds its compiled row passes. The models, one
module each: ``disturbances`` (wind, Dryden turbulence, drag, pushes), ``randomization``
(domain randomisation at reset), ``sensors`` (noise, bias, latency) and ``actuators``
(motor lag, command delay).
"""

from .pipeline import Realism, true_params

__all__ = ["Realism", "true_params"]
