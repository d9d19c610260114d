"""The ``train.py`` command line: ``main(argv)`` dispatches to train / eval / export.

Importing this module sets the thread environment (before numpy / numba / torch are
imported, which happens only inside the commands): see ``configure_threads``.
"""

from __future__ import annotations

import os


def configure_threads() -> None:
    """Thread settings, before numpy / numba / torch are imported. The physics kernels
    (numba) and torch both use thread pools; with numba's OpenMP layer, its spinning worker
    threads and torch's fight for the 2 cores (measured: a 192 x 128 tanh layer went from
    0.1 ms to ~8 ms after the first parallel env step). The workqueue layer does not spin.
    Explicit settings in the environment win."""
    os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


configure_threads()

import argparse  # noqa: E402
import os.path  # noqa: E402
import sys  # noqa: E402

from . import flags as F  # noqa: E402

#: The train parser's description (the first line of train.py's usage text).
DESCRIPTION = "Train and evaluate PPO policies for the slung-payload tasks (default: hover)."


#: The mode a run trains when ``--mode`` is not given, per backend: SB3's default is the
#: central policy, the fastest to learn (docs/training.md, "Time to policy"); RLlib's is the
#: shared policy (it trains ``central`` too, on the batched vector env).
DEFAULT_MODE = {"sb3": "central", "rllib": "shared"}


def _number(group, command: str, flag: str, default=None, text: str | None = None, **kw):
    """Add the numeric ``flag`` of ``command``: its type and range from ``flags.NUMBERS``,
    the range appended to ``text`` in the help."""
    group.add_argument(flag, type=F.number(command, flag), default=default,
                       help=F.help_text(command, flag, text), **kw)


def _train_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="train.py", description=DESCRIPTION,
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Evaluate: python train.py eval DIR [--episodes N] "
                                        "[--seed S] [--json PATH] [--set FIELD=VALUE ...]")
    g = ap.add_argument_group("run")
    g.add_argument("--mode", choices=("shared", "central", "mappo"), default=None,
                   help="central (the default: ~1 min to 95 %% success on 2 cores): one policy on "
                        "the global state, 4n actions; shared (the default of --backend rllib): "
                        "one policy per quad on its own obs (parameter sharing); mappo: shared "
                        "actors on own obs, a critic on the global state")
    g.add_argument("--backend", choices=("sb3", "rllib"), default="sb3",
                   help="sb3 (default): Stable-Baselines3 in this process; rllib: PPO on a Ray "
                        "cluster, shared or central (slung_env/integrations/rllib.py, extra rllib)")
    g.add_argument("--task", default=None,
                   help="registered task name (slung_env.task_names(); default hover)")
    _number(g, "train", "--n-quads", text="number of quads (default 3)")
    _number(g, "train", "--team-sizes", nargs="+", metavar="N",
            text="train one shared policy on teams of these sizes at once (--mode shared, "
                 "needs --set neighbors=K: one batch per size in one VecEnv, "
                 "slung_env/envs/teams.py; validated on each size, evaluated on the first)")
    _number(g, "train", "--total-timesteps",
            text="SB3 timesteps (shared: n per system step); default per mode")
    _number(g, "train", "--num-envs", text="number of parallel systems B")
    _number(g, "train", "--seed", 0)
    g.add_argument("--out", type=F.out_dir, default=None,
                   help="output directory (default runs/<mode>_n<n>)")
    g.add_argument("--device", type=F.device, default="cpu",
                   help="torch device: cpu (default) or auto")
    g.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --out")
    g.add_argument("--init-from", type=F.policy_dir, default=None, metavar="DIR",
                   help="start from a trained run or exported policy DIR (its model.zip "
                        "weights and vecnormalize.pkl statistics; same mode and network), "
                        "e.g. fine-tune a plain policy under --preset realistic")
    g.add_argument("--freeze-obs-norm", action="store_true",
                   help="keep the observation normalisation statistics fixed (the return "
                        "statistics still adapt): with --init-from, DIR's while fine-tuning; "
                        "with --resume, the checkpoint's from there on. --resume continues a "
                        "run as it was saved: statistics frozen there stay frozen, with or "
                        "without the flag")
    _number(g, "train", "--max-minutes", 0.0,
            text="cap the training wall time (default 0: no cap): the learning rate anneals "
                 "over the cap too, and the best-validated model is kept; the final "
                 "evaluation still runs")
    _number(g, "train", "--torch-threads", 1,
            text="torch threads (default 1: measured faster than 2 on the shared 2-core box)")
    g.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    g.add_argument("--no-gif", action="store_true")
    g = ap.add_argument_group("teacher (DAgger, then PPO from its weights: "
                              "agents/training/teacher.py, docs/training.md)")
    g.add_argument("--teacher", choices=("geometric",), default=None,
                   help="fit the actor to this teacher by DAgger before PPO: geometric (the "
                        "classical controller, agents/geometric.py; its realism gains where "
                        "the preset is on)")
    _number(g, "train", "--teacher-steps", None,
            text="SB3 timesteps of DAgger rollouts (default 10 rollouts' worth: 10 x "
                 "n_steps x the SB3 envs); not counted in --total-timesteps")
    _number(g, "train", "--teacher-iterations", None,
            text="DAgger rounds (default 5); round k executes the teacher with "
                 "probability 0.5**k, else the student")
    _number(g, "train", "--teacher-epochs", None,
            text="fitting passes over the aggregated data per round (default 10)")
    _number(g, "train", "--value-warmup", None,
            text="the first PPO timesteps run with the actor frozen, so the critic learns "
                 "the cloned policy's value first (default 4 rollouts' worth)")
    _number(g, "train", "--residual-scale", None,
            text="instead of DAgger, a residual policy: the env executes clip(teacher + S x "
                 "policy output), the policy's action head starts at 0 (PPO starts from the "
                 "teacher) and evaluation adds the teacher back (config.json 'residual')")
    g = ap.add_argument_group("environment")
    g.add_argument("--config", default=None,
                   help="JSON of EnvConfig fields (or a run's config.json)")
    _number(g, "train", "--control-hz",
            text="actions per second (default 25), keeping the physics step (5 ms, "
                 "or --config's): the substeps become 1 / (hz x step), e.g. 2 at "
                 "100 Hz; a rate that does not divide the physics rate needs --set "
                 "substeps=K too")
    _number(g, "train", "--episode-seconds")
    _number(g, "train", "--perturb-scale", 1.0,
            text="scale of the TRAINING reset perturbations (evaluation always uses the "
                 "config's own); with --curriculum it is the starting scale")
    _number(g, "train", "--curriculum", 0.0,
            text="ramp the perturbation scale linearly to 1 over this fraction of training")
    g.add_argument("--preset", default=None,
                   help="realism preset for training and evaluation, e.g. realistic "
                        "(slung_env.config.REALISM_PRESETS; docs/realism.md)")
    g.add_argument("--action-mode", default=None,
                   help="action abstraction: normalized (default), physical, ctbr, ctatt, "
                        "rotor_thrusts")
    g.add_argument("--set", action="append", metavar="FIELD=VALUE",
                   help="any EnvConfig field, e.g. --set w_position=4 (repeatable; JSON values)")
    g = ap.add_argument_group("PPO (defaults: agents/training/hyperparams.json)")
    for flag in ("--n-steps", "--batch-size", "--n-epochs", "--learning-rate", "--gamma",
                 "--gae-lambda", "--clip-range", "--ent-coef", "--log-std-init"):
        _number(g, "train", flag)
    g.add_argument("--lr-schedule", choices=("linear", "constant"), default=None)
    g.add_argument("--net", type=F.net_arch, default=None, help="hidden sizes, e.g. 128,128")
    g.add_argument("--norm-reward", dest="norm_reward", action="store_true", default=None)
    g.add_argument("--no-norm-reward", dest="norm_reward", action="store_false")
    g = ap.add_argument_group("evaluation")
    _number(g, "train", "--eval-freq",
            text="validation every this many timesteps (default total / 10)")
    _number(g, "train", "--eval-episodes", 50, text="validation episodes (default 50)")
    _number(g, "train", "--final-episodes", 100, text="final evaluation episodes (default 100)")
    _number(g, "train", "--checkpoint-freq",
            text="timesteps between crash-safe checkpoints (default total / 10; see "
                 "agents/training/checkpoints.py)")
    from slung_env.integrations.rllib import add_arguments

    add_arguments(ap)
    _checked_from_table(ap, "rllib")
    return ap


