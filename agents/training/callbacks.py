"""``TrainingMonitor``: the one SB3 callback of a training run (timing, periodic
validation and the best model, the perturbation curriculum, the wall-time limit)."""

from __future__ import annotations

import os
import time

from stable_baselines3.common.callbacks import BaseCallback

from agents.ppo import ObsNormalizer, PPOPolicy
from slung_env.evaluation import evaluate

from .config_io import write_json
from .evaluate import VALIDATION_SEED

#: The validation success whose first crossing ``TrainingMonitor`` reports ("time to 95 %").
TIME_TO_SUCCESS = 0.95


class CheckpointSaver(BaseCallback):
    """Saves a crash-safe checkpoint (``agents.training.checkpoints``) once every
    ``every`` timesteps, at the start of a rollout (so the PPO update of the samples counted
    so far is in it), at the end of training, and right away when ``interrupt.set``
    (SIGINT), stopping the run then. ``env`` is the slung_env vector env (its streams are
    saved); ``last`` is the last checkpoint written."""

    def __init__(self, out: str, env, every: int, interrupt=None):
        super().__init__()
        self.out, self.env, self.every, self.interrupt = out, env, max(1, int(every)), interrupt
        self.last = None
        self._next = None

    def _on_training_start(self):
        self._next = (self.num_timesteps // self.every + 1) * self.every

    def _save(self):
        from . import checkpoints

        self.last = checkpoints.save(self.out, self.model, self.env)

    def _on_step(self) -> bool:
        if self.interrupt is not None and self.interrupt.set:
            self._save()
            return False
        return True

    def _on_rollout_start(self):
        if self.num_timesteps >= self._next:
            self._save()
            self._next = (self.num_timesteps // self.every + 1) * self.every

    def _on_training_end(self):
        if self.interrupt is None or not self.interrupt.set:
            self._save()


class TrainingMonitor(BaseCallback):
    """Timing, validation every ``eval_freq`` timesteps, curriculum and time limit.

    ``out``: the run directory (``best/``, ``eval_log.json``); ``config``: the evaluation
    EnvConfig (validation episodes, full reset perturbations); ``mode``: shared / central;
    ``history``: the eval log dict, updated in place (``evals``, ``best``, ``wall_offset``);
    ``timed``: the ``TimedVecEnv`` of the run; ``env``: the slung_env vector env whose
    resets the curriculum scales (up from ``perturb_scale`` to 1 over the first
    ``curriculum`` fraction of ``total_timesteps``; off if ``curriculum`` is 0 or
    ``perturb_scale`` >= 1); ``max_minutes``: stop after this wall time (0: never), and
    anneal a ``LinearLR`` learning rate over it. The first validation at or above
    ``TIME_TO_SUCCESS`` is printed and kept as ``history["time_to_95"]``. ``team_configs``
    (``--team-sizes``): validate on each of these configs (``eval_episodes`` each); the
    success rate and mean return are the means over them, and the row keeps each size's.
    """

    def __init__(self, out: str, config, mode: str, history: dict, timed, env, *,
                 eval_freq: int, eval_episodes: int, total_timesteps: int,
                 perturb_scale: float = 1.0, curriculum: float = 0.0, max_minutes: float = 0.0,
                 team_configs=None):
        super().__init__()
        self.team_configs = list(team_configs) if team_configs else None
        self.out, self.config, self.mode = out, config, mode
        self.history, self.timed, self.env = history, timed, env
        self.eval_freq, self.eval_episodes = eval_freq, eval_episodes
        self.total_timesteps = total_timesteps
        self.perturb_scale, self.curriculum, self.max_minutes = perturb_scale, curriculum, max_minutes
        self.next_eval = 0
        self.eval_seconds = 0.0
        self.rollout_seconds = 0.0
        self.best = history.get("best", None)

    def _on_training_start(self):
        self.t0 = time.perf_counter()
        self.env0 = self.timed.env_seconds
        self.steps0 = self.num_timesteps
        self.next_eval = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        self._apply_curriculum()
        lr = getattr(self.model, "learning_rate", None)   # LinearLR: anneal over the cap too
        if hasattr(lr, "set_time_budget"):
            lr.set_time_budget(60.0 * self.max_minutes if self.max_minutes else None)

    def _on_rollout_start(self):
        self._r0 = time.perf_counter()

    def _on_step(self):
        if self.max_minutes and time.perf_counter() - self.t0 > 60.0 * self.max_minutes:
            print(f"\ntime limit of {self.max_minutes:g} min reached at "
                  f"{self.num_timesteps} steps: stopping")
            return False
        return True

    def _apply_curriculum(self):
        if not self.curriculum or self.perturb_scale >= 1.0:
            return
        frac = min(1.0, self.num_timesteps / (self.curriculum * self.total_timesteps))
        scale = self.perturb_scale + (1.0 - self.perturb_scale) * frac
        self.env.task.set_reset_ranges(self.config.reset.scaled(scale))
        self.logger.record("train/perturb_scale", scale)

    def _on_rollout_end(self):
        self.rollout_seconds += time.perf_counter() - self._r0
        self._apply_curriculum()
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.eval_freq
            self.validate()

    def validate(self, tag="periodic"):
        out, history = self.out, self.history
        t = time.perf_counter()
        vn = self.model.get_vec_normalize_env()
        pol = PPOPolicy(self.model.policy, ObsNormalizer.from_vecnormalize(vn) if vn else None,
                        self.mode, residual=getattr(self, "residual", None))
        if self.team_configs is None:
            m = evaluate(pol, self.config, episodes=self.eval_episodes, seed=VALIDATION_SEED)
        else:
            m = self._validate_teams(pol)
        dt = time.perf_counter() - t
        self.eval_seconds += dt
        row = {"timesteps": int(self.num_timesteps),
               "wall_s": round(history.get("wall_offset", 0.0) + time.perf_counter() - self.t0, 1),
               "success_rate": m["success_rate"], "mean_return": m["mean_return"],
               "mean_survival_time": m["mean_survival_time"],
               "mean_final_position_error": m["mean_final_position_error"],
               "terminations": m["terminations"]}
        if "by_team_size" in m:
            row["by_team_size"] = m["by_team_size"]
        history["evals"].append(row)
        if m["success_rate"] >= TIME_TO_SUCCESS and "time_to_95" not in history:
            history["time_to_95"] = {"wall_s": row["wall_s"], "timesteps": row["timesteps"]}
            print(f"time to {TIME_TO_SUCCESS:.0%} validation success: {row['wall_s']:.1f} s of "
                  f"training ({row['timesteps']} steps)", flush=True)
        for k in ("success_rate", "mean_return", "mean_survival_time"):
            self.logger.record(f"eval/{k}", m[k])
        key = (m["success_rate"], m["mean_return"])
        improved = self.best is None or key > tuple(self.best["key"])
        if improved:
            self.best = {"key": list(key), "timesteps": int(self.num_timesteps)}
            history["best"] = self.best
            os.makedirs(os.path.join(out, "best"), exist_ok=True)
            self.model.save(os.path.join(out, "best", "model.zip"))
            if vn is not None:
                vn.save(os.path.join(out, "best", "vecnormalize.pkl"))
        write_json(os.path.join(out, "eval_log.json"), history)
        print(f"[{row['wall_s']:7.1f} s] {self.num_timesteps:>10d} steps  validation "
              f"success {m['success_rate']:5.0%}  return {m['mean_return']:7.1f}  "
              f"survival {m['mean_survival_time']:5.2f} s  ({dt:.1f} s)"
              + ("  *best*" if improved else "")
              + ("".join(f"  n={k}: {v:.0%}" for k, v in m["by_team_size"].items())
                 if "by_team_size" in m else ""), flush=True)
        return m

    def _validate_teams(self, pol) -> dict:
        """The validation over every team size: means of the rates, returns and errors, the
        terminations summed, and ``by_team_size`` ``{n: success rate}``."""
        ms = [evaluate(pol, c, episodes=self.eval_episodes, seed=VALIDATION_SEED)
              for c in self.team_configs]
        out = {k: sum(m[k] for m in ms) / len(ms)
               for k in ("success_rate", "mean_return", "mean_survival_time",
                         "mean_final_position_error")}
        terms = {}
        for m in ms:
            for r, c in m["terminations"].items():
                terms[r] = terms.get(r, 0) + c
        out["terminations"] = terms
        out["by_team_size"] = {str(c.n): m["success_rate"] for c, m in zip(self.team_configs, ms)}
        return out

    def stats(self) -> dict:
        """Throughput of the run so far (what throughput.json holds, before the extras)."""
        per_system = 1 if self.mode == "central" else self.config.n
        if self.team_configs:            # equal systems per size: the mean team size
            per_system = sum(c.n for c in self.team_configs) / len(self.team_configs)
        wall = time.perf_counter() - self.t0
        steps = self.num_timesteps - self.steps0
        env_s = self.timed.env_seconds - self.env0
        collect = self.rollout_seconds
        return {"timesteps": int(steps), "system_steps": int(steps // per_system),
                "wall_s": round(wall, 1),
                "steps_per_s": round(steps / wall, 1) if wall > 0 else None,
                "system_steps_per_s": round(steps / wall / per_system, 1),
                "env_step_wait_s": round(env_s, 1),
                "env_share": round(env_s / wall, 4),
                "collect_s": round(collect, 1), "collect_share": round(collect / wall, 4),
                "validation_s": round(self.eval_seconds, 1),
                "validation_share": round(self.eval_seconds / wall, 4),
                "update_s": round(wall - collect - self.eval_seconds, 1),
                "update_share": round((wall - collect - self.eval_seconds) / wall, 4)}
