"""``train(args)``: one PPO training run, from the parsed CLI arguments to the evaluated
run directory (see ``train.py`` for what it holds)."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import sys
import time

import numpy as np

from slung_env.config import EnvConfig
from slung_env.evaluation import EVAL_SEED

from . import checkpoints
from .callbacks import CheckpointSaver
from .config_io import build_config, load_config_file, scaled_perturbations, write_json
from .evaluate import VALIDATION_SEED, plot_learning_curve, run_eval
from .files import atomic_copy
from .flags import FREEZE_NEEDS, default_out
from .gate import GateError, equilibrium_gate
from .hyperparams import hyperparams

#: Hyperparameters the CLI flag of the same name overrides (when given).
CLI_OVERRIDES = ("num_envs", "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma",
                 "gae_lambda", "clip_range", "ent_coef", "log_std_init", "total_timesteps",
                 "lr_schedule")


def _net(text: str) -> tuple:
    return tuple(int(x) for x in str(text).split(",") if x.strip())


def _schedule(hp):
    lr = float(hp["learning_rate"])
    if hp.get("lr_schedule") == "linear":
        from .schedules import LinearLR

        return LinearLR(lr, floor=0.05)
    return lr


def latest_checkpoint(out: str, report=print):
    """(model.zip, vecnormalize.pkl, timesteps) of the newest checkpoint that verifies
    (``checkpoints.latest_valid``: newer corrupt or partial ones are reported), or None."""
    found = checkpoints.latest_valid(out, report)
    if found is None:
        return None
    d, manifest = found
    return (os.path.join(d, "model.zip"), os.path.join(d, "vecnormalize.pkl"),
            int(manifest["timesteps"]))


class _InterruptFlag:
    """While active (``with``), SIGINT sets ``set`` instead of raising; the checkpoint
    callback then saves and stops the run. The previous handler is restored on exit."""

    def __init__(self):
        self.set = False
        self._old = None

    def _handle(self, signum, frame):
        self.set = True

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


def _check_same_timing(directory: str, config) -> None:
    """Raise ``ValueError`` unless ``config`` runs at DIR's recorded control rate and
    substeps (read as ``train.py eval`` reads them: ``EnvConfig.from_dict`` of its
    ``config.json``; a directory without one is not checked)."""
    path = os.path.join(directory, "config.json")
    if not os.path.exists(path):
        return
    try:
        rec = EnvConfig.from_dict(load_config_file(path))
    except (KeyError, TypeError) as exc:
        raise ValueError(f"its config.json is not an EnvConfig record: {exc}") from None
    hz, sub = rec.control_hz, rec.timing.substeps
    if (float(hz), int(sub)) != (float(config.control_hz), int(config.timing.substeps)):
        raise ValueError(
            f"its policy was trained at {float(hz):g} Hz with {int(sub)} substeps, this run "
            f"is at {config.control_hz:g} Hz with {config.timing.substeps}; a policy's actions "
            f"are held for its own control period: pass --set control_hz={float(hz):g} "
            f"--set substeps={int(sub)} to train at its rate")


def _check_rollout(hp: dict, sub_envs: int) -> None:
    """``GateError`` unless a rollout holds at least 2 samples (``n_steps`` x the SB3
    sub-envs ``sub_envs``): PPO needs more than one to normalise its advantages."""
    samples = int(hp["n_steps"]) * int(sub_envs)
    if samples < 2:
        raise GateError(f"a rollout of --n-steps {hp['n_steps']} x {sub_envs} sub-env(s) holds "
                        f"{samples} sample; PPO needs at least 2 (raise --n-steps or "
                        "--num-envs)")


def _check_teacher_steps(args, sub_envs: int) -> None:
    """``GateError`` unless ``--teacher-steps`` gives every DAgger round at least one step
    of the ``sub_envs`` SB3 envs."""
    steps, rounds = getattr(args, "teacher_steps", None), getattr(args, "teacher_iterations", None) or 5
    if steps is not None and steps < rounds * sub_envs:
        raise GateError(f"--teacher-steps {steps} is fewer than one step of the {sub_envs} SB3 "
                        f"envs per DAgger round (--teacher-iterations {rounds}): give at least "
                        f"{rounds * sub_envs}")


def warm_start(model, venv, directory: str, config=None) -> None:
    """Load the policy weights (``model.zip``: networks, log-std; the optimizer state where
    the file has it, else the optimizer starts fresh) and the
    observation / return normalisation statistics (``vecnormalize.pkl``) of a trained run
    or exported policy into a fresh ``model`` and its ``VecNormalize`` ``venv``. The step
    counter starts at 0. Raises ``ValueError`` where the networks do not match, or where
    ``config`` (this run's ``EnvConfig``) has another control rate or substep count than
    the one DIR's ``config.json`` records (a policy's actions are held for its own control
    period)."""
    import pickle

    from stable_baselines3.common.running_mean_std import RunningMeanStd

    for f in ("model.zip", "vecnormalize.pkl"):
        if not os.path.exists(os.path.join(directory, f)):
            raise OSError(f"no {f} in {directory}")
    if config is not None:
        _check_same_timing(directory, config)
    with open(os.path.join(directory, "vecnormalize.pkl"), "rb") as fh:
        src = pickle.load(fh)
    if src.obs_rms.mean.shape != venv.obs_rms.mean.shape:
        raise ValueError(f"observation size {src.obs_rms.mean.shape} there, "
                         f"{venv.obs_rms.mean.shape} here (another mode or n?)")
    try:
        # exact_match False: an exported policy carries no optimizer state
        model.set_parameters(os.path.join(directory, "model.zip"), exact_match=False,
                             device=model.device)
    except RuntimeError as exc:
        raise ValueError(f"its networks do not match this run's (same --mode and --net?): "
                         f"{str(exc).splitlines()[0]}") from None
    venv.obs_rms, venv.ret_rms = src.obs_rms, src.ret_rms
    # statistics frozen in DIR's run (FrozenRunningMeanStd) update again unless frozen anew
    venv.obs_rms.__class__ = RunningMeanStd


def obs_statistics_frozen(venv) -> bool:
    """Whether ``venv``'s observation statistics are frozen (``freeze_obs_statistics``)."""
    from .wrappers import FrozenRunningMeanStd

    return isinstance(venv.obs_rms, FrozenRunningMeanStd)


