"""numba's on-disk cache of the package's functions stays in the package's digest directory
(``slung_env.physics.jit``): ``$SLUNG_CACHE_DIR/numba/<digest>``, also after the process
changes a ``NUMBA_*`` variable (numba then re-reads its configuration on the next compile
and forgets a ``CACHE_DIR`` set in code)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# A cached function decorated after the environment changed (as a module imported later, or
# an overload's implementation typed later, is), in a file of its own in ``src``.
PROBE = textwrap.dedent("""
    import os, sys
    from numba import njit
    from slung_env.physics import jit
    from slung_env.physics.kernel import all_finite
    import numpy as np
    assert all_finite(np.zeros(3))
    os.environ["NUMBA_OPT"] = os.environ.get("NUMBA_OPT", "3")   # a NUMBA_* change ...
    njit(lambda x: x + 1)(1)                                   # ... re-read on a compile
    sys.path.insert(0, sys.argv[1])
    import late_module
    assert late_module.twice(2.0) == 4.0
    print(jit.cache_root())
""")


def _cached_files(d) -> list:
    return sorted(f for _, _, files in os.walk(d) for f in files if f.endswith(".nbi"))


def test_a_numba_variable_changed_after_import_keeps_the_digest_directory(tmp_path):
    src, cache = tmp_path / "src", tmp_path / "cache"
    src.mkdir()
    (src / "late_module.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(SLUNG_CACHE_DIR=str(cache), PYTHONPATH=ROOT)
    out = subprocess.run([sys.executable, "-c", PROBE, str(src)], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(cache)
    cached = _cached_files(cache / "numba")
    assert any(f.startswith("late_module.twice") for f in cached), cached
    assert any(f.startswith("kernel.all_finite") for f in cached), cached
    assert not (src / "__pycache__").exists() or not _cached_files(src / "__pycache__")
