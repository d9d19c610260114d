"""PPO training of the slung-payload policies: the library behind ``train.py``.

One job per module, imported lazily (``import agents.training`` loads none of them, and
torch / Stable-Baselines3 are imported only by the code that trains or loads a model).
The names below are re-exported lazily (``from agents.training import train``); the
settings table is ``agents.training.hyperparams.hyperparams(mode)``.

* ``hyperparams``  the PPO settings per mode (data: ``hyperparams.json``);
* ``gate``         ``equilibrium_gate`` / ``GateError``: refuse systems not in hover equilibrium;
* ``config_io``    the run's ``EnvConfig`` from --config / flags, JSON outputs;
* ``wrappers``     ``make_venv``, ``TimedVecEnv`` (the env's share of the wall time);
* ``callbacks``    ``TrainingMonitor`` (timing, validation, curriculum, time limit);
* ``run``          ``train(args)``;
* ``evaluate``     ``evaluate_all`` (PPO + ``agents.registry`` baselines), ``run_eval``, plots, GIF;
* ``export``       ``export_run``: ship a run's policy;
* ``flags``        the table of the command line's flags (kind, range, meaning) and their checks;
* ``files``        atomic writes (temporary file, then rename);
* ``cli``          ``main(argv)``: the ``train.py`` command line.
"""

import importlib

_EXPORTS = {
    "GateError": "gate", "equilibrium_gate": "gate", "TASK_HOVER_TOL": "gate",
    "build_config": "config_io", "load_config_file": "config_io",
    "scaled_perturbations": "config_io",
    "make_venv": "wrappers", "TimedVecEnv": "wrappers",
    "TrainingMonitor": "callbacks",
    "train": "run", "latest_checkpoint": "run",
    "evaluate_all": "evaluate", "run_eval": "evaluate", "record_gif": "evaluate",
    "plot_learning_curve": "evaluate", "VALIDATION_SEED": "evaluate",
    "export_run": "export",
    "main": "cli",
}
__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
