#!/usr/bin/env python
"""Train and evaluate PPO policies for the slung-payload hover task (issue 6).

Train (the defaults are the reference run: n = 3, parameter sharing)::

    python train.py [--mode shared|central] [--n-quads 3] [--total-timesteps N]
                    [--num-envs B] [--seed S] [--out DIR] [--device cpu|auto] [--resume]
                    [--config FILE] [--control-hz HZ] [--episode-seconds T]
                    [--perturb-scale X] [--curriculum FRAC] [--set FIELD=VALUE ...]

Evaluate a run directory (PPO + every baseline found in ``agents/``)::

    python train.py eval DIR [--episodes 100] [--seed 10000] [--json PATH]

Ship a run's policy (slim model.zip without optimizer, stats, config, eval)::

    python train.py export RUN_DIR agents/pretrained/<name>

Before training, the constant-thrust hover equilibrium of the configured system is checked
(``agents.constant_thrust.hover_check`` on the physics, and a ``ConstantThrustPolicy``
rollout in a ``HoverTask`` from ``reset(perturb=False)``, which checks the action mapping
too); training is refused (exit status 2) if it does not hold or the config is invalid.

The output directory holds ``model.zip``, ``vecnormalize.pkl``, ``config.json``,
``eval.json``, ``eval_log.json`` (periodic validation), ``progress.csv`` (SB3 logger),
``learning_curve.png``, ``episode.gif``, ``throughput.json``, ``best/`` and
``checkpoints/``. ``--total-timesteps`` counts SB3 timesteps: one per sub-env step, i.e.
n per system step with parameter sharing, 1 per system step in central mode.
"""

from __future__ import annotations

import os

# Thread settings, before numpy / numba / torch are imported. The physics kernels (numba)
# and torch both use thread pools; with numba's OpenMP layer, its spinning worker threads
# and torch's fight for the 2 cores (measured: a 192 x 128 tanh layer went from 0.1 ms to
# ~8 ms after the first parallel env step). The workqueue layer does not spin.
os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import glob  # noqa: E402
import importlib  # noqa: E402
import importlib.util  # noqa: E402
import inspect  # noqa: E402
import json  # noqa: E402
import pkgutil  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from slung_env.config import EnvConfig  # noqa: E402
from slung_env.evaluation import EVAL_SEED, evaluate, format_table  # noqa: E402

#: Seeds of the periodic (validation) evaluation during training: disjoint from the test
#: seeds EVAL_SEED, EVAL_SEED + 1, ... of the final evaluation, so picking the best
#: checkpoint does not peek at the test episodes.
VALIDATION_SEED = EVAL_SEED + 500_000
#: Reset-perturbation fields scaled by --perturb-scale / the curriculum.
PERTURB_FIELDS = ("payload_offset", "payload_velocity", "payload_tilt_deg", "payload_rate",
                  "link_tilt_deg", "link_rate", "quad_tilt_deg", "quad_rate")
#: Tolerance of the task-level hover rollout (m, rad). The exact equilibrium drifts by
#: rounding only (~1e-15); a wrong thrust mapping of even 1e-6 N drifts far more in 10 s.
TASK_HOVER_TOL = 1e-8

# ---------------------------------------------------------------------------- hyperparameters
#: PPO settings per mode, with the reasons. Everything is overridable from the CLI.
HYPERPARAMS = {
    "shared": dict(
        # 64 systems x 3 quads = 192 SB3 sub-envs: the batched env is ~50x faster than
        # the PPO update on 2 CPU cores, so many parallel systems are almost free and give
        # large, decorrelated batches.
        num_envs=64,
        # 128 steps x 192 sub-envs = 24576 samples per update (1.3 s of each system);
        # GAE bootstraps the rest of the 10 s episode from the value function.
        n_steps=128,
        # 4 minibatches x 5 epochs = 20 gradient steps per update: large batches use the
        # CPU's BLAS well, few epochs keep the update (the bottleneck) cheap.
        batch_size=6144,
        n_epochs=5,
        learning_rate=3e-4,
        lr_schedule="linear",     # anneal to 5%: fine control needs a quiet end of training
        # 100 Hz control: gamma 0.995 is a 2 s horizon, the time scale of bringing the
        # swinging payload back (0.99 learnt to survive but drifted: 1.1 m final error).
        gamma=0.995,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.0,             # rewards are dense; exploration comes from log_std
        vf_coef=0.5,
        max_grad_norm=0.5,
        # log std -1 (std 0.37 of the [-1, 1] box): std 1 saturates thrust/moments and the
        # quads flip before anything is learnt.
        log_std_init=-1.0,
        net_arch=(128, 128),
        activation="tanh",
        norm_obs=True,            # obs mix metres, rad/s, rotation entries and actions
        norm_reward=True,
        # TRAINING-only reward shaping (the evaluation keeps the config's weights). With the
        # defaults (w_position 2, w_attitude 1, w_velocity 0.2) a 0.1 m error costs 0.02:
        # e^-0.02 = 0.98, no gradient towards the 0.1 m success band; a 5 min run survived
        # 9.4 s but ended 1.06 m / 16 deg off (0% success). x4 position, x5 attitude, x2.5
        # velocity (damping): 91% success after the same 5 min.
        # w_quad_rate 0.01 -> 0.1 damps the body rates, yaw included (see below).
        reward=dict(w_position=8.0, w_attitude=5.0, w_velocity=0.5, w_quad_rate=0.1),
        # see HeadingShaping: quad yaw drift broke long episodes. Heading cost 2 with the
        # env's w_quad_rate gave 99% on seed 0 but 38% on seed 1 (yaw still +-20-70 deg,
        # position wandering); heading 5 + w_quad_rate 0.1: 99% on seed 1, 99% on seed 0.
        heading_weight=5.0,
        precision_bonus=0.5,      # see HeadingShaping: the hover sat on the 0.1 m threshold
        total_timesteps=12_000_000,
    ),
    "central": dict(
        # one SB3 sub-env per system: 128 systems x 128 steps = 16384 samples per update.
        num_envs=128,
        n_steps=128,
        batch_size=4096,
        n_epochs=5,
        learning_rate=3e-4,
        lr_schedule="linear",
        gamma=0.995,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.0,
        vf_coef=0.5,
        max_grad_norm=0.5,
        log_std_init=-1.0,
        net_arch=(256, 256),      # one network for 12 outputs from the 84-dim state
        activation="tanh",
        norm_obs=True,
        norm_reward=True,
        reward=dict(w_position=8.0, w_attitude=5.0, w_velocity=0.5),
        heading_weight=2.0,
        precision_bonus=0.5,
        total_timesteps=8_000_000,
    ),
}


