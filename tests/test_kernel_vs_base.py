"""Slow: the SIMD kernel against the scalar kernel of commit e15cb4c, through a
``git worktree`` of that commit (``benchmarks/bench_vs_commit.py``'s agreement check).
Run with ``pytest -m slow tests/test_kernel_vs_base.py``."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASE = "e15cb4c"


@pytest.mark.slow
def test_kernel_agrees_with_the_scalar_kernel_of_the_base_commit():
    if subprocess.run(["git", "cat-file", "-e", BASE], cwd=ROOT, capture_output=True).returncode:
        pytest.skip(f"commit {BASE} not in this clone")
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    from bench_vs_commit import agreement

    with tempfile.TemporaryDirectory() as tmp:
        wt = os.path.join(tmp, "base")
        subprocess.run(["git", "worktree", "add", "--detach", wt, BASE], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            for n in (3, 6):
                d = agreement(wt, ROOT, n, 1.0, 1000, tmp)
                # plain, per-system parameters, wrench: the same bits; released quads: the
                # old kernel's own branch changed its FMA contraction (1 ulp per step)
                assert d["plain"] == d["per-system params"] == d["wrench"] == 0.0, d
                assert d["released quads"] <= 1e-12, d
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", wt], cwd=ROOT,
                           capture_output=True)
