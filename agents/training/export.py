"""Ship a run's policy: ``export_run(RUN_DIR, agents/pretrained/<name>)``.

Nothing is lost: the source is only read (an export onto itself, or between nested
directories, is refused), the export is built in a temporary directory beside ``dst`` and
moved in only when complete, and ``dst`` may be new, empty or an earlier exported policy
(which it replaces as a whole: its shipped files that the new export lacks are removed, so
no record of the old policy stays beside the new model).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import zipfile

#: What a shipped (pretrained) policy directory holds besides the slim model.
EXPORT_FILES = ("vecnormalize.pkl", "config.json", "eval.json", "eval_log.json",
                "throughput.json", "learning_curve.png", "episode.gif")


class ExportError(ValueError):
    """The export is refused (the message says why); nothing was written."""


def check_export(src: str, dst: str) -> None:
    """``ExportError`` unless ``src`` holds a loadable policy's files
    (``agents.ppo.read_policy_meta``) and ``dst`` is a separate directory that is new,
    empty or an earlier export (it holds ``model.zip``)."""
    from agents.ppo import PolicyDirError, read_policy_meta
    from .flags import same_or_nested

    try:
        read_policy_meta(src)
    except PolicyDirError as exc:
        raise ExportError(str(exc)) from None
    if os.path.exists(dst) and not os.path.isdir(dst):
        raise ExportError(f"{dst}: exists and is not a directory")
    if same_or_nested(src, dst):
        raise ExportError(f"SRC {src} and DST {dst} must be separate directories (neither "
                          "inside the other): the export would overwrite its own source")
    if os.path.isdir(dst) and os.listdir(dst) and not os.path.isfile(
            os.path.join(dst, "model.zip")):
        raise ExportError(f"{dst}: a non-empty directory that is not an exported policy (no "
                          "model.zip); give a new or empty directory")


def _stage(src: str, stage: str) -> list:
    """Write the export of ``src`` into the directory ``stage``; the names written."""
    from agents.ppo import slim_model_zip

    slim_model_zip(os.path.join(src, "model.zip"), os.path.join(stage, "model.zip"))
    names = ["model.zip"]
    for f in EXPORT_FILES:
        if os.path.exists(os.path.join(src, f)):
            shutil.copyfile(os.path.join(src, f), os.path.join(stage, f))
            names.append(f)
    return names


def _move_in(stage: str, dst: str, names: list) -> None:
    """Move the staged files into ``dst`` (each ``os.replace``: atomic per file); remove
    ``dst``'s shipped files that the new export does not bring."""
    os.makedirs(dst, exist_ok=True)
    for f in names:
        os.replace(os.path.join(stage, f), os.path.join(dst, f))
    for f in EXPORT_FILES:
        if f not in names and os.path.exists(os.path.join(dst, f)):
            os.remove(os.path.join(dst, f))


def export_run(src: str, dst: str) -> int:
    """Copy a run directory's policy into ``dst`` (e.g. ``agents/pretrained/<name>``):
    a slim ``model.zip`` (no optimizer / buffers; evaluation only), the normalisation
    statistics, config.json, eval.json, the curve and the GIF. Exit status: 0, or 2 with
    the reason where ``check_export`` refuses or the source's model cannot be read
    (then nothing was written)."""
    try:
        check_export(src, dst)
    except ExportError as exc:
        print(f"train.py export: error: {exc}", file=sys.stderr)
        return 2
    parent = os.path.dirname(os.path.abspath(dst))
    os.makedirs(parent, exist_ok=True)
    stage = tempfile.mkdtemp(prefix=".export_", dir=parent)
    try:
        try:
            names = _stage(src, stage)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            print(f"train.py export: error: {src} could not be exported ({type(exc).__name__}: "
                  f"{exc}); nothing was written", file=sys.stderr)
            return 2
        try:
            _move_in(stage, dst, names)
        except OSError as exc:
            print(f"train.py export: error: moving the export into {dst} failed ({exc})",
                  file=sys.stderr)
            return 2
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    size = sum(os.path.getsize(os.path.join(dst, f)) for f in os.listdir(dst))
    print(f"exported {src} -> {dst} ({size / 1e3:.0f} kB)")
    return 0
