"""The PPO settings per mode: data in ``hyperparams.json`` (package data), checked on load.

Only the learner's settings: the reward is the env's own (``EnvConfig.reward``); a
different one is an env config (``--set w_heading=2``), used for training and evaluation.

``hyperparams(mode)`` returns a fresh dict (``net_arch`` a tuple) that ``train`` then
overrides from the CLI. Why each number is what it is: docs/training.md, "Hyperparameters
and why".
"""

from __future__ import annotations

import copy
import functools
import json
from importlib import resources

#: The modes the tables must define (the CLI's --mode choices).
MODES = ("shared", "central", "mappo")
#: Keys every mode must set.
REQUIRED = ("num_envs", "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma",
            "gae_lambda", "clip_range", "ent_coef", "vf_coef", "max_grad_norm", "log_std_init",
            "net_arch", "activation", "norm_obs", "norm_reward", "total_timesteps")
#: Keys a mode may set (training reads them with these defaults when absent).
OPTIONAL = {"lr_schedule": "constant"}
CHOICES = {"activation": ("tanh", "relu"), "lr_schedule": ("linear", "constant")}
DATA_FILE = "hyperparams.json"


def validate(tables: dict) -> dict:
    """Raise ``ValueError`` unless ``tables`` is ``{mode: settings}`` for every mode in
    ``MODES`` with the required keys, no unknown ones and valid choices; return it."""
    if not isinstance(tables, dict) or set(tables) != set(MODES):
        got = sorted(tables) if isinstance(tables, dict) else type(tables).__name__
        raise ValueError(f"hyperparameters: expected the modes {list(MODES)}, got {got}")
    for mode, hp in tables.items():
        if not isinstance(hp, dict):
            raise ValueError(f"hyperparameters[{mode!r}]: expected an object")
        missing = [k for k in REQUIRED if k not in hp]
        unknown = [k for k in hp if k not in REQUIRED and k not in OPTIONAL]
        if missing or unknown:
            raise ValueError(f"hyperparameters[{mode!r}]: missing {missing}, unknown {unknown}")
        for k, allowed in CHOICES.items():
            if k in hp and hp[k] not in allowed:
                raise ValueError(f"hyperparameters[{mode!r}][{k!r}] must be one of {allowed}, "
                                 f"got {hp[k]!r}")
        if not (isinstance(hp["net_arch"], (list, tuple))
                and all(isinstance(x, int) and x > 0 for x in hp["net_arch"])):
            raise ValueError(f"hyperparameters[{mode!r}]['net_arch'] must be a list of "
                             f"positive ints, got {hp['net_arch']!r}")
    return tables


@functools.lru_cache(maxsize=None)
def load() -> dict:
    """The validated tables of the package's ``hyperparams.json`` (cached; do not mutate)."""
    text = resources.files(__package__).joinpath(DATA_FILE).read_text()
    return validate(json.loads(text))


def hyperparams(mode: str) -> dict:
    """A fresh copy of the PPO settings of ``mode`` (``net_arch`` as a tuple)."""
    tables = load()
    if mode not in tables:
        raise ValueError(f"unknown mode {mode!r}; known: {', '.join(tables)}")
    hp = copy.deepcopy(tables[mode])
    hp["net_arch"] = tuple(hp["net_arch"])
    return hp