# ---------------------------------------------------------------------------- small helpers
class GateError(Exception):
    """The configuration must not be trained on (invalid, or not in equilibrium)."""


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _net(text: str) -> tuple:
    return tuple(int(x) for x in str(text).split(",") if x.strip())


def load_config_file(path: str) -> dict:
    """An EnvConfig dict from a JSON file: ``EnvConfig.to_dict()`` or a run's config.json."""
    with open(path) as fh:
        d = json.load(fh)
    if isinstance(d, dict) and "env" in d and isinstance(d["env"], dict):
        d = d["env"]
    if not isinstance(d, dict):
        raise GateError(f"{path}: expected a JSON object of EnvConfig fields")
    return d


def build_config(args) -> EnvConfig:
    """The evaluation EnvConfig of a training run (full perturbations), validated."""
    base = load_config_file(args.config) if args.config else {}
    over = {}
    if args.n_quads is not None:
        over["n"] = args.n_quads
    if args.control_hz is not None:
        over["control_hz"] = args.control_hz
    if args.episode_seconds is not None:
        over["episode_seconds"] = args.episode_seconds
    for item in args.set or []:
        if "=" not in item:
            raise GateError(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        over[k.strip()] = _parse_value(v)
    d = dict(base)
    d.update(over)
    if d.get("params") is not None and "n" not in over and "n" not in base:
        d["n"] = len(d["params"]["rho"])
    try:
        if d.get("params") is not None:
            from slung_env.params import SystemParams

            d["params"] = SystemParams.from_dict(d["params"])
        return EnvConfig.make(d)
    except (ValueError, TypeError, KeyError) as exc:
        raise GateError(f"invalid configuration: {exc}") from exc


def scaled_perturbations(config: EnvConfig, scale: float) -> EnvConfig:
    """The config with every reset perturbation multiplied by ``scale``."""
    return config.replace(**{f: getattr(config, f) * scale for f in PERTURB_FIELDS})


# ---------------------------------------------------------------------------- equilibrium gate
def equilibrium_gate(config: EnvConfig, duration: float | None = None, tol: float | None = None,
                     task_tol: float = TASK_HOVER_TOL, policy=None, verbose: bool = True) -> dict:
    """Check the constant-thrust hover equilibrium of ``config``; raise ``GateError`` if not.

    1. ``hover_check(config.system, duration, dt=physics_dt)``: the physics alone.
    2. ``ConstantThrustPolicy`` (or ``policy``) in a ``HoverTask(config, 1)`` from
       ``reset(perturb=False)`` for ``duration`` s (default: the episode length): the
       env's action mapping (normalized 0 -> hover share) and stepping, measured as the
       maximal drift of payload position (m), payload attitude, link directions and quad
       attitudes (rad) from the start; it must stay below ``task_tol`` and not terminate.
    Returns the drifts.
    """
    from agents.constant_thrust import HOVER_TOL, ConstantThrustPolicy, hover_check
    from slung_env.dynamics import SlungState, rotation_angle, vector_angle
    from slung_env.task import HoverTask

    duration = config.episode_seconds if duration is None else float(duration)
    tol = HOVER_TOL if tol is None else float(tol)
    try:
        res = hover_check(config.system, duration=duration, dt=config.physics_dt, tol=tol,
                          x0=config.target)
    except ValueError as exc:
        raise GateError(f"hover check could not run: {exc}") from exc
    if verbose:
        print(res.report())
    if not res.passed:
        raise GateError("the constant-thrust hover is not an equilibrium of this system "
                        f"(drift {max(res.max_drift.values()):.3e} >= tolerance {tol:.0e})")

    policy = ConstantThrustPolicy() if policy is None else policy
    task = HoverTask(config, 1)
    task.reset(perturb=False)
    policy.reset(task)
    steps = int(round(duration * config.control_hz))
    states = [task.S[0].copy()]
    reason = ""
    for _ in range(steps):
        term, _ = task.step(policy.act_task(task))
        states.append(task.S[0].copy())
        if term[0]:
            reason = task.reason(0)
            break
    st = SlungState.from_array(np.array(states))
    s0 = st[0]
    drift = {
        "payload_position": float(np.max(np.linalg.norm(st.x0 - s0.x0, axis=-1))),
        "payload_attitude": float(np.max(rotation_angle(st.R0, s0.R0))),
        "link_direction": float(np.max(vector_angle(st.q, s0.q))),
        "quad_attitude": float(np.max(rotation_angle(st.R, s0.R))),
    }
    passed = not reason and all(np.isfinite(v) and v < task_tol for v in drift.values())
    if verbose:
        print(f"constant-thrust rollout in HoverTask ({getattr(policy, 'name', 'policy')}, "
              f"reset(perturb=False), {len(states) - 1} steps at {config.control_hz:g} Hz)")
        for k, v in drift.items():
            print(f"  max |{k} drift| = {v:.3e}")
        print(f"  tolerance {task_tol:.0e}: {'PASS' if passed else 'FAIL'}"
              + (f" (terminated: {reason})" if reason else ""))
    if not passed:
        why = f"it terminated ({reason})" if reason else (
            f"drift {max(drift.values()):.3e} >= tolerance {task_tol:.0e}")
        raise GateError("the hover action does not hold the hover configuration in the task: "
                        f"{why}; check the action mapping / hover thrusts")
    return {"physics": res.max_drift, "task": drift}


# ---------------------------------------------------------------------------- baselines
def discover_baselines(config: EnvConfig) -> dict:
    """Every ``agents.base.Policy`` subclass defined in an ``agents/`` module (except the PPO
    wrapper), instantiated as ``cls(config)`` when it takes a ``config`` argument, else
    ``cls()``. Modules that fail to import and classes that fail to build are skipped with
    a warning. Returns ``{name: policy}``."""
    import agents
    from agents.base import Policy

    found = {}
    for info in sorted(pkgutil.iter_modules(agents.__path__), key=lambda m: m.name):
        if info.ispkg or info.name in ("base", "ppo") or info.name.startswith("_"):
            continue
        try:
            mod = importlib.import_module(f"agents.{info.name}")
        except Exception as exc:  # a module another engineer is still writing
            warnings.warn(f"agents.{info.name} not importable, skipped: {exc}")
            continue
        for _, cls in inspect.getmembers(mod, inspect.isclass):
            if not issubclass(cls, Policy) or cls is Policy or cls.__module__ != mod.__name__:
                continue
            if inspect.isabstract(cls) or cls.act_task is Policy.act_task:
                continue
            try:
                sig = inspect.signature(cls)
                required = [p for p in sig.parameters.values() if p.default is p.empty
                            and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD,
                                           p.KEYWORD_ONLY)]
                if "config" in sig.parameters:
                    pol = cls(config=config)
                elif not required:
                    pol = cls()
                else:
                    continue
            except Exception as exc:
                warnings.warn(f"{cls.__module__}.{cls.__name__} could not be built, skipped: {exc}")
                continue
            name = str(getattr(pol, "name", cls.__name__))
            if name in found:
                name = f"{name}_{cls.__name__}"
            found[name] = pol
    return found


