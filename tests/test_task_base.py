"""The task template's per-system inputs to the core: per-system parameters, the external
wrench, released quads, thrust/moment caps, and the live reset ranges."""

from __future__ import annotations

import numpy as np
import pytest

from slung_env.physics import dynamics as dyn
from slung_env import fields as F
from slung_env.config import EnvConfig, ResetConfig
from slung_env.physics.dynamics import SlungState
from slung_env.params import SystemParams
from slung_env.tasks import make_task


def _random_state(p, rng):
    s = dyn.hover_state(p)
    s.x0[:] = rng.uniform(-0.2, 0.2, 3)
    s.v0[:] = rng.uniform(-0.3, 0.3, 3)
    s.Omega0[:] = rng.uniform(-0.5, 0.5, 3)
    q = np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.2, 0.2, (p.n, 3))
    s.q[:] = q / np.linalg.norm(q, axis=1, keepdims=True)
    w = rng.uniform(-0.5, 0.5, (p.n, 3))
    s.omega[:] = w - np.sum(w * s.q, axis=1, keepdims=True) * s.q
    s.Omega[:] = rng.uniform(-0.5, 0.5, (p.n, 3))
    return s


def test_released_quad_leaves_the_payload_dynamics():
    """The payload of a 3-quad system with quad 2 released moves exactly as the 2-quad
    system of the remaining quads (and the released link carries no tension)."""
    rng = np.random.default_rng(0)
    p3 = SystemParams.paper_example(3)
    p2 = SystemParams(p3.m0, p3.J0, p3.rho[:2], p3.m[:2], p3.J[:2], p3.l[:2])
    s3 = _random_state(p3, rng)
    s2 = SlungState(s3.x0, s3.v0, s3.R0, s3.Omega0, s3.q[:2], s3.omega[:2], s3.R[:2],
                    s3.Omega[:2])
    U3 = np.zeros((1, 3, 4))
    U3[0, :, 0] = dyn.hover_thrusts(p3) * [1.02, 0.97, 1.5]
    U3[0, :, 1:] = rng.uniform(-0.05, 0.05, (3, 3))
    U2 = np.ascontiguousarray(U3[:, :2])
    S3, S2 = s3.data[None].copy(), s2.data[None].copy()
    att = np.array([[1.0, 1.0, 0.0]])
    for _ in range(200):                                   # 1 s
        dyn.advance(S3, U3, dyn.packed_params(p3), 0.005, 1, attached=att)
        dyn.advance(S2, U2, dyn.packed_params(p2), 0.005, 1)
    a, b = SlungState.from_array(S3[0]), SlungState.from_array(S2[0])
    for name in ("x0", "v0", "R0", "Omega0"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.q[:2], b.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.q[2], s3.q[2], rtol=0, atol=1e-15)  # frozen (re-normalised)
    T = np.empty((1, 3))
    from slung_env.physics import kernel
    h, u = np.empty((3, 3)), np.empty((3, 3))
    kernel.tensions_row(S3[0], U3[0], dyn.packed_params(p3)[0], T[0], h, u, None, att[0])
    assert T[0, 2] == 0.0 and T[0, 0] > 0


def test_wrench_that_cancels_gravity_leaves_a_free_system_at_rest():
    """Zero thrust and external forces -m g e3 on every body: nothing accelerates."""
    p = SystemParams.paper_example(3)
    s = dyn.hover_state(p)
    W = np.zeros((1, F.wrench_dim(3)))
    ws = F.wrench_structure(3)
    W[0, ws["payload.force"]] = [0, 0, -p.m0 * p.g]
    for i in range(3):
        W[0, ws[f"quad[{i}].force"]] = [0, 0, -p.m[i] * p.g]
    S, U = s.data[None].copy(), np.zeros((1, 3, 4))
    dyn.advance(S, U, dyn.packed_params(p), 0.005, 200, wrench=W)
    np.testing.assert_allclose(S[0], s.data, rtol=0, atol=1e-12)
    # and without the wrench the same inputs fall
    S2 = s.data[None].copy()
    dyn.advance(S2, U, dyn.packed_params(p), 0.005, 10)
    assert SlungState.from_array(S2[0]).v0[2] > 0.4


def test_quad_torque_in_the_wrench_equals_a_moment_input():
    p = SystemParams.paper_example(3)
    rng = np.random.default_rng(1)
    s = _random_state(p, rng)
    U = np.zeros((1, 3, 4))
    U[0, :, 0] = dyn.hover_thrusts(p)
    M = rng.uniform(-0.1, 0.1, (3, 3))
    W = np.zeros((1, F.wrench_dim(3)))
    for i in range(3):
        W[0, F.wrench_structure(3)[f"quad[{i}].torque"]] = M[i]
    Um = U.copy()
    Um[0, :, 1:] = M
    S1, S2 = s.data[None].copy(), s.data[None].copy()
    dyn.advance(S1, U, dyn.packed_params(p), 0.005, 20, wrench=W)
    dyn.advance(S2, Um, dyn.packed_params(p), 0.005, 20)
    np.testing.assert_allclose(S1, S2, rtol=0, atol=1e-13)


