"""The functions compiled without NRT reference counting (``slung_env.physics.jit.BORROW``) keep its
rules: every compiled signature returns no array, and stepping every task, action map and
the realism pipeline leaves every array's reference count where it was (a borrowed array
taken from a reference-counting call would never be released)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

import numpy as np
import pytest
from numba import types
from numba.core.registry import CPUDispatcher

from slung_env import EnvConfig, task_names
from slung_env.actions import action_map_names
from slung_env.physics.kernel import ROW_TAIL
from slung_env.tasks import make_task

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

MODULES = ("physics.kernel", "realism.kernels", "tasks.base", "tasks.hover", "tasks.track",
           "tasks.engine_out", "actions.base", "actions.ctatt")
CASES = ([{"task": t} for t in task_names()] + [{"action_mode": a} for a in action_map_names()]
         + [{"preset": "realistic"}, {"preset": "realistic", "position_integral": True}]
         + [{"link_model": "cable"}, {"task": "engine_out", "link_model": "cable"}])


def _borrowed() -> dict:
    out = {}
    for m in MODULES:
        mod = importlib.import_module(f"slung_env.{m}")
        for name, fn in vars(mod).items():
            if isinstance(fn, CPUDispatcher) and fn.targetoptions.get("_nrt") is False:
                out[f"{m}.{name}"] = fn
    return out


def _holds_array(ty) -> bool:
    if isinstance(ty, types.Buffer):
        return True
    return isinstance(ty, types.BaseTuple) and any(_holds_array(t) for t in ty.types)


def _arrays(task) -> dict:
    return {k: v for k, v in vars(task).items() if isinstance(v, np.ndarray)}


def _steps(task, rng, k):
    lo, hi = task.action_map.bounds()
    for _ in range(k):
        a = rng.uniform(lo, hi, (task.B, task.n, lo.shape[0])) * 0.2
        terminated, truncated = task.step(a)
        ended = np.flatnonzero(terminated | truncated)
        if ended.size:
            task.reset(ended)


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(map(str, c.values())))
@pytest.mark.parametrize("B", [ROW_TAIL, 21])
def test_stepping_leaks_no_reference(case, B):
    """Row (B = ``kernel.ROW_TAIL``, stepped row by row) and block (B = 21) paths: after
    warm-up steps, 30 more steps and resets leave the reference count of every array the
    task holds unchanged."""
    task = make_task(EnvConfig.make(n=3, **case), num_envs=B)
    task.reset(seeds=np.arange(B))
    rng = np.random.default_rng(0)
    _steps(task, rng, 3)
    before = {k: sys.getrefcount(v) for k, v in _arrays(task).items()}
    _steps(task, rng, 30)
    after = {k: sys.getrefcount(v) for k, v in _arrays(task).items() if k in before}
    assert after == before


def check_return_types() -> int:
    """Compile the row and block instantiations (every case at B = 3 and 21), then check
    that no compiled signature of a ``BORROW`` function returns an array; returns the
    number of signatures checked. Only a compile from source shows them: a caller loaded
    from numba's cache leaves its callees uncompiled (hence the fresh cache below)."""
    for case in CASES:
        for B in (ROW_TAIL, 21):
            task = make_task(EnvConfig.make(n=3, **case), num_envs=B)
            task.reset(seeds=np.arange(B))
            _steps(task, np.random.default_rng(1), 2)
    borrowed = _borrowed()
    for name in ("physics.kernel.payload_accel", "physics.kernel.derivatives_row",
                 "physics.kernel.project_row", "physics.kernel.cable_derivatives",
                 "tasks.hover.observe_rows", "actions.base.map_ctbm",
                 "realism.kernels.drag_wrench"):
        assert borrowed[name].overloads, name                # compiled: the check is not vacuous
    checked = 0
    for name, fn in borrowed.items():
        for sig, cres in fn.overloads.items():
            assert not _holds_array(cres.signature.return_type), (name, sig)
            checked += 1
    return checked


@pytest.mark.slow
def test_borrowing_functions_return_no_arrays(tmp_path):
    """``check_return_types`` in a fresh process with an empty numba cache (about 2 minutes
    of compiling on one core)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    code = "from tests.test_borrow import check_return_types; print(check_return_types())"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=900)
    assert out.returncode == 0, out.stdout + out.stderr
    assert int(out.stdout.split()[-1]) > 50
