"""Ship a run's policy: ``export_run(RUN_DIR, agents/pretrained/<name>)``."""

from __future__ import annotations

import os
import shutil
import sys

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
