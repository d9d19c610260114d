#!/usr/bin/env python
"""Train and evaluate PPO policies for the slung-payload hover task.

Train (the defaults: n = 3, the central policy, ~2 min; 95 % success within the first
minute on 2 cores; ``--mode shared`` for parameter sharing)::

    python train.py [--mode central|shared|mappo] [--max-minutes M] [--n-quads 3] [--total-timesteps N]
                    [--num-envs B] [--seed S] [--out DIR] [--device cpu|auto] [--resume]
                    [--config FILE] [--control-hz HZ] [--episode-seconds T]
                    [--perturb-scale X] [--curriculum FRAC] [--set FIELD=VALUE ...]
                    [--teacher geometric [--teacher-steps N] [--teacher-iterations K]
                     [--teacher-epochs E] [--value-warmup W] | [--residual-scale S]]

(``--teacher``: DAgger from the geometric controller, then PPO from the clone; with
``--residual-scale`` a residual policy on it instead: ``agents/training/teacher.py``,
docs/training.md.)

Evaluate a run directory (PPO + every baseline in ``agents/registry.py``)::

    python train.py eval DIR [--episodes 100] [--seed 10000] [--json PATH]
                         [--task NAME] [--preset realistic] [--set FIELD=VALUE ...]

(``--set`` as in training, e.g. ``--set failure_mode=release``; a change of the policy's
observation or action size is refused; any changed config's results go to their own
``DIR/eval_<task>_<FIELD>=<VALUE>_seed<S>_episodes<N>.json``, never ``eval.json``.)

Ship a run's policy (slim model.zip without optimizer, stats, config, eval)::

    python train.py export RUN_DIR agents/pretrained/<name>

Every flag is checked against its documented range before any work starts
(``agents/training/flags.py``, one table; ``--help`` shows the ranges): a bad value exits
with status 2 and a message naming the flag. ``export`` never writes over its source,
and ``eval`` refuses a run directory that lacks a file its policy needs.

Before training, the constant-thrust hover equilibrium of the configured system is checked
(``agents.constant_thrust.hover_check`` on the physics, and a ``ConstantThrustPolicy``
rollout in a ``HoverTask`` from ``reset(perturb=False)``, which checks the action mapping
too); training is refused (exit status 2) if it does not hold or the config is invalid.

The output directory holds ``model.zip``, ``vecnormalize.pkl``, ``config.json``,
``eval.json``, ``eval_log.json`` (periodic validation), ``progress.csv`` (SB3 logger),
``learning_curve.png``, ``episode.gif``, ``throughput.json``, ``best/`` and
``checkpoints/``. ``--total-timesteps`` counts SB3 timesteps: one per sub-env step, i.e.
n per system step with parameter sharing, 1 per system step in central mode.

The code is the package ``agents.training`` (this script is its command line,
``agents.training.cli.main``, which sets the thread environment before numpy / numba /
torch are imported); the PPO settings are ``agents/training/hyperparams.json``.
"""

import sys

from agents.training.cli import main

if __name__ == "__main__":
    sys.exit(main())