def freeze_obs_statistics(venv) -> None:
    """Stop ``venv``'s observation statistics from updating (``--freeze-obs-norm``); the
    return statistics still adapt. Saved with the run (``vecnormalize.pkl``)."""
    from .wrappers import FrozenRunningMeanStd

    venv.obs_rms.__class__ = FrozenRunningMeanStd


def train(args) -> int:
    """Train PPO as ``args`` (the ``train.py`` parser's namespace) say; exit status."""
    import torch

    from .callbacks import TrainingMonitor
    from .wrappers import make_venv

    torch.set_num_threads(args.torch_threads)
    mode = args.mode
    hp = hyperparams(mode)
    for k in CLI_OVERRIDES:
        v = getattr(args, k, None)
        if v is not None:
            hp[k] = v
    if args.net is not None:
        hp["net_arch"] = _net(args.net)
    if args.norm_reward is not None:
        hp["norm_reward"] = args.norm_reward
    args.total_timesteps = int(hp["total_timesteps"])
    args.num_envs = int(hp["num_envs"])
    sizes = getattr(args, "team_sizes", None)
    out = args.out or default_out(mode, args.n_quads, sizes)

    # --- configuration and the equilibrium gate (before anything is written)
    try:
        if args.resume and not args.config and os.path.exists(os.path.join(out, "config.json")):
            args.config = os.path.join(out, "config.json")
        config = build_config(args)
        teams = None
        if sizes:                    # the first size's config is the evaluation config
            from slung_env.envs.teams import team_configs

            try:
                teams = team_configs(config, sizes)
            except ValueError as exc:
                raise GateError(f"--team-sizes: {exc}") from None
            config = teams[0]
        if not 0.0 < args.perturb_scale <= 1.0:
            raise GateError(f"--perturb-scale must be in (0, 1], got {args.perturb_scale}")
        ckpt = latest_checkpoint(out) if args.resume else None
        init_from = getattr(args, "init_from", None)
        teacher_name = getattr(args, "teacher", None)
        if getattr(args, "freeze_obs_norm", False) and not (ckpt or init_from or teacher_name):
            where = checkpoints.checkpoint_dir(out)
            raise GateError(FREEZE_NEEDS + (f" (--resume: none in {where})" if args.resume
                                            else ""))
        _check_rollout(hp, args.num_envs * (1 if mode == "central" else
                                            sum(sizes) if sizes else config.n))
        if teacher_name and not ckpt:
            _check_teacher_steps(args, args.num_envs * (1 if mode == "central" else
                                                        sum(sizes) if sizes else config.n))
        print(f"system: n = {config.n}, hover thrusts {np.round(config.hover_thrusts, 4).tolist()} N, "
              f"{config.control_hz:g} Hz control, {config.episode_seconds:g} s episodes")
        drift = equilibrium_gate(config)
        for c in (teams or [])[1:]:
            print(f"team of {c.n}: hover thrusts {np.round(c.hover_thrusts, 4).tolist()} N")
            equilibrium_gate(c)
    except GateError as exc:
        print(f"\nREFUSING TO TRAIN: {exc}", file=sys.stderr)
        return 2
    os.makedirs(out, exist_ok=True)
    # training-only change: smaller perturbations (curriculum). The reward is the env's own;
    # the evaluation config (config.json "env") keeps the protocol's perturbations.
    train_config = config
    if args.perturb_scale < 1:
        train_config = scaled_perturbations(config, args.perturb_scale)

    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    residual = None
    if teacher_name and getattr(args, "residual_scale", None) is not None:
        residual = {"teacher": teacher_name, "scale": float(args.residual_scale)}
    venv, timed, raw = make_venv(train_config, mode, args.num_envs, args.seed, residual,
                                 team_sizes=sizes)
    tb = importlib.util.find_spec("tensorboard") is not None
    tb_dir = os.path.join(out, "tb") if tb else None
    history = {"evals": [], "eval_episodes": args.eval_episodes, "validation_seed": VALIDATION_SEED}
    if ckpt:
        print(f"resuming from {os.path.dirname(ckpt[0])} ({ckpt[2]} steps: model, optimizer, "
              "normalisation statistics and random generators)", flush=True)
        model, venv = checkpoints.load(os.path.dirname(ckpt[0]), venv, device=args.device,
                                       tensorboard_log=tb_dir, env=raw)
        if obs_statistics_frozen(venv):
            print("observation normalisation statistics stay frozen, as in the run resumed "
                  "(--freeze-obs-norm)")
        elif getattr(args, "freeze_obs_norm", False):
            freeze_obs_statistics(venv)
            print("observation normalisation statistics frozen at the checkpoint's "
                  "(--freeze-obs-norm)")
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
        policy_cls, extra = "MlpPolicy", {}
        if mode == "mappo":              # actor: own obs; critic: global state (agents/mappo.py)
            from agents.mappo import MAPPOPolicy

            policy_cls, extra = MAPPOPolicy, {"local_dim": raw.local_dim}
        model = PPO(policy_cls, venv, learning_rate=_schedule(hp), n_steps=hp["n_steps"],
                    batch_size=hp["batch_size"], n_epochs=hp["n_epochs"], gamma=hp["gamma"],
                    gae_lambda=hp["gae_lambda"], clip_range=hp["clip_range"],
                    ent_coef=hp["ent_coef"], vf_coef=hp["vf_coef"],
                    max_grad_norm=hp["max_grad_norm"],
                    policy_kwargs=dict(net_arch=dict(pi=list(hp["net_arch"]), vf=list(hp["net_arch"])),
                                       activation_fn=act, log_std_init=hp["log_std_init"], **extra),
                    tensorboard_log=tb_dir, seed=args.seed, device=args.device, verbose=0)
        if getattr(args, "init_from", None):
            try:
                warm_start(model, venv, args.init_from, train_config)
            except (OSError, ValueError, RuntimeError, GateError) as exc:
                print(f"\nREFUSING TO TRAIN: --init-from {args.init_from}: {exc}", file=sys.stderr)
                return 2
            print(f"initialised from {args.init_from} (weights and normalisation statistics)")
            if getattr(args, "freeze_obs_norm", False):
                freeze_obs_statistics(venv)
                print("observation normalisation statistics frozen (--freeze-obs-norm)")
    model.set_logger(configure(out, ["csv"] + (["tensorboard"] if tb else [])))
    samples = hp["n_steps"] * venv.num_envs
    teacher_record, warmup = None, 0
    if teacher_name:
        from .teacher import dagger, teachers_for

        t_steps = getattr(args, "teacher_steps", None) or 10 * samples
        t_iters = getattr(args, "teacher_iterations", None) or 5
        t_epochs = getattr(args, "teacher_epochs", None) or 10
        warmup = getattr(args, "value_warmup", None)
        warmup = 4 * samples if warmup is None else int(warmup)
        if ckpt:
            print(f"--teacher: resuming, so no DAgger (the checkpoint has its weights)")
            teacher_record = None
        elif residual:
            from .teacher import zero_action_head

            zero_action_head(model.policy)
            print(f"residual policy on the {teacher_name} teacher (scale {residual['scale']:g}):"
                  " the action head starts at 0, so PPO starts from the teacher", flush=True)
            teacher_record = {"teacher": teacher_name, "residual": residual, "timesteps": 0,
                              "wall_s": 0.0, "value_warmup": warmup}
            if getattr(args, "freeze_obs_norm", False):
                print("--freeze-obs-norm: the statistics freeze after the value warm-up")
        else:
            print(f"\nDAgger from the {teacher_name} teacher: {t_steps} timesteps in {t_iters} "
                  f"rounds, {t_epochs} epochs each", flush=True)
            teacher_record = dagger(model, venv, raw, teachers_for(teacher_name, raw, train_config),
                                    t_steps, t_iters, t_epochs, seed=args.seed)
            teacher_record.update(teacher=teacher_name, value_warmup=warmup)
            if getattr(args, "freeze_obs_norm", False):
                freeze_obs_statistics(venv)
                print("observation normalisation statistics frozen at DAgger's "
                      "(--freeze-obs-norm)")

    meta = {"env": config.to_dict(), "mode": mode, "n_quads": config.n,
            **({"team_sizes": list(sizes)} if sizes else {}),
            "train_env": train_config.to_dict() if train_config is not config else None,
            "hyperparameters": {k: (list(v) if isinstance(v, tuple) else v) for k, v in hp.items()},
            "train_args": {k: v for k, v in vars(args).items() if k != "func"},
            "hover_drift": drift, "obs_norm_frozen": obs_statistics_frozen(venv),
            "torch": torch.__version__}
    if teacher_record is not None:
        meta["teacher"] = teacher_record
    if residual is not None:
        meta["residual"] = residual
    write_json(os.path.join(out, "config.json"), meta)

    if args.eval_freq is None:
        args.eval_freq = max(samples, args.total_timesteps // 10)
    monitor = TrainingMonitor(out, config, mode, history, timed, raw,
                              eval_freq=args.eval_freq, eval_episodes=args.eval_episodes,
                              total_timesteps=args.total_timesteps,
                              perturb_scale=args.perturb_scale, curriculum=args.curriculum,
                              max_minutes=args.max_minutes, team_configs=teams)
    ckpt_freq = int(args.checkpoint_freq or max(samples, args.total_timesteps // 10))
    interrupt = _InterruptFlag()
    monitor.residual = residual
    saver = CheckpointSaver(out, raw, ckpt_freq, interrupt)
    parts = [saver, monitor]
    if teacher_record is not None and warmup > 0:
        from .teacher import make_frozen_actor_callback

        def validate_clone():                      # the cloned policy, unless just validated
            if residual and getattr(args, "freeze_obs_norm", False):
                freeze_obs_statistics(venv)
                print("observation normalisation statistics frozen (--freeze-obs-norm)")
            if not history["evals"] or history["evals"][-1]["timesteps"] != model.num_timesteps:
                monitor.validate("teacher")

        parts.insert(0, make_frozen_actor_callback(warmup, validate_clone))
    callbacks = CallbackList(parts)
    remaining = args.total_timesteps - model.num_timesteps
    print(f"\nPPO ({mode}): {args.num_envs} systems -> {venv.num_envs} SB3 envs, {samples} samples "
          f"per update, {args.total_timesteps} timesteps ({remaining} to go); output in {out}"
          + ("" if tb else "  [tensorboard not installed: no TB logs]"), flush=True)
    t_train = time.perf_counter()
    if remaining > 0:
        with interrupt:
            model.learn(remaining, callback=callbacks, progress_bar=args.progress,
                        reset_num_timesteps=not ckpt)
    if interrupt.set:
        print(f"\ninterrupted (SIGINT): checkpoint {saver.last} saved; continue with --resume",
              file=sys.stderr)
        model.logger.close()
        venv.close()
        return 130
    monitor.validate("final")
    model.logger.close()                # flush and close progress.csv (and TB) before reading it
    train_seconds = time.perf_counter() - t_train
    thr = monitor.stats()
    thr["train_call_s"] = round(train_seconds, 1)
    thr["time_to_95"] = history.get("time_to_95")
    thr["torch_threads"] = args.torch_threads
    if teacher_record is not None:      # DAgger ran before PPO: its time is not in wall_s
        thr["teacher_timesteps"] = teacher_record["timesteps"]
        thr["teacher_wall_s"] = teacher_record["wall_s"]
    thr["loadavg_1min_at_end"] = round(os.getloadavg()[0], 2)
    write_json(os.path.join(out, "throughput.json"), thr)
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
    atomic_copy(src[0], os.path.join(out, "model.zip"))
    atomic_copy(src[1], os.path.join(out, "vecnormalize.pkl"))
    meta["selected"] = {"from": "best" if use_best else "last",
                        "timesteps": best["timesteps"] if use_best else int(model.num_timesteps),
                        "validation": best["key"] if use_best else history["evals"][-1]["success_rate"]}
    meta["throughput"] = thr
    write_json(os.path.join(out, "config.json"), meta)
    print(f"model.zip <- {meta['selected']['from']} model ({meta['selected']['timesteps']} steps)")
    plot_learning_curve(out, history, os.path.join(out, "learning_curve.png"))
    venv.close()
    # the run's own final evaluation is its record (eval.json), whatever its episode count
    return run_eval(out, args.final_episodes, EVAL_SEED, os.path.join(out, "eval.json"),
                    gif=not args.no_gif)
