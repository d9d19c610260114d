"""The SB3 vector env of a training run: ``make_venv`` and its two wrappers.

``TimedVecEnv`` measures the env's share of the wall time; ``HeadingShaping`` is the
TRAINING-only reward shaping (evaluation uses the env's reward, unchanged).
"""

from __future__ import annotations

import time

import numpy as np

from slung_env.fields import global_quad_field, obs_field
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor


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


class HeadingShaping(VecEnvWrapper):
    """TRAINING-only reward shaping, read from the observations.

    * heading: the team reward is multiplied by ``exp(-w (1/n) sum_i (1 - cos psi_i))``,
      psi_i the heading (yaw) of quad i in the target frame, i.e. a cost term
      ``w (1 - cos psi)`` inside the env's ``exp(-c)``. The env leaves quad yaw free;
      the learnt policies let the quads (and the payload with them) drift in yaw by
      10 deg/s (85-150 deg after 10 s), reach yaws never seen in training, and their
      validation success collapsed (98% -> 0%). A relative-heading cost (quad vs
      payload) at w = 0.5 did not stop the common drift; w = 2 in the target frame
      worked on one seed of two, w = 5 (+ w_quad_rate 0.1) on both.
    * precision bonus: ``+ b exp(-|x0 - target|^2 / sigma^2)`` (sigma = 0.1 m, the
      success band), so the last centimetres pay: with the env's weights the learnt
      hover sat at 0.07-0.1 m, on the success threshold.
    """

    def __init__(self, venv, mode: str, n: int, weight: float, bonus: float = 0.0,
                 sigma: float = 0.1):
        super().__init__(venv)
        self.mode, self.n, self.weight = mode, n, float(weight)
        self.bonus, self.sigma = float(bonus), float(sigma)

    def reset(self):
        return self.venv.reset()

    def _cos_heading(self, o):
        """cos of each quad's heading (B, n): (R_i[0,0] + R_i[1,1]) / 2, R_i inertial."""
        o = np.asarray(o, dtype=np.float64)
        if self.mode == "shared":       # R0 and own R0^T R_i (row-major), by name
            R0 = obs_field(o, "attitude").reshape(-1, 3, 3)
            Rr = obs_field(o, "quad_attitude").reshape(-1, 3, 3)
            Ri = R0 @ Rr
            return (0.5 * (Ri[:, 0, 0] + Ri[:, 1, 1])).reshape(-1, self.n)
        Ri = global_quad_field(o, "attitude", self.n)          # (B, n, 9), row-major
        return 0.5 * (Ri[..., 0] + Ri[..., 4])

    def step_wait(self):
        obs, rew, dones, infos = self.venv.step_wait()
        o = obs
        ended = np.flatnonzero(dones)
        if ended.size:                   # the reward belongs to the final state
            o = obs.copy()
            for j in ended:
                o[j] = infos[j]["terminal_observation"]
        rew = rew.astype(np.float64)
        if self.weight > 0:
            cost = np.mean(1.0 - self._cos_heading(o), axis=1)
            factor = np.exp(-self.weight * cost)
            rew *= np.repeat(factor, self.n) if self.mode == "shared" else factor
        if self.bonus > 0:               # position error: the same slot in both modes
            e2 = np.sum(np.asarray(obs_field(o, "position_error"), dtype=np.float64) ** 2, axis=1)
            rew += self.bonus * np.exp(-e2 / self.sigma ** 2)
        return obs, rew.astype(np.float32), dones, infos


def make_venv(config, mode: str, num_systems: int, seed: int,
              heading_weight: float = 0.0, bonus: float = 0.0, sigma: float = 0.1):
    """SB3 vector env: SB3SharedVecEnv / SB3CentralVecEnv -> timing -> heading shaping
    -> VecMonitor. Returns ``(venv, timed, env)``: the outermost wrapper, the
    ``TimedVecEnv`` and the slung_env vector env itself."""
    from slung_env.vector import SB3CentralVecEnv, SB3MAPPOVecEnv, SB3SharedVecEnv

    cls = {"shared": SB3SharedVecEnv, "mappo": SB3MAPPOVecEnv}.get(mode, SB3CentralVecEnv)
    env = cls(num_systems, config)
    env.seed(seed)
    timed = TimedVecEnv(env)
    # mappo rows start with the quad's own observation: shaping reads them as "shared"
    shaping_mode = "central" if mode == "central" else "shared"
    inner = HeadingShaping(timed, shaping_mode, config.n, heading_weight, bonus, sigma) \
        if heading_weight > 0 or bonus > 0 else timed
    return VecMonitor(inner), timed, env
