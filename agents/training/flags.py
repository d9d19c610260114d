"""The table of ``train.py``'s value flags (name -> kind, allowed range, meaning) and the
argparse ``type=`` callables built from it.

Every numeric flag of ``train.py``, ``train.py eval`` and ``train.py export`` is checked
from ``NUMBERS`` when the command line is parsed, before any work starts: a value outside
its range (NaN and infinities included) is argparse's own refusal, exit status 2, naming
the flag and the range, e.g. ``train.py: error: argument --gamma: must be a number in
[0, 1] (discount factor), got 2.0``. The path and list flags have checkers of their own
(``net_arch``, ``device``, ``config_file``, ``policy_dir``, ``out_dir``, ``json_path``).

No numpy / torch here: importing the command line stays light (see ``cli``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
from dataclasses import dataclass

INF = math.inf


@dataclass(frozen=True)
class Number:
    """A numeric flag: ``kind`` "int" or "float", the closed range [low, high] (``low_open``
    / ``high_open`` make an end open; an infinite end is always open), its meaning."""

    kind: str
    low: float
    high: float
    meaning: str
    low_open: bool = False
    high_open: bool = False

    def rule(self) -> str:
        """The range in words, e.g. "an integer >= 1", "a number in (0, 1]"."""
        what = "an integer" if self.kind == "int" else "a number"
        lo = "(" if self.low_open or self.low == -INF else "["
        hi = ")" if self.high_open or self.high == INF else "]"
        low, high = self._show(self.low), self._show(self.high)
        if self.high == INF and self.low != -INF:
            text = f"{what} {'>' if lo == '(' else '>='} {low}"
        elif self.low == -INF and self.high != INF:
            text = f"{what} {'<' if hi == ')' else '<='} {high}"
        else:
            text = f"{what} in {lo}{low}, {high}{hi}"
        return f"{text} ({self.meaning})"

    def _show(self, x: float) -> str:
        """An end of the range as written in the messages (integers in full)."""
        return str(int(x)) if self.kind == "int" and math.isfinite(x) else f"{x:g}"

    def _value(self, text: str):
        """``text`` as this flag's kind (an integer may be written 3e6), or None."""
        try:
            v = float(text)
        except (TypeError, ValueError):
            return None
        if self.kind == "float":
            return v
        return int(v) if math.isfinite(v) and v.is_integer() else None

    def contains(self, v: float) -> bool:
        """Whether ``v`` (finite) lies in the range."""
        above = v > self.low if self.low_open else v >= self.low
        below = v < self.high if self.high_open else v <= self.high
        return above and below

    def __call__(self, text: str):
        """argparse ``type=``: the value of ``text``, or ``ArgumentTypeError``."""
        v = self._value(text)
        if self.kind == "int" and v is not None and str(text).strip().lstrip("+-").isdigit():
            v = int(text)               # exact, however many digits
        if v is None or not math.isfinite(v) or not self.contains(v):
            raise argparse.ArgumentTypeError(f"must be {self.rule()}, got {text!r}")
        return v


def _int(low, meaning, high=INF):
    return Number("int", low, high, meaning)


def _float(low, meaning, high=INF, low_open=False, high_open=False):
    return Number("float", low, high, meaning, low_open, high_open)


#: Every numeric flag of the three commands, by command ("train", its "rllib" group,
#: "eval") and flag.
NUMBERS = {
    "train": {
        "--n-quads": _int(1, "quads per system"),
        "--team-sizes": _int(1, "quads per system, one batch per size"),
        "--total-timesteps": _int(1, "SB3 timesteps"),
        "--num-envs": _int(1, "parallel systems"),
        "--seed": _int(0, "numpy's seed range; SB3 seeds np.random with it", 2 ** 32 - 1),
        "--max-minutes": _float(0, "minutes; 0: no cap"),
        "--torch-threads": _int(1, "torch threads"),
        "--control-hz": _float(0, "actions per second, Hz", low_open=True),
        "--episode-seconds": _float(0, "seconds", low_open=True),
        "--perturb-scale": _float(0, "scale of the training perturbations", 1, low_open=True),
        "--curriculum": _float(0, "fraction of training", 1),
        "--n-steps": _int(1, "steps per sub-env and update"),
        "--batch-size": _int(2, "minibatch size; SB3 needs > 1"),
        "--n-epochs": _int(1, "passes per update"),
        "--learning-rate": _float(0, "Adam step size; 0 keeps the weights", 1),
        "--gamma": _float(0, "discount factor", 1),
        "--gae-lambda": _float(0, "GAE lambda", 1),
        "--clip-range": _float(0, "PPO ratio clip", low_open=True),
        "--ent-coef": _float(0, "entropy bonus weight"),
        "--log-std-init": _float(-20, "log of the initial action std", 2),
        "--eval-freq": _int(1, "timesteps between validations"),
        "--eval-episodes": _int(1, "validation episodes"),
        "--final-episodes": _int(1, "final evaluation episodes"),
        "--checkpoint-freq": _int(1, "timesteps between checkpoints"),
        "--teacher-steps": _int(1, "SB3 timesteps of DAgger rollouts"),
        "--teacher-iterations": _int(1, "DAgger rounds"),
        "--teacher-epochs": _int(1, "fitting passes over the aggregate per DAgger round"),
        "--value-warmup": _int(0, "PPO timesteps with the actor frozen; 0: none"),
        "--residual-scale": _float(0, "action units per unit of policy output", 2,
                                   low_open=True),
    },
    # the --backend rllib group (slung_env.integrations.rllib.add_arguments): its flags
    # get these checkers once added (cli._checked_from_table)
    "rllib": {
        "--num-env-runners": _int(0, "remote env runners"),
        "--envs-per-runner": _int(1, "env copies per runner"),
        "--rollout-fragment-length": _int(1, "env steps per copy per iteration"),
        "--iterations": _int(0, "PPO iterations; 0: until --max-minutes"),
        "--rllib-eval-episodes": _int(0, "evaluation episodes; 0: none"),
    },
    "eval": {
        "--episodes": _int(1, "evaluation episodes"),
        "--seed": _int(0, "the first episode's seed"),
    },
}


