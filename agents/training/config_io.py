"""The training run's EnvConfig (from --config / CLI flags) and its JSON outputs."""

from __future__ import annotations

import json

import numpy as np

from slung_env.config import EnvConfig

from .files import atomic_write
from .gate import GateError


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def load_config_file(path: str) -> dict:
    """An EnvConfig dict from a JSON file: ``EnvConfig.to_dict()`` or a run's config.json."""
    with open(path) as fh:
        d = json.load(fh)
    if isinstance(d, dict) and "env" in d and isinstance(d["env"], dict):
        d = d["env"]
    if not isinstance(d, dict):
        raise GateError(f"{path}: expected a JSON object of EnvConfig fields")
    return d


def parse_sets(items) -> dict:
    """``{field: value}`` of ``--set FIELD=VALUE`` items (a JSON value, else the text; in
    order, a later one of the same field wins). ``GateError`` for an item without ``=``.
    The fields and values are checked where they are applied (``configured``)."""
    over = {}
    for item in items or []:
        if "=" not in item:
            raise GateError(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        over[k.strip()] = _parse_value(v)
    return over


def flag_overrides(args, base: dict | None = None) -> dict:
    """The EnvConfig keywords the CLI flags give (``--task``, ``--n-quads``,
    ``--control-hz``, ``--episode-seconds``, ``--preset``, ``--action-mode``, every
    ``--set FIELD=VALUE``), flat, as ``EnvConfig.make`` takes them.

    ``--control-hz HZ`` keeps the physics step of ``base`` (the ``--config`` fields; the
    default config's 5 ms without one): it sets ``substeps`` to ``1 / (HZ dt)``, and
    refuses a rate that is not a whole fraction of the physics rate. ``--set substeps=K``
    given beside it rules instead."""
    over = {}
    if getattr(args, "task", None) is not None:
        over["task"] = args.task
    if args.n_quads is not None:
        over["n"] = args.n_quads
    if args.episode_seconds is not None:
        over["episode_seconds"] = args.episode_seconds
    for flag in ("preset", "action_mode"):
        if getattr(args, flag, None) is not None:
            over[flag] = getattr(args, flag)
    over.update(parse_sets(args.set))
    if args.control_hz is not None:
        over["control_hz"] = args.control_hz
        if "substeps" not in over:
            over["substeps"] = _substeps_keeping_dt(args.control_hz, base)
    return over


def _substeps_keeping_dt(hz, base: dict | None) -> int:
    """The substeps that keep ``base``'s physics step at ``hz`` control (``--control-hz``)."""
    try:
        dt = (_make(base) if base else EnvConfig()).physics_dt
    except (ValueError, TypeError, KeyError) as exc:
        raise GateError(f"invalid configuration: {exc}") from exc
    k = 1.0 / (float(hz) * dt)
    if not (np.isfinite(k) and round(k) >= 1 and abs(k - round(k)) < 1e-9 * k):
        raise GateError(f"--control-hz {hz:g} is not a whole fraction of the physics rate "
                        f"({1.0 / dt:g} Hz, a {1000.0 * dt:g} ms step): pick a rate that "
                        f"divides it, or give --set substeps=K beside it (physics step "
                        f"1 / ({hz:g} K) s)")
    return int(round(k))


def _with_params(d: dict) -> dict:
    """``d`` with a ``params`` dict as a ``SystemParams`` (giving ``n`` where none is set)."""
    d = dict(d)
    if isinstance(d.get("params"), dict):
        from slung_env.params import SystemParams

        d.setdefault("n", len(d["params"]["rho"]))
        d["params"] = SystemParams.from_dict(d["params"])
    return d


def _make(base: dict, over: dict | None = None) -> EnvConfig:
    """``EnvConfig.make`` of ``base`` (``--config`` fields: flat, or ``to_dict()``'s groups)
    with the flat keywords ``over`` applied on top (a ``preset`` or ``task`` among them
    replaces the base's realism group or task, as ``EnvConfig.replace`` does)."""
    return EnvConfig.make(_with_params(base), **_with_params(over or {}))


def configured(base: dict, over: dict) -> EnvConfig:
    """The EnvConfig of ``base`` (EnvConfig fields, flat or grouped: a ``--config`` file, a
    run's config.json ``env``) with the flat keywords ``over`` (``flag_overrides``,
    ``parse_sets``), validated as a training run's (``EnvConfig.check``): ``GateError``
    naming the field and its allowed values. ``train.py`` and ``train.py eval --set``
    both build their configs here."""
    try:
        return _make(base, over).check()
    except (ValueError, TypeError, KeyError) as exc:
        raise GateError(f"invalid configuration: {exc}") from exc


def build_config(args) -> EnvConfig:
    """The evaluation EnvConfig of a training run (full perturbations), validated."""
    base = load_config_file(args.config) if args.config else {}
    return configured(base, flag_overrides(args, base))


def scaled_perturbations(config: EnvConfig, scale: float) -> EnvConfig:
    """The config with every reset perturbation multiplied by ``scale``."""
    return config.replace(reset=config.reset.scaled(scale))


def write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON (numpy values allowed), atomically; make the folder.
    A directory at ``path`` is refused (``IsADirectoryError``) before anything is written."""
    text = json.dumps(obj, indent=2, default=_json_default)
    atomic_write(str(path), lambda fh: fh.write(text.encode()))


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
