"""The RLModule of ``slung_env.integrations.rllib.ppo_config`` (extra ``rllib``): RLlib's
default PPO torch module, started at the policy initialisation its model config asks for.

The initialisation happens in the module's own ``setup``, so every process that builds the
module (the learner and each remote env runner) starts from it. Applying it to the
learner's copy after the build and sending the weights on does not reach every runner:
RLlib's ``sync_weights`` drops a ``set_state`` call to a runner that still has one in
flight (``max_requests_in_flight_per_env_runner``, 1 by default), and the build itself
leaves one in flight (its first weight broadcast, fired without waiting). A runner that
was slow to take that first one then kept RLlib's default log std 0 and output layer and
sampled with another policy than the learner's.

Model config keys (beside RLlib's ``DefaultModelConfig`` fields):

* ``LOG_STD_INIT``: a number starts the free log std (``free_log_std``) there, as SB3's
  ``log_std_init``; None keeps RLlib's 0;
* ``PI_OUTPUT_GAIN``: a number makes the policy's output layer orthogonal of that gain with
  a zero bias (SB3's policy head: 0.01); None keeps RLlib's initialisation.

This module imports ray: import it only where the extra is installed.
"""

from __future__ import annotations

import torch
from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule

LOG_STD_INIT = "slung_log_std_init"
PI_OUTPUT_GAIN = "slung_pi_output_gain"


def init_pi_head(pi: torch.nn.Module, log_std: float | None = None,
                 output_gain: float | None = None) -> None:
    """Set the policy head ``pi``'s free log std to ``log_std`` and / or its output layer
    to orthogonal of gain ``output_gain`` with zero bias (None: left as built)."""
    with torch.no_grad():
        if log_std is not None:
            found = [p for name, p in pi.named_parameters() if name.endswith("log_std")]
            if not found:
                raise ValueError(f"model config {LOG_STD_INIT}={log_std}: the policy head has "
                                 "no free log std (set free_log_std=True)")
            for p in found:
                p.fill_(float(log_std))
        if output_gain is not None:
            last = [m for m in pi.modules() if isinstance(m, torch.nn.Linear)][-1]
            torch.nn.init.orthogonal_(last.weight, gain=float(output_gain))
            torch.nn.init.zeros_(last.bias)


class SlungPPOTorchRLModule(DefaultPPOTorchRLModule):
    """``DefaultPPOTorchRLModule`` whose ``setup`` applies the model config's
    ``LOG_STD_INIT`` and ``PI_OUTPUT_GAIN`` (see the module docstring)."""

    def setup(self):
        super().setup()
        cfg = self.model_config or {}
        init_pi_head(self.pi, cfg.get(LOG_STD_INIT), cfg.get(PI_OUTPUT_GAIN))


__all__ = ["LOG_STD_INIT", "PI_OUTPUT_GAIN", "SlungPPOTorchRLModule", "init_pi_head"]