def _checked_from_table(ap: argparse.ArgumentParser, group: str) -> None:
    """Give the flags another module added (``group``'s of ``flags.NUMBERS``) the table's
    checker as ``type`` and its range in the help."""
    table = F.NUMBERS[group]
    for action in ap._actions:
        flag = next((o for o in action.option_strings if o in table), None)
        if flag is not None:
            action.type = table[flag]
            action.help = F.help_text(group, flag, action.help)


def _eval_parser() -> argparse.ArgumentParser:
    from slung_env.evaluation import EVAL_SEED

    ap = argparse.ArgumentParser(prog="train.py eval",
                                 description="Evaluate a run directory: the PPO policy and every "
                                             "registered baseline (agents/registry.py), on "
                                             "seeded perturbed hovers.")
    ap.add_argument("dir", help="run directory (model.zip, vecnormalize.pkl, config.json)")
    _number(ap, "eval", "--episodes", 100, text="default 100")
    _number(ap, "eval", "--seed", EVAL_SEED, text=f"first seed (default {EVAL_SEED})")
    ap.add_argument("--json", type=F.json_path, default=None,
                    help="where to write the results (default DIR/eval.json); an existing "
                         "file is replaced only if it is an earlier .json result")
    ap.add_argument("--gif", action="store_true", help="also write DIR/episode.gif")
    ap.add_argument("--no-baselines", action="store_true")
    ap.add_argument("--task", default=None,
                    help="evaluate on this registered task (default: the run's own task)")
    ap.add_argument("--preset", default=None,
                    help="evaluate under this realism preset, e.g. realistic (default: the run's "
                         "own realism); the results go to their own eval_*.json")
    ap.add_argument("--set", action="append", metavar="FIELD=VALUE",
                    help="evaluate with this EnvConfig field changed, e.g. --set "
                         "failure_mode=release (repeatable; JSON values; checked as "
                         "train.py --set is). A change of the policy's observation or action "
                         "size (n, the task's options, the action mode, ...) is refused. The "
                         "results, with the changed config, go to DIR/eval_<task>_<FIELD>="
                         "<VALUE>_seed<S>_episodes<N>.json or --json (never DIR/eval.json)")
    return ap