def evaluate_all(ppo_policy, config: EnvConfig, episodes: int, seed: int,
                 baselines: bool = True, verbose: bool = True) -> dict:
    """``{name: evaluate(...)}`` for the PPO policy and every baseline."""
    results = {}
    policies = {ppo_policy.name: ppo_policy} if ppo_policy is not None else {}
    if baselines:
        policies.update(discover_baselines(config))
    for name, pol in policies.items():
        t0 = time.perf_counter()
        try:
            results[name] = evaluate(pol, config, episodes=episodes, seed=seed)
        except Exception as exc:
            if pol is ppo_policy:
                raise
            warnings.warn(f"evaluation of {name} failed, skipped: {exc}")
            continue
        results[name]["eval_seconds"] = round(time.perf_counter() - t0, 2)
    if verbose:
        print(f"\n{episodes} evaluation episodes, seeds {seed}..{seed + episodes - 1}")
        print(format_table(results))
    return results


# ---------------------------------------------------------------------------- SB3 plumbing
def _sb3():
    from stable_baselines3.common.vec_env import VecEnvWrapper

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
            if self.mode == "shared":       # R0 at 6:15, own R0^T R_i at 24:33 (row-major)
                R0 = o[:, 6:15].reshape(-1, 3, 3)
                Rr = o[:, 24:33].reshape(-1, 3, 3)
                Ri = R0 @ Rr
                return (0.5 * (Ri[:, 0, 0] + Ri[:, 1, 1])).reshape(-1, self.n)
            out = np.empty((o.shape[0], self.n))
            for i in range(self.n):         # global state: R_i at 18 + 22 i + 6
                g = 18 + 22 * i + 6
                out[:, i] = 0.5 * (o[:, g] + o[:, g + 4])
            return out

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
            if self.bonus > 0:               # position error at obs[0:3] in both modes
                e2 = np.sum(np.asarray(o[:, 0:3], dtype=np.float64) ** 2, axis=1)
                rew += self.bonus * np.exp(-e2 / self.sigma ** 2)
            return obs, rew.astype(np.float32), dones, infos

    return TimedVecEnv, HeadingShaping