def test_per_system_params_match_a_standalone_system():
    cfg = EnvConfig.make(n=3)
    task = make_task(cfg, 4)
    p = task.params
    heavy = p.replace(m0=2.0 * p.m0)
    task.set_system_params([2], [heavy])
    task.reset(seeds=[0, 1, 2, 3], perturb=False)
    np.testing.assert_allclose(task.hover_f[2], dyn.hover_thrusts(heavy))
    np.testing.assert_allclose(task.inputs[2, :, 0], dyn.hover_thrusts(heavy))
    for _ in range(50):
        task.step(np.zeros((4, 3, 4)))                     # hover action: hover shares
    # the heavier system holds its own hover exactly (its shares follow its params)
    assert np.max(np.abs(task.S[2] - task.S[0])) < 1e-9
    assert task.code[2] == 0
    with pytest.raises(ValueError, match="n = 3"):
        task.set_system_params([0], [SystemParams.paper_example(4)])
    with pytest.raises(ValueError, match="one SystemParams per system"):
        task.set_system_params([0, 1], [heavy])


def test_dead_motor_gives_zero_thrust_and_moment():
    task = make_task(EnvConfig.make(n=3), 2)
    task.reset(seeds=[0, 1])
    task.cap_quads(1, [2], thrust=0.0, moment=0.0)
    a = np.full((2, 3, 4), 0.7)
    task.step(a)
    assert np.all(task.inputs[1, 2] == 0.0)
    assert np.all(task.inputs[1, :2, 0] > 0) and np.all(task.inputs[0, :, 0] > 0)
    np.testing.assert_array_equal(task.last_action[1, 2], 0.7)   # the command is kept
    task.reset([1])
    task.step(a)
    assert np.all(task.inputs[1, 2, 0] > 0)                 # reset restores the limits


def test_set_reset_ranges_changes_the_draws_not_the_config():
    task = make_task(EnvConfig.make(n=3), 1)
    task.reset(seeds=[5])
    full = task.S[0].copy()
    task.set_reset_ranges(task.config.reset.scaled(0.0))
    task.reset(seeds=[5])
    np.testing.assert_allclose(task.S[0], dyn.hover_state(task.params).data, atol=1e-15)
    assert task.config.reset == ResetConfig()
    task.set_reset_ranges(task.config.reset)
    task.reset(seeds=[5])
    np.testing.assert_array_equal(task.S[0], full)
    with pytest.raises(ValueError, match="ResetConfig"):
        task.set_reset_ranges({"payload_offset": 0.1})
    with pytest.raises(ValueError, match="reset scale"):
        ResetConfig().scaled(-1.0)


def test_step_counts_and_ends_episodes():
    """``Task.step``: ``t`` counts the steps since reset; ``terminated`` where a system's
    code is not OK, ``truncated`` at the time limit only where not terminated; both fresh
    boolean arrays each step (a caller may keep them)."""
    t = make_task(num_envs=3, episode_seconds=0.05, control_hz=100.0)     # 5 steps
    t.reset(seeds=range(3), perturb=False)
    a = np.zeros((3, t.n, 4))
    kept = []
    for k in range(1, 6):
        if k == 5:
            t.S[1, F.PAYLOAD_FIELDS["v0"][0]] = np.nan     # system 1 blows up in the last step
        term, trunc = t.step(a)
        assert term.dtype == np.bool_ and trunc.dtype == np.bool_
        np.testing.assert_array_equal(t.t, [k, k, k])
        kept.append((term, trunc))
    for k, (term, trunc) in enumerate(kept[:-1], start=1):
        assert not term.any() and not trunc.any(), k
    term, trunc = kept[-1]
    np.testing.assert_array_equal(term, [False, True, False])
    np.testing.assert_array_equal(trunc, [True, False, True])
    assert t.reason(1) == "non_finite" and t.reason(0, truncated=True) == "time_limit"
    # the returns are copies of the buffers ``advance`` leaves the ends in
    np.testing.assert_array_equal(t.terminated, term)
    np.testing.assert_array_equal(t.truncated, trunc)
    assert not np.shares_memory(term, t.terminated) and not np.shares_memory(trunc, t.truncated)


