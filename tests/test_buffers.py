"""``slung_env.buffers.Recycler``: an array is handed out again only when nothing holds it,
so the vector envs' results keep the semantics of new arrays."""

from __future__ import annotations

import numpy as np
import pytest

from slung_env.buffers import Recycler
from slung_env.config import EnvConfig
from slung_env.envs.vector import SB3MAPPOVecEnv, SlungVecEnv, mappo_observations


def test_released_array_is_reused_held_one_is_not():
    rec = Recycler(keep=3)
    a = rec.empty((4, 5), np.float32)
    addr = a.ctypes.data
    del a
    b = rec.empty((4, 5), np.float32)
    assert b.ctypes.data == addr                          # released: the same memory again
    c = rec.empty((4, 5), np.float32)
    assert c.ctypes.data != b.ctypes.data                 # b is held
    view = c[1:]                                          # a view holds its base
    del c
    d = rec.empty((4, 5), np.float32)
    assert not np.shares_memory(d, view) and not np.shares_memory(d, b)
    assert rec.empty((4, 5), np.float64).dtype == np.float64   # per (shape, dtype)


def test_copy_and_bounded_pool():
    rec = Recycler(keep=2)
    src = np.arange(12.0).reshape(3, 4)
    held = [rec.copy(src) for _ in range(5)]              # all held: five distinct arrays
    assert all(np.array_equal(h, src) for h in held)
    assert len({h.ctypes.data for h in held}) == 5
    assert len(rec._pools[((3, 4), np.dtype(np.float64))]) == 2     # at most keep remembered
    held.clear()
    again = rec.copy(src + 1.0)                           # released: reused, fully overwritten
    assert np.array_equal(again, src + 1.0)
    with pytest.raises(ValueError, match="keep"):
        Recycler(keep=0)


def test_zeros_rezeroes_only_the_rows_written_and_never_a_held_array():
    """``zeros(shape, dtype, rows)``: zero outside the rows the producer writes, also when a
    released array comes back (its previous rows are zeroed again); a held one is never
    handed out or touched; ``empty`` arrays of the same shape are a separate pool."""
    rec = Recycler(keep=2)
    rng = np.random.default_rng(0)
    held = []
    for step in range(12):
        rows = np.sort(rng.choice(10, size=int(rng.integers(1, 4)), replace=False))
        a = rec.zeros((10, 3), np.float32, rows)
        assert not a.any(), step                                 # all zero when handed out
        a[rows] = step + 1.0
        if step % 3 == 0:
            held.append((a, a.copy()))                           # kept by the caller
        del a
    for a, copy in held:
        np.testing.assert_array_equal(a, copy)                   # never re-zeroed or reused
    e = rec.empty((10, 3), np.float32)
    assert not any(np.shares_memory(e, a) for a, _ in held)


def test_vector_env_final_arrays_are_zero_outside_the_ended_rows():
    """``final_obs`` / ``final_state`` / ``final_info`` arrays (recycled) hold the ended
    systems' rows and zeros elsewhere, step after step."""
    env = SlungVecEnv(64, EnvConfig(n=3, control_hz=100, substeps=2))
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    seen = 0
    for _ in range(200):                # random actions: a few systems end on most steps
        *_, info = env.step(rng.uniform(-1, 1, (64, 3, 4)))
        if "final_obs" not in info:
            continue
        seen += 1
        m = info["_final_obs"]
        assert not info["final_obs"][~m].any() and not info["final_state"][~m].any()
        assert info["final_obs"][m].any(axis=(1, 2)).all()
        fi = info["final_info"]
        for k in ("tensions", "thrusts", "quad_positions", "payload_position", "reward_terms"):
            assert not fi[k][~m].any(), k
        assert (fi["reason"][~m] == "").all() and (fi["reason"][m] != "").all()
    assert seen >= 50


def test_vector_env_results_stay_valid_while_held():
    """A kept observation is never overwritten by later steps; a released one is recycled."""
    env = SlungVecEnv(8, EnvConfig(n=3))
    obs0, _ = env.reset(seed=0)
    a = np.zeros((8, 3, 4), np.float32)
    kept = []
    for _ in range(5):
        obs, r, *_ , info = env.step(a)
        kept.append((obs, obs.copy(), info["tensions"], info["tensions"].copy(), r, r.copy()))
    for o, oc, t, tc, r, rc in kept:
        np.testing.assert_array_equal(o, oc)
        np.testing.assert_array_equal(t, tc)
        np.testing.assert_array_equal(r, rc)
    kept.clear()
    first = env.step(a)[0].ctypes.data
    assert env.step(a)[0].ctypes.data == first            # released each step: recycled


def test_mappo_observations_into_a_buffer():
    env = SB3MAPPOVecEnv(4, EnvConfig(n=3))
    env.seed(0)
    o = env.reset()
    out = np.full_like(o, np.nan)
    assert mappo_observations(env.task, out) is out
    np.testing.assert_array_equal(out, mappo_observations(env.task))
    env.step_async(np.zeros((12, 4), np.float32))
    o1 = env.step_wait()[0]
    np.testing.assert_array_equal(o1, mappo_observations(env.task))



def test_emitted_results_are_the_task_buffers_across_chunks():
    """The arrays a step hands out are filled inside the task's compiled pass
    (``emit_info_rows`` / ``copy_rows``, chunk by chunk, on every thread): with B over
    several chunks and the threaded path, every row equals the task's own buffers, the
    auto-reset rows included (they show the new episode's start)."""
    from slung_env.batch import CHUNK_ROWS
    from slung_env.physics.dynamics import PARALLEL_MIN_BATCH
    from slung_env.envs.vector import SB3CentralVecEnv, SB3SharedVecEnv

    B = max(3 * CHUNK_ROWS + 5, PARALLEL_MIN_BATCH)
    env = SlungVecEnv(B, EnvConfig(n=3))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(80):
        obs, r, term, trunc, info = env.step(rng.uniform(-1.0, 1.0, (B, 3, 4)))
        t = env.task
        resets += int((term | trunc).sum())
        np.testing.assert_array_equal(obs, t.obs)
        np.testing.assert_array_equal(info["tensions"], t.tensions)
        np.testing.assert_array_equal(info["thrusts"], t.inputs[:, :, 0])
        np.testing.assert_array_equal(info["moments"], t.inputs[:, :, 1:])
        np.testing.assert_array_equal(info["quad_positions"], t.quad_pos)
        np.testing.assert_array_equal(info["payload_position"], t.S[:, 0:3])
        np.testing.assert_array_equal(info["reward_terms"], t.reward_terms)
        live = ~(term | trunc)
        np.testing.assert_array_equal(r[live], t.reward[live])
    assert resets > 0                                    # the reset rows were exercised
    for cls, rows in ((SB3SharedVecEnv, lambda t: t.obs.reshape(B * 3, -1)),
                      (SB3CentralVecEnv, lambda t: t.global_state)):
        sb = cls(B, EnvConfig(n=3))
        sb.seed(0)
        sb.reset()
        k = sb.num_envs // B
        for _ in range(40):
            sb.step_async(rng.uniform(-0.6, 0.6, (sb.num_envs, *sb.action_space.shape)))
            o, _, dones, _ = sb.step_wait()
            np.testing.assert_array_equal(o, rows(sb.task))
        assert k in (1, 3)