def make_venv(config: EnvConfig, mode: str, num_systems: int, seed: int,
              heading_weight: float = 0.0, bonus: float = 0.0, sigma: float = 0.1):
    """SB3 vector env: SB3SharedVecEnv / SB3CentralVecEnv -> timing -> heading shaping
    -> VecMonitor."""
    from stable_baselines3.common.vec_env import VecMonitor

    from slung_env.vector import SB3CentralVecEnv, SB3SharedVecEnv

    cls = SB3SharedVecEnv if mode == "shared" else SB3CentralVecEnv
    env = cls(num_systems, config)
    env.seed(seed)
    Timed, Heading = _sb3()
    timed = Timed(env)
    inner = Heading(timed, mode, config.n, heading_weight, bonus, sigma) \
        if heading_weight > 0 or bonus > 0 else timed
    return VecMonitor(inner), timed, env


def _find_wrapper(venv, cls_name: str):
    v = venv
    while v is not None:
        if type(v).__name__ == cls_name:
            return v
        v = getattr(v, "venv", None)
    return None


def _schedule(hp):
    lr = float(hp["learning_rate"])
    if hp.get("lr_schedule") == "linear":
        return lambda progress: lr * max(progress, 0.05)
    return lr


def latest_checkpoint(out: str):
    """(model.zip, vecnormalize.pkl or None, steps) of the newest checkpoint, or None."""
    best = None
    for path in glob.glob(os.path.join(out, "checkpoints", "rl_model_*_steps.zip")):
        m = re.search(r"rl_model_(\d+)_steps\.zip$", path)
        if m and (best is None or int(m.group(1)) > best[2]):
            stats = os.path.join(out, "checkpoints", f"rl_model_vecnormalize_{m.group(1)}_steps.pkl")
            best = (path, stats if os.path.exists(stats) else None, int(m.group(1)))
    return best