def test_advance_leaves_the_ends_in_the_buffers():
    """``Task.advance`` is ``step`` without its return: the same states, counters and
    ends, the ends in ``terminated`` / ``truncated``, overwritten each step."""
    a, b = (make_task(num_envs=2, episode_seconds=0.03, control_hz=100.0) for _ in range(2))
    for t in (a, b):
        t.reset(seeds=[4, 5])
    rng = np.random.default_rng(0)
    for k in range(1, 4):
        act = rng.uniform(-0.3, 0.3, (2, a.n, 4))
        if k == 2:
            for t in (a, b):
                t.S[0, F.PAYLOAD_FIELDS["v0"][0]] = np.inf
        term, trunc = a.step(act)
        assert b.advance(act) is None
        np.testing.assert_array_equal(b.terminated, term)
        np.testing.assert_array_equal(b.truncated, trunc)
        np.testing.assert_array_equal(a.S, b.S)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.obs, b.obs)
        if k == 2:
            np.testing.assert_array_equal(b.terminated, [True, False])
    np.testing.assert_array_equal(b.truncated, [False, True])    # the time limit, step 3
    with pytest.raises(ValueError, match="shape"):
        b.advance(np.zeros((1, b.n, 4)))
    with pytest.raises(ValueError, match="numbers"):
        b.advance(np.full((2, b.n, 4), "x"))
    with pytest.raises(ValueError, match="finite"):
        b.advance(np.full((2, b.n, 4), np.nan, np.float32))
    np.testing.assert_array_equal(b.t, [3, 3])                   # none of them stepped


def test_row_views_copies_and_inputs_keep_one_array_type():
    """numba types an array's writability, so a writable copy of a read-only array would
    compile the physics once more: a partial reset's row view and an unpickled task keep the
    per-system parameters read-only, and the low-level ``step`` takes a read-only input
    (``np.broadcast_to``'s) as a writable copy, with the same result."""
    import pickle

    from slung_env.tasks.base import _Rows

    task = make_task(EnvConfig.make(n=3), num_envs=4)
    p = task.params
    task.set_system_params([1, 3], [p.replace(m0=1.7), p.replace(m0=1.9)])
    assert task.P.shape[0] == 4 and not task.P.flags.writeable
    assert not _Rows(task, np.array([0, 3])).P.flags.writeable
    task.reset(seeds=range(4))
    task.reset(np.array([1, 2]))
    copy = pickle.loads(pickle.dumps(task))
    assert not copy.P.flags.writeable and copy.S.flags.writeable
    a = np.zeros((4, task.n, task.action_map.action_dim))
    task.step(a)
    copy.step(a)
    np.testing.assert_array_equal(copy.S, task.S)
    s, f = dyn.hover_state(p), dyn.hover_thrusts(p)
    ro = np.broadcast_to(f, f.shape)
    assert not ro.flags.writeable and dyn._real("f", ro).flags.writeable
    np.testing.assert_array_equal(dyn.step(p, s, ro, np.zeros((3, 3))).data,
                                  dyn.step(p, s, f.copy(), np.zeros((3, 3))).data)


@pytest.mark.parametrize("kw", [
    {"task": "hover"},
    {"task": "track"},
    {"task": "engine_out", "failure_mode": "dead_weight", "failure_window": (0.06, 0.06)},
    {"task": "engine_out", "failure_mode": "release", "failure_window": (0.06, 0.06)},
], ids=lambda kw: kw.get("failure_mode", kw["task"]))
def test_a_step_resolved_once_steps_the_bits_of_jobs_built_every_step(kw):
    """A step without realism runs its jobs as resolved on an earlier step (``Task._memo``,
    ``batch.Pass``): the same bits as jobs built and typed afresh every step, through a
    failure (a dead link's damping substeps, a release that switches ``attached`` on),
    a partial reset and a swapped buffer, after which the jobs are built again."""
    a, b = (make_task(num_envs=2, n=3, control_hz=50.0, **kw) for _ in range(2))
    for t in (a, b):
        t.reset(seeds=[3, 4])
    rng = np.random.default_rng(1)
    for k in range(12):
        act = rng.uniform(-0.4, 0.4, (2, a.n, a.action_map.action_dim))
        if k == 6:                          # a partial reset, then a swapped target buffer
            for t in (a, b):
                t.reset(np.array([1]))
                t.target = t.target + [0.1, -0.2, 0.3]
            assert "_job_memo" not in a.__dict__
        b.__dict__.pop("_job_memo", None)   # b builds and types its jobs every step
        ends = a.step(act), b.step(act)
        if k in (2, 5, 11):                 # the same jobs as the step before: resolved
            assert "pass" in a._job_memo, k
        for name in ("S", "obs", "global_state", "reward", "reward_terms", "code",
                     "tensions", "quad_pos", "inputs"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        np.testing.assert_array_equal(ends[0], ends[1])
    if kw.get("failure_mode"):
        assert a.failed.all() and b.failed.all()
    if kw.get("failure_mode") == "release":
        assert a.attached is not None and (a.attached == 0).any()
