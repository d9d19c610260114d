"""The SB3 vector env of a training run: ``make_venv`` and its timing wrapper.

``TimedVecEnv`` measures the env's share of the wall time. Training uses the env's own
reward, unchanged (there is no training-only shaping).
"""

from __future__ import annotations

import time


from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor


class FrozenRunningMeanStd(RunningMeanStd):
    """Normalisation statistics that no longer update (``train.py --freeze-obs-norm``): a
    fine-tuned policy keeps seeing its inputs on the scale it was trained on, instead of
    the running mean drifting to the new dynamics' offsets under it."""

    def update(self, arr) -> None:
        pass


class TimedVecEnv(VecEnvWrapper):
    """Accumulates the wall time spent in the env's ``step_wait`` (and reset)."""

    def __init__(self, venv):
        super().__init__(venv)
        self.env_seconds = 0.0
        self.env_calls = 0

    def reset(self):
        t = time.perf_counter()
        obs = self.venv.reset()
        self.env_seconds += time.perf_counter() - t
        return obs

    def step_wait(self):
        t = time.perf_counter()
        out = self.venv.step_wait()
        self.env_seconds += time.perf_counter() - t
        self.env_calls += 1
        return out


def make_venv(config, mode: str, num_systems: int, seed: int, residual: dict | None = None,
              team_sizes=None):
    """SB3 vector env: SB3SharedVecEnv / SB3CentralVecEnv / SB3MAPPOVecEnv (shared over
    ``team_sizes``: ``SB3MixedTeamVecEnv``, ``num_systems`` per size) -> (with
    ``residual`` ``{"teacher": name, "scale": s}``: the residual actions,
    ``teacher.make_residual_venv``) -> timing -> VecMonitor. Returns ``(venv, timed,
    env)``: the outermost wrapper, the ``TimedVecEnv`` and the slung_env vector env
    itself."""
    from slung_env.envs.vector import SB3CentralVecEnv, SB3MAPPOVecEnv, SB3SharedVecEnv

    if team_sizes:
        from slung_env.envs.teams import SB3MixedTeamVecEnv

        env = SB3MixedTeamVecEnv(num_systems, config, team_sizes)
    else:
        cls = {"shared": SB3SharedVecEnv, "mappo": SB3MAPPOVecEnv}.get(mode, SB3CentralVecEnv)
        env = cls(num_systems, config)
    env.seed(seed)
    inner = env
    if residual:
        from .teacher import make_residual_venv, make_teacher

        inner = make_residual_venv(env, make_teacher(residual["teacher"], config),
                                   float(residual["scale"]))
    timed = TimedVecEnv(inner)
    return VecMonitor(timed), timed, env