def number(command: str, flag: str) -> Number:
    """The ``type=`` checker of ``flag`` of ``command`` (a ``NUMBERS`` entry)."""
    return NUMBERS[command][flag]


def help_text(command: str, flag: str, text: str | None = None) -> str:
    """``text`` (default: the flag's meaning) followed by its range, for ``--help``."""
    spec = NUMBERS[command][flag]
    rule = spec.rule()
    return f"{text}; {rule}" if text else rule


# ----------------------------------------------------------------------------- other flags
def _refuse(message: str):
    raise argparse.ArgumentTypeError(message)


def net_arch(text: str) -> str:
    """``--net``: comma-separated hidden layer sizes, each an integer in [1, 4096]."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or not all(re.fullmatch(r"\d+", p) and 1 <= int(p) <= 4096 for p in parts):
        _refuse(f"must be hidden layer sizes, comma-separated integers in [1, 4096] "
                f"(e.g. 128,128), got {text!r}")
    return ",".join(parts)


_DEVICE = re.compile(r"^(cpu|auto|mps|cuda(:\d+)?)$")


def device(text: str) -> str:
    """``--device``: a torch device name: cpu, auto, mps, cuda or cuda:N."""
    if not _DEVICE.match(str(text)):
        _refuse(f"must be a torch device (cpu, auto, cuda, cuda:N or mps), got {text!r}")
    return text


def config_file(path: str) -> str:
    """``--config``: a readable JSON file holding an object (EnvConfig fields or a run's
    config.json); its fields are checked when the config is built."""
    if not os.path.isfile(path):
        _refuse(f"no such file: {path!r}")
    try:
        with open(path) as fh:
            d = json.load(fh)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        _refuse(f"{path}: not a readable JSON file ({exc})")
    if not isinstance(d, dict):
        _refuse(f"{path}: expected a JSON object of EnvConfig fields, got "
                f"{type(d).__name__}")
    return path


def policy_dir(path: str) -> str:
    """``--init-from``: a directory holding ``model.zip`` and ``vecnormalize.pkl``."""
    if not os.path.isdir(path):
        _refuse(f"no such directory: {path!r}")
    for name in ("model.zip", "vecnormalize.pkl"):
        if not os.path.isfile(os.path.join(path, name)):
            _refuse(f"{path}: no {name} (a trained run or exported policy has one)")
    return path


def out_dir(path: str) -> str:
    """``--out``: a directory (made if new); an existing file is refused."""
    if os.path.exists(path) and not os.path.isdir(path):
        _refuse(f"{path!r} exists and is not a directory")
    return path


#: A run's own records, which ``train.py eval --json`` never writes over.
RUN_RECORDS = ("config.json", "eval_log.json", "throughput.json", "manifest.json")


def json_path(path: str) -> str:
    """``eval --json``: a new file, or an earlier result (an existing ``.json`` file that is
    not one of a run's own records ``RUN_RECORDS``); never a directory."""
    if os.path.isdir(path):
        _refuse(f"{path!r} is a directory; give a file name")
    if os.path.lexists(path):
        if not os.path.isfile(path) or not path.endswith(".json"):
            _refuse(f"{path!r} exists and is not a .json result; it is not replaced")
        if os.path.basename(path) in RUN_RECORDS:
            _refuse(f"{path!r} is a run's record ({', '.join(RUN_RECORDS)}); it is not "
                    "replaced")
    parent = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        _refuse(f"{path!r}: {parent} is not a directory")
    return path


#: The refusal of ``--freeze-obs-norm`` without statistics to freeze.
FREEZE_NEEDS = ("--freeze-obs-norm needs --init-from DIR, or --resume of a run with a "
                "checkpoint, or --teacher NAME (statistics to freeze: DIR's, the "
                "checkpoint's, or those of the DAgger rollouts)")

#: The flags that only mean something with ``--teacher``.
TEACHER_FLAGS = ("--teacher-steps", "--teacher-iterations", "--teacher-epochs",
                 "--value-warmup", "--residual-scale")

#: The DAgger flags, which a residual run (``--residual-scale``) does not use.
DAGGER_FLAGS = ("--teacher-steps", "--teacher-iterations", "--teacher-epochs")


def default_out(mode: str, n_quads: int | None, team_sizes=None) -> str:
    """The output directory of a run without ``--out``: ``runs/<mode>_n<n>``, or
    ``runs/<mode>_n<n0>-<n1>-...`` over ``--team-sizes``."""
    if team_sizes:
        return os.path.join("runs", f"{mode}_n" + "-".join(str(k) for k in team_sizes))
    return os.path.join("runs", f"{mode}_n{n_quads or 3}")


def same_or_nested(a: str, b: str) -> bool:
    """Whether directories ``a`` and ``b`` are the same or one lies inside the other."""
    ra, rb = os.path.realpath(a), os.path.realpath(b)
    return ra == rb or ra.startswith(rb + os.sep) or rb.startswith(ra + os.sep)


__all__ = ["FREEZE_NEEDS", "NUMBERS", "TEACHER_FLAGS", "Number", "RUN_RECORDS", "config_file", "default_out",
           "device", "help_text", "json_path", "net_arch", "number", "out_dir", "policy_dir", "same_or_nested"]