def make_callback(out, config, train_config, mode, hp, args, history, timed):
    """One callback doing timing, periodic validation (best model), curriculum, time limit."""
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.ppo import ObsNormalizer, PPOPolicy

    class TrainingMonitor(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next_eval = 0
            self.eval_seconds = 0.0
            self.rollout_seconds = 0.0
            self.best = history.get("best", None)

        def _on_training_start(self):
            self.t0 = time.perf_counter()
            self.env0 = timed.env_seconds
            self.steps0 = self.num_timesteps
            self.next_eval = (self.num_timesteps // args.eval_freq + 1) * args.eval_freq
            self._apply_curriculum()

        def _on_rollout_start(self):
            self._r0 = time.perf_counter()

        def _on_step(self):
            if args.max_minutes and time.perf_counter() - self.t0 > 60.0 * args.max_minutes:
                print(f"\ntime limit of {args.max_minutes:g} min reached at "
                      f"{self.num_timesteps} steps: stopping")
                return False
            return True

        def _apply_curriculum(self):
            if not args.curriculum or args.perturb_scale >= 1.0:
                return
            frac = min(1.0, self.num_timesteps / (args.curriculum * args.total_timesteps))
            scale = args.perturb_scale + (1.0 - args.perturb_scale) * frac
            base = self.training_env
            env = _find_wrapper(base, "SB3SharedVecEnv") or _find_wrapper(base, "SB3CentralVecEnv")
            # only the reset sampler reads these fields; the packed task (weights) is unchanged
            env.task.config = train_config.replace(
                **{f: getattr(config, f) * scale for f in PERTURB_FIELDS})
            self.logger.record("train/perturb_scale", scale)

        def _on_rollout_end(self):
            self.rollout_seconds += time.perf_counter() - self._r0
            self._apply_curriculum()
            if self.num_timesteps >= self.next_eval:
                self.next_eval += args.eval_freq
                self.validate()

        def validate(self, tag="periodic"):
            t = time.perf_counter()
            vn = self.model.get_vec_normalize_env()
            pol = PPOPolicy(self.model.policy, ObsNormalizer.from_vecnormalize(vn) if vn else None, mode)
            m = evaluate(pol, config, episodes=args.eval_episodes, seed=VALIDATION_SEED)
            dt = time.perf_counter() - t
            self.eval_seconds += dt
            row = {"timesteps": int(self.num_timesteps),
                   "wall_s": round(history.get("wall_offset", 0.0) + time.perf_counter() - self.t0, 1),
                   "success_rate": m["success_rate"], "mean_return": m["mean_return"],
                   "mean_survival_time": m["mean_survival_time"],
                   "mean_final_position_error": m["mean_final_position_error"],
                   "terminations": m["terminations"]}
            history["evals"].append(row)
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
            _write_json(os.path.join(out, "eval_log.json"), history)
            print(f"[{row['wall_s']:7.1f} s] {self.num_timesteps:>10d} steps  validation "
                  f"success {m['success_rate']:5.0%}  return {m['mean_return']:7.1f}  "
                  f"survival {m['mean_survival_time']:5.2f} s  ({dt:.1f} s)"
                  + ("  *best*" if improved else ""), flush=True)
            return m

        def stats(self):
            wall = time.perf_counter() - self.t0
            steps = self.num_timesteps - self.steps0
            env_s = timed.env_seconds - self.env0
            collect = self.rollout_seconds
            return {"timesteps": int(steps), "system_steps": int(steps // (config.n if mode == "shared" else 1)),
                    "wall_s": round(wall, 1),
                    "steps_per_s": round(steps / wall, 1) if wall > 0 else None,
                    "system_steps_per_s": round(steps / wall / (config.n if mode == "shared" else 1), 1),
                    "env_step_wait_s": round(env_s, 1),
                    "env_share": round(env_s / wall, 4),
                    "collect_s": round(collect, 1), "collect_share": round(collect / wall, 4),
                    "validation_s": round(self.eval_seconds, 1),
                    "validation_share": round(self.eval_seconds / wall, 4),
                    "update_s": round(wall - collect - self.eval_seconds, 1),
                    "update_share": round((wall - collect - self.eval_seconds) / wall, 4)}

    return TrainingMonitor()


def _write_json(path, obj):
    path = str(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=2, default=_json_default)
    os.replace(tmp, path)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# ---------------------------------------------------------------------------- outputs
def plot_learning_curve(out: str, history: dict, path: str) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    ev = history.get("evals", [])
    if ev:
        ts = [e["timesteps"] for e in ev]
        axes[0].plot(ts, [100 * e["success_rate"] for e in ev], "o-")
    axes[0].set(xlabel="timesteps", ylabel="validation success (%)", ylim=(-3, 103),
                title=f"success ({history.get('eval_episodes', '?')} validation episodes)")
    csv = os.path.join(out, "progress.csv")
    if os.path.exists(csv):
        import csv as csvmod

        with open(csv) as fh:
            rows = list(csvmod.DictReader(fh))
        pts = [(float(r["time/total_timesteps"]), float(r["rollout/ep_rew_mean"])) for r in rows
               if r.get("rollout/ep_rew_mean") not in (None, "") and r.get("time/total_timesteps")]
        if pts:
            axes[1].plot(*zip(*pts), label="training episodes (shaped reward)")
    if ev:
        axes[1].plot(ts, [e["mean_return"] for e in ev], "o-", label="validation (env reward)")
    axes[1].set(xlabel="timesteps", ylabel="episode return", title="return (max = episode steps)")
    axes[1].legend(loc="lower right")
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def record_gif(policy, config: EnvConfig, path: str, seed: int = EVAL_SEED, size: int = 200,
               fps: float = 10.0) -> str | None:
    """A GIF of one evaluation episode (``slung_env.rendering``); None if no renderer."""
    from slung_env.task import HoverTask

    try:
        rendering = importlib.import_module("slung_env.rendering")
    except Exception as exc:
        warnings.warn(f"slung_env.rendering not importable, no GIF: {exc}")
        return None
    task = HoverTask(config, 1)
    if hasattr(rendering, "record_episode"):
        rendering.record_episode(task, policy, path, seed=seed, width=size, height=size, fps=fps)
        return path
    import imageio.v3 as iio

    task.reset(seeds=[seed])
    policy.reset(task)
    skip = max(1, int(round(config.control_hz / fps)))
    frames = [rendering.render_frame(config, task.state(0), size, size)]
    for t in range(config.max_steps):
        term, _ = task.step(policy.act_task(task))
        if (t + 1) % skip == 0 or term[0]:
            frames.append(rendering.render_frame(config, task.state(0), size, size))
        if term[0]:
            break
    iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 * skip / config.control_hz,
                loop=0)
    return path


# ---------------------------------------------------------------------------- train
def train(args) -> int:
    import torch

    torch.set_num_threads(args.torch_threads)
    mode = args.mode
    hp = dict(HYPERPARAMS[mode])
    for k in ("num_envs", "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma",
              "gae_lambda", "clip_range", "ent_coef", "log_std_init", "total_timesteps",
              "lr_schedule"):
        v = getattr(args, k, None)
        if v is not None:
            hp[k] = v
    if args.net is not None:
        hp["net_arch"] = _net(args.net)
    if args.norm_reward is not None:
        hp["norm_reward"] = args.norm_reward
    args.total_timesteps = int(hp["total_timesteps"])
    args.num_envs = int(hp["num_envs"])
    out = args.out or os.path.join("runs", f"{mode}_n{args.n_quads or 3}")
    os.makedirs(out, exist_ok=True)

    # --- configuration and the equilibrium gate
    try:
        if args.resume and not args.config and os.path.exists(os.path.join(out, "config.json")):
            args.config = os.path.join(out, "config.json")
        config = build_config(args)
        if not 0.0 < args.perturb_scale <= 1.0:
            raise GateError(f"--perturb-scale must be in (0, 1], got {args.perturb_scale}")
        print(f"system: n = {config.n}, hover thrusts {np.round(config.hover_thrusts, 4).tolist()} N, "
              f"{config.control_hz:g} Hz control, {config.episode_seconds:g} s episodes")
        drift = equilibrium_gate(config)
    except GateError as exc:
        print(f"\nREFUSING TO TRAIN: {exc}", file=sys.stderr)
        return 2
    # training-only changes: reward shaping and smaller perturbations (curriculum). The
    # evaluation config (config.json "env") keeps the protocol's reward and perturbations.
    reward = dict(hp.get("reward", {}))
    for item in args.reward or []:
        k, _, v = item.partition("=")
        reward[k.strip()] = float(v)
    try:
        bad = [k for k in reward if not k.startswith("w_")]
        if bad:
            raise GateError(f"--reward takes reward weights w_*, got {bad}")
        train_config = config.replace(**reward) if reward else config
    except (ValueError, TypeError) as exc:
        print(f"\nREFUSING TO TRAIN: invalid reward weights: {exc}", file=sys.stderr)
        return 2
    except GateError as exc:
        print(f"\nREFUSING TO TRAIN: {exc}", file=sys.stderr)
        return 2
    hp["reward"] = reward
    if args.perturb_scale < 1:
        train_config = scaled_perturbations(train_config, args.perturb_scale)

    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    if args.heading_weight is not None:
        hp["heading_weight"] = args.heading_weight
    if args.precision_bonus is not None:
        hp["precision_bonus"] = args.precision_bonus
    venv, timed, raw = make_venv(train_config, mode, args.num_envs, args.seed,
                                 hp.get("heading_weight", 0.0), hp.get("precision_bonus", 0.0),
                                 hp.get("precision_sigma", 0.1))
    tb = importlib.util.find_spec("tensorboard") is not None
    tb_dir = os.path.join(out, "tb") if tb else None
    ckpt = latest_checkpoint(out) if args.resume else None
    history = {"evals": [], "eval_episodes": args.eval_episodes, "validation_seed": VALIDATION_SEED}
    if ckpt:
        print(f"resuming from {ckpt[0]} ({ckpt[2]} steps)")
        venv = VecNormalize.load(ckpt[1], venv) if ckpt[1] else VecNormalize(venv)
        venv.training = True
        model = PPO.load(ckpt[0], env=venv, device=args.device, tensorboard_log=tb_dir)
        if os.path.exists(os.path.join(out, "eval_log.json")):
            with open(os.path.join(out, "eval_log.json")) as fh:
                history = json.load(fh)
            history["evals"] = [e for e in history["evals"] if e["timesteps"] <= ckpt[2]]
            history["wall_offset"] = history["evals"][-1]["wall_s"] if history["evals"] else 0.0
    else:
        if args.resume:
            print(f"--resume: no checkpoint in {out}/checkpoints, starting afresh")
        for stale in ("checkpoints", "best"):   # a fresh run must not mix with an old one
            if os.path.isdir(os.path.join(out, stale)):
                shutil.rmtree(os.path.join(out, stale))
        venv = VecNormalize(venv, norm_obs=hp["norm_obs"], norm_reward=hp["norm_reward"],
                            clip_obs=10.0, gamma=hp["gamma"])
        act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[hp["activation"]]
        model = PPO("MlpPolicy", venv, learning_rate=_schedule(hp), n_steps=hp["n_steps"],
                    batch_size=hp["batch_size"], n_epochs=hp["n_epochs"], gamma=hp["gamma"],
                    gae_lambda=hp["gae_lambda"], clip_range=hp["clip_range"],
                    ent_coef=hp["ent_coef"], vf_coef=hp["vf_coef"],
                    max_grad_norm=hp["max_grad_norm"],
                    policy_kwargs=dict(net_arch=dict(pi=list(hp["net_arch"]), vf=list(hp["net_arch"])),
                                       activation_fn=act, log_std_init=hp["log_std_init"]),
                    tensorboard_log=tb_dir, seed=args.seed, device=args.device, verbose=0)
    model.set_logger(configure(out, ["csv"] + (["tensorboard"] if tb else [])))

    meta = {"env": config.to_dict(), "mode": mode, "n_quads": config.n,
            "train_env": train_config.to_dict() if train_config is not config else None,
            "hyperparameters": {k: (list(v) if isinstance(v, tuple) else v) for k, v in hp.items()},
            "train_args": {k: v for k, v in vars(args).items() if k != "func"},
            "hover_drift": drift, "torch": torch.__version__}
    _write_json(os.path.join(out, "config.json"), meta)

    samples = hp["n_steps"] * venv.num_envs
    if args.eval_freq is None:
        args.eval_freq = max(samples, args.total_timesteps // 20)
    monitor = make_callback(out, config, train_config, mode, hp, args, history, timed)
    ckpt_freq = max(1, (args.checkpoint_freq or max(samples, args.total_timesteps // 10)) // venv.num_envs)
    callbacks = CallbackList([
        CheckpointCallback(ckpt_freq, os.path.join(out, "checkpoints"), save_vecnormalize=True),
        monitor])
    remaining = args.total_timesteps - model.num_timesteps
    print(f"\nPPO ({mode}): {args.num_envs} systems -> {venv.num_envs} SB3 envs, {samples} samples "
          f"per update, {args.total_timesteps} timesteps ({remaining} to go); output in {out}"
          + ("" if tb else "  [tensorboard not installed: no TB logs]"), flush=True)
    t_train = time.perf_counter()
    if remaining > 0:
        model.learn(remaining, callback=callbacks, progress_bar=args.progress,
                    reset_num_timesteps=not ckpt)
    monitor.validate("final")
    train_seconds = time.perf_counter() - t_train
    thr = monitor.stats()
    thr["train_call_s"] = round(train_seconds, 1)
    thr["torch_threads"] = args.torch_threads
    thr["loadavg_1min_at_end"] = round(os.getloadavg()[0], 2)
    _write_json(os.path.join(out, "throughput.json"), thr)
    print(f"\ntraining: {thr['timesteps']} timesteps in {thr['wall_s']} s = {thr['steps_per_s']} "
          f"steps/s ({thr['system_steps_per_s']} system steps/s); env step_wait "
          f"{thr['env_share']:.1%}, rollout collection {thr['collect_share']:.1%}, PPO update "
          f"{thr['update_share']:.1%}, validation {thr['validation_share']:.1%} "
          f"(load average {thr['loadavg_1min_at_end']})")

    # --- final model: the best of (last, best validated)
    model.save(os.path.join(out, "last_model.zip"))
    venv.save(os.path.join(out, "last_vecnormalize.pkl"))
    best = history.get("best")
    use_best = best is not None and os.path.exists(os.path.join(out, "best", "model.zip")) \
        and best["timesteps"] != int(model.num_timesteps)
    src = (os.path.join(out, "best", "model.zip"), os.path.join(out, "best", "vecnormalize.pkl")) \
        if use_best else (os.path.join(out, "last_model.zip"), os.path.join(out, "last_vecnormalize.pkl"))
    shutil.copyfile(src[0], os.path.join(out, "model.zip"))
    shutil.copyfile(src[1], os.path.join(out, "vecnormalize.pkl"))
    meta["selected"] = {"from": "best" if use_best else "last",
                        "timesteps": best["timesteps"] if use_best else int(model.num_timesteps),
                        "validation": best["key"] if use_best else history["evals"][-1]["success_rate"]}
    meta["throughput"] = thr
    _write_json(os.path.join(out, "config.json"), meta)
    print(f"model.zip <- {meta['selected']['from']} model ({meta['selected']['timesteps']} steps)")
    plot_learning_curve(out, history, os.path.join(out, "learning_curve.png"))
    venv.close()
    return run_eval(out, args.final_episodes, EVAL_SEED, None, gif=not args.no_gif)


# ---------------------------------------------------------------------------- eval
def run_eval(directory: str, episodes: int = 100, seed: int = EVAL_SEED, json_path=None,
             gif: bool = False, baselines: bool = True) -> int:
    from agents.ppo import PPOPolicy

    cfg_path = os.path.join(directory, "config.json")
    if not os.path.exists(cfg_path) or not os.path.exists(os.path.join(directory, "model.zip")):
        print(f"{directory}: not a run directory (needs config.json and model.zip)", file=sys.stderr)
        return 2
    with open(cfg_path) as fh:
        meta = json.load(fh)
    config = EnvConfig.from_dict(meta["env"])
    policy = PPOPolicy.load(directory)
    results = evaluate_all(policy, config, episodes, seed, baselines=baselines)
    path = json_path or os.path.join(directory, "eval.json")
    _write_json(path, results)
    print(f"wrote {path}")
    if gif:
        p = record_gif(policy, config, os.path.join(directory, "episode.gif"), seed=seed)
        if p:
            print(f"wrote {p}")
    return 0


# ---------------------------------------------------------------------------- export
#: What a shipped (pretrained) policy directory holds besides the slim model.
EXPORT_FILES = ("vecnormalize.pkl", "config.json", "eval.json", "eval_log.json",
                "throughput.json", "learning_curve.png", "episode.gif")


def export_run(src: str, dst: str) -> int:
    """Copy a run directory's policy into ``dst`` (e.g. ``agents/pretrained/<name>``):
    a slim ``model.zip`` (no optimizer / buffers; evaluation only), the normalisation
    statistics, config.json, eval.json, the curve and the GIF."""
    from agents.ppo import slim_model_zip

    if not os.path.exists(os.path.join(src, "model.zip")):
        print(f"{src}: no model.zip", file=sys.stderr)
        return 2
    os.makedirs(dst, exist_ok=True)
    slim_model_zip(os.path.join(src, "model.zip"), os.path.join(dst, "model.zip"))
    for f in EXPORT_FILES:
        if os.path.exists(os.path.join(src, f)):
            shutil.copyfile(os.path.join(src, f), os.path.join(dst, f))
    size = sum(os.path.getsize(os.path.join(dst, f)) for f in os.listdir(dst))
    print(f"exported {src} -> {dst} ({size / 1e3:.0f} kB)")
    return 0


# ---------------------------------------------------------------------------- CLI
def _train_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="train.py", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Evaluate: python train.py eval DIR [--episodes N] "
                                        "[--seed S] [--json PATH]")
    g = ap.add_argument_group("run")
    g.add_argument("--mode", choices=("shared", "central"), default="shared",
                   help="shared: one policy per quad on its own obs (parameter sharing); "
                        "central: one policy on the global state, 4n actions")
    g.add_argument("--n-quads", type=int, default=None, help="number of quads (default 3)")
    g.add_argument("--total-timesteps", type=int, default=None,
                   help="SB3 timesteps (shared: n per system step); default per mode")
    g.add_argument("--num-envs", type=int, default=None, help="number of parallel systems B")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", default=None, help="output directory (default runs/<mode>_n<n>)")
    g.add_argument("--device", default="cpu", help="torch device: cpu (default) or auto")
    g.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --out")
    g.add_argument("--max-minutes", type=float, default=28.0,
                   help="stop training after this wall time, default 28 (the final "
                        "evaluation still runs); 0 = no limit")
    g.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads (default 1: measured faster than 2 on the shared 2-core box)")
    g.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    g.add_argument("--no-gif", action="store_true")
    g = ap.add_argument_group("environment")
    g.add_argument("--config", default=None, help="JSON of EnvConfig fields (or a run's config.json)")
    g.add_argument("--control-hz", type=float, default=None)
    g.add_argument("--episode-seconds", type=float, default=None)
    g.add_argument("--perturb-scale", type=float, default=1.0,
                   help="scale of the TRAINING reset perturbations (evaluation always uses the "
                        "config's own); with --curriculum it is the starting scale")
    g.add_argument("--curriculum", type=float, default=0.0,
                   help="ramp the perturbation scale linearly to 1 over this fraction of training")
    g.add_argument("--set", action="append", metavar="FIELD=VALUE",
                   help="any EnvConfig field, e.g. --set w_position=4 (repeatable; JSON values)")
    g.add_argument("--reward", action="append", metavar="W_FIELD=VALUE",
                   help="TRAINING-only reward weight (shaping), e.g. --reward w_position=8; "
                        "evaluation returns use the config's weights")
    g.add_argument("--heading-weight", type=float, default=None,
                   help="TRAINING-only cost w (1 - cos quad yaw rel. payload) (see HeadingShaping)")
    g.add_argument("--precision-bonus", type=float, default=None,
                   help="TRAINING-only additive bonus b exp(-|x0 - target|^2 / (0.1 m)^2)")
    g = ap.add_argument_group("PPO (defaults: HYPERPARAMS in train.py)")
    for name, typ in (("n-steps", int), ("batch-size", int), ("n-epochs", int),
                      ("learning-rate", float), ("gamma", float), ("gae-lambda", float),
                      ("clip-range", float), ("ent-coef", float), ("log-std-init", float)):
        g.add_argument(f"--{name}", type=typ, default=None)
    g.add_argument("--lr-schedule", choices=("linear", "constant"), default=None)
    g.add_argument("--net", default=None, help="hidden sizes, e.g. 128,128")
    g.add_argument("--norm-reward", dest="norm_reward", action="store_true", default=None)
    g.add_argument("--no-norm-reward", dest="norm_reward", action="store_false")
    g = ap.add_argument_group("evaluation")
    g.add_argument("--eval-freq", type=int, default=None,
                   help="validation every this many timesteps (default total / 20)")
    g.add_argument("--eval-episodes", type=int, default=50, help="validation episodes (default 50)")
    g.add_argument("--final-episodes", type=int, default=100, help="final evaluation episodes")
    g.add_argument("--checkpoint-freq", type=int, default=None, help="timesteps between checkpoints")
    return ap


def _eval_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="train.py eval",
                                 description="Evaluate a run directory: the PPO policy and every "
                                             "baseline in agents/, on seeded perturbed hovers.")
    ap.add_argument("dir", help="run directory (model.zip, vecnormalize.pkl, config.json)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=EVAL_SEED, help=f"first seed (default {EVAL_SEED})")
    ap.add_argument("--json", default=None, help="where to write the results (default DIR/eval.json)")
    ap.add_argument("--gif", action="store_true", help="also write DIR/episode.gif")
    ap.add_argument("--no-baselines", action="store_true")
    return ap


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "eval":
        a = _eval_parser().parse_args(argv[1:])
        if a.episodes < 1:
            print("--episodes must be >= 1", file=sys.stderr)
            return 2
        import torch

        torch.set_num_threads(1)
        return run_eval(a.dir, a.episodes, a.seed, a.json, gif=a.gif, baselines=not a.no_baselines)
    if argv and argv[0] == "export":
        ap = argparse.ArgumentParser(prog="train.py export",
                                     description="Ship a run's policy (slim model.zip + stats).")
        ap.add_argument("src")
        ap.add_argument("dst")
        a = ap.parse_args(argv[1:])
        return export_run(a.src, a.dst)
    args = _train_parser().parse_args(argv)
    return train(args)


if __name__ == "__main__":
    sys.exit(main())
