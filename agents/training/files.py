"""Atomic file writes: a temporary file in the target's folder, then ``os.replace``.

Readers see the old file or the whole new one, never a part; a failed write leaves the old
file as it was and no temporary file behind. Standard library only (the command line and
``agents.ppo`` import it).
"""

from __future__ import annotations

import os
import shutil
import tempfile


def _file_mode() -> int:
    """The permission bits ``open(path, "w")`` would give a new file (0o666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: str, write) -> None:
    """Call ``write(binary file)`` on a temporary file in ``path``'s folder (made if new),
    then rename it onto ``path``. A directory at ``path`` is refused
    (``IsADirectoryError``) before anything is written."""
    path = str(path)
    if os.path.isdir(path):
        raise IsADirectoryError(f"{path} is a directory; it is not replaced by a file")
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_copy(src: str, dst: str) -> None:
    """Copy file ``src`` onto ``dst`` atomically (``atomic_write``)."""
    def copy(fh):
        with open(src, "rb") as fin:
            shutil.copyfileobj(fin, fh)

    atomic_write(dst, copy)


__all__ = ["atomic_copy", "atomic_write"]
