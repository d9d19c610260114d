"""The machine and library versions a benchmark ran on, for its report (one place)."""

from __future__ import annotations

import contextlib
import importlib
import os
import platform
import subprocess
import tempfile


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def threading_layer() -> str:
    import numba

    try:
        return numba.threading_layer()
    except ValueError:  # no parallel function has run yet
        return f"(not initialised; configured: {numba.config.THREADING_LAYER})"


def machine_info(modules=("numpy", "numba", "scipy")) -> dict:
    """CPU model, CPU counts, numba threads and layer, load, and the versions of ``modules``."""
    import numba

    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    info = {"cpu": _cpu_model(), "logical_cpus": os.cpu_count(), "usable_cpus": usable,
            "numba_threads": numba.get_num_threads(), "numba_threading_layer": threading_layer(),
            "python": platform.python_version(), "platform": platform.platform(),
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
    for name in modules:
        try:
            info[name] = importlib.import_module(name).__version__
        except Exception:  # noqa: BLE001  (absent or broken: report, do not fail)
            info[name] = "not installed"
    return info


def write_record(path: str, text: str) -> None:
    """Write a run record atomically (a temporary file beside it, then a rename; its
    folder made if missing): a failed run leaves the last record as it was."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


@contextlib.contextmanager
def worktree(commit: str, root: str):
    """A temporary detached ``git worktree`` of ``commit`` (of the repository at ``root``),
    removed afterwards: the earlier tree a side-by-side benchmark measures."""
    with tempfile.TemporaryDirectory() as tmp:
        wt = os.path.join(tmp, "base")
        subprocess.run(["git", "worktree", "add", "--detach", wt, commit], cwd=root, check=True,
                       capture_output=True)
        try:
            yield wt
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", wt], cwd=root,
                           capture_output=True)


def short_rev(rev: str, root: str) -> str:
    """``git rev-parse --short rev`` at ``root``."""
    return subprocess.run(["git", "rev-parse", "--short", rev], cwd=root, capture_output=True,
                          text=True, check=True).stdout.strip()