def _export_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="train.py export",
                                 description="Ship a run's policy (slim model.zip + stats).")
    ap.add_argument("src")
    ap.add_argument("dst")
    return ap


def _check_train(ap: argparse.ArgumentParser, args) -> None:
    """The checks between flags (each flag's own range is its ``type=``): refused through
    ``ap.error`` (exit status 2) before any work."""
    if args.config and args.backend == "sb3":   # (rllib refuses --config: see main)
        try:
            F.config_file(args.config)
        except argparse.ArgumentTypeError as exc:
            ap.error(f"argument --config: {exc}")
    if args.freeze_obs_norm and not (args.init_from or args.resume or args.teacher):
        ap.error(F.FREEZE_NEEDS)
    if args.teacher is None:
        given = [f for f in F.TEACHER_FLAGS if getattr(args, f[2:].replace("-", "_")) is not None]
        if given:
            ap.error(f"argument {given[0]}: needs --teacher NAME (a teacher to learn from)")
    elif args.backend != "sb3":
        ap.error("argument --teacher: only with --backend sb3")
    elif args.residual_scale is not None and any(
            getattr(args, f[2:].replace("-", "_")) is not None for f in F.DAGGER_FLAGS):
        given = next(f for f in F.DAGGER_FLAGS if getattr(args, f[2:].replace("-", "_")) is not None)
        ap.error(f"argument {given}: not with --residual-scale (a residual run has no DAgger)")
    elif args.init_from:
        ap.error("argument --teacher: not with --init-from (DAgger starts from a fresh "
                 "network)")
    if args.team_sizes is not None:
        if args.mode != "shared" or args.backend != "sb3":
            ap.error("argument --team-sizes: only with --mode shared and --backend sb3 (one "
                     "parameter-sharing policy over every team size)")
        if args.n_quads is not None:
            ap.error("argument --team-sizes: not with --n-quads (the sizes are the team sizes)")
        if args.residual_scale is not None:
            ap.error("argument --team-sizes: not with --residual-scale (a residual policy "
                     "needs its teacher at execution, for one team size)")
        if len(set(args.team_sizes)) != len(args.team_sizes):
            ap.error(f"argument --team-sizes: the sizes must be distinct, got {args.team_sizes}")
    if args.init_from and args.out and \
            os.path.realpath(args.init_from) == os.path.realpath(args.out):
        ap.error(f"--out {args.out} is --init-from's directory: training would replace the "
                 "policy it starts from; give another --out")


def main(argv=None) -> int:
    """``train.py [train flags]``, ``train.py eval DIR ...`` or ``train.py export SRC DST``;
    returns the exit status: 2 with argparse's message for a refused flag (0 for
    ``--help``), also when called in-process."""
    try:
        return _dispatch(argv)
    except SystemExit as exc:           # argparse's refusal or --help
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)


def _dispatch(argv=None) -> int:
    """``main``'s work: parse, check, run the command."""
    configure_threads()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "eval":
        a = _eval_parser().parse_args(argv[1:])
        import torch

        from .evaluate import run_eval

        torch.set_num_threads(1)
        return run_eval(a.dir, a.episodes, a.seed, a.json, gif=a.gif, baselines=not a.no_baselines,
                        task=a.task, preset=a.preset, sets=a.set)
    if argv and argv[0] == "export":
        a = _export_parser().parse_args(argv[1:])
        from .export import export_run

        return export_run(a.src, a.dst)
    ap = _train_parser()
    args = ap.parse_args(argv)
    if args.mode is None:
        args.mode = DEFAULT_MODE["rllib" if args.backend == "rllib" else "sb3"]
    if args.backend == "sb3" and args.out is None:
        args.out = F.default_out(args.mode, args.n_quads, args.team_sizes)
    _check_train(ap, args)
    if args.backend == "rllib":
        from slung_env.integrations import MissingExtraError
        from slung_env.integrations.rllib import main_from_args

        from .config_io import build_config, flag_overrides
        from .gate import GateError

        if args.mode not in ("shared", "central"):
            print("--backend rllib trains --mode shared or central", file=sys.stderr)
            return 2
        if args.config:
            print("--backend rllib takes the environment from flags (--set FIELD=VALUE, "
                  "--control-hz, --preset, ...), not --config", file=sys.stderr)
            return 2
        try:
            build_config(args)              # the SB3 route's validation of the same flags
        except GateError as exc:
            print(exc, file=sys.stderr)
            return 2
        args.env_overrides = flag_overrides(args)
        try:
            return main_from_args(args)
        except MissingExtraError as exc:
            print(f"\n{exc}", file=sys.stderr)
            return 2
    from .run import train

    return train(args)
