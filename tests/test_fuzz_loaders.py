"""Fuzz tests of the loaders and the low-level API around them: ``PPOPolicy.load`` and
the files it reads, the atomic writers, every public ``seed`` argument and the task
options checked at construction. Every probe ends in a named error (the file, the
argument, the allowed values) or a correct result; a refused call changes nothing."""

from __future__ import annotations

import hashlib
import os
import shutil

import numpy as np
import pytest

from agents.ppo import PolicyDirError, PPOPolicy, slim_model_zip
from agents.training.config_io import write_json
from slung_env.envs.vector import SB3CentralVecEnv, SB3SharedVecEnv, SlungVecEnv
from slung_env.seeding import generator
from slung_env.tasks import make_task

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CENTRAL = os.path.join(ROOT, "agents", "pretrained", "central_n3")


def _sha(path) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


@pytest.fixture
def run_dir(tmp_path):
    d = tmp_path / "run"
    shutil.copytree(CENTRAL, d)
    return d


# ------------------------------------------------------------------ PPOPolicy.load
@pytest.mark.parametrize("edit, message", [
    (lambda d: (d / "model.zip").unlink(), "{d}: no model.zip"),
    (lambda d: (d / "vecnormalize.pkl").unlink(), "{d}: no vecnormalize.pkl"),
    (lambda d: (d / "config.json").unlink(), "{d}: no config.json"),
    (lambda d: (d / "config.json").write_text('{"mode": "central"'),
     "{d}/config.json: not a readable JSON file"),
    (lambda d: (d / "config.json").write_text('"central"'),
     "{d}/config.json: expected a JSON object, got str"),
    (lambda d: (d / "config.json").write_text("{}"), "{d}/config.json: 'mode' must be one of"),
    (lambda d: (d / "model.zip").write_bytes(b"not a zip"), "{d}/model.zip: not an SB3 model zip"),
    (lambda d: (d / "vecnormalize.pkl").write_bytes(b"\x80\x04junk"),
     "{d}/vecnormalize.pkl: not VecNormalize statistics"),
])
def test_load_names_the_missing_or_malformed_file(run_dir, edit, message):
    edit(run_dir)
    with pytest.raises(PolicyDirError) as exc:
        PPOPolicy.load(str(run_dir))
    assert message.format(d=run_dir) in str(exc.value)
    assert "model.zip.zip" not in str(exc.value)


def test_load_of_a_missing_dir_and_without_statistics_on_request(tmp_path, run_dir):
    with pytest.raises(PolicyDirError, match="no such directory"):
        PPOPolicy.load(str(tmp_path / "nowhere"))
    (run_dir / "vecnormalize.pkl").unlink()
    pol = PPOPolicy.load(str(run_dir), stats_file=None)     # explicitly unnormalised
    assert pol.normalizer is None and pol.mode == "central" and pol.sizes() == (84, 12)


def test_a_policy_on_a_task_of_another_size_is_refused_with_both_sizes(run_dir):
    pol = PPOPolicy.load(str(run_dir))
    task = make_task(task="hover", n=4, num_envs=1)
    with pytest.raises(ValueError, match=r"observations of size 84 .* actions of size 12; "
                                         r"task 'hover' \(n = 4\) has observations of size"):
        pol.act_task(task)
    ok = make_task(task="hover", n=3, num_envs=2)
    ok.reset(seeds=[0, 1])
    a = pol.act_task(ok)
    assert a.shape == (2, 3, 4) and np.all(np.isfinite(a))


# ------------------------------------------------------------------ writers: nothing lost
def test_slim_model_zip_onto_its_source_is_refused_and_the_model_intact(run_dir):
    src = run_dir / "model.zip"
    before = _sha(src)
    with pytest.raises(ValueError, match="cannot replace the model itself"):
        slim_model_zip(str(src), str(src))
    assert _sha(src) == before and sorted(os.listdir(run_dir)) == sorted(os.listdir(CENTRAL))


def test_write_json_is_atomic_and_leaves_no_debris(tmp_path):
    path = tmp_path / "eval.json"
    write_json(path, {"a": np.float64(1.5), "b": np.arange(2)})
    before = path.read_bytes()
    with pytest.raises(TypeError, match="not JSON serialisable"):
        write_json(path, {"x": object()})
    with pytest.raises(IsADirectoryError, match="is a directory"):
        write_json(tmp_path, {"a": 1})
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["eval.json"]
    assert oct(path.stat().st_mode & 0o777) != "0o600"     # a normal file's permissions


# ------------------------------------------------------------------ seeds
GOOD_SEEDS = [0, 7, np.int64(3), np.uint8(2), 2 ** 70, [1, 2], np.random.SeedSequence(5)]
BAD_SEEDS = [-1, 1.5, "3", True, [1, -2], np.float64(2.0), b"x", {"s": 1}]


@pytest.mark.parametrize("seed", GOOD_SEEDS, ids=repr)
def test_seed_numpy_accepts_is_accepted_as_numpy_would(seed):
    ref = np.random.default_rng(seed).random(3)
    np.testing.assert_array_equal(generator(seed).random(3), ref)


@pytest.mark.parametrize("seed", BAD_SEEDS, ids=repr)
def test_seed_numpy_refuses_is_a_named_error(seed):
    with pytest.raises(ValueError, match=r"^seed must be None, an integer >= 0"):
        generator(seed)


def _streams(task):
    return [g.bit_generator.state for g in task.rngs]


@pytest.mark.parametrize("seed", [[10, 11, -1, 13], [10, 11, 1.5, 13], -1, 2.0, "s", True,
                                  [1, 2], 1 + 2j, {"a": 1}], ids=repr)
def test_a_refused_vector_reset_leaves_every_system_as_it_was(seed):
    env = SlungVecEnv(4)
    env.reset(seed=1)
    env.step(np.zeros((4, 3, 4)))
    streams, S, t = _streams(env.task), env.task.S.copy(), env.task.t.copy()
    with pytest.raises(ValueError, match=r"^seed(\[\d\])? must "):
        env.reset(seed=seed)
    assert _streams(env.task) == streams
    np.testing.assert_array_equal(env.task.S, S)
    np.testing.assert_array_equal(env.task.t, t)


def test_list_seeds_take_what_numpy_takes_and_the_constructor_seed():
    env = SlungVecEnv(3)
    o1, _ = env.reset(seed=[np.random.SeedSequence(4), [1, 2], np.int64(9)])
    o2, _ = env.reset(seed=[np.random.SeedSequence(4), [1, 2], 9])
    np.testing.assert_array_equal(o1, o2)
    a, _ = SlungVecEnv(3, seed=5).reset()
    b, _ = SlungVecEnv(3).reset(seed=5)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match=r"^seed must be None or an integer >= 0, got -2"):
        SlungVecEnv(3, seed=-2)


@pytest.mark.parametrize("cls", [SB3SharedVecEnv, SB3CentralVecEnv])
@pytest.mark.parametrize("seed", [-1, 1.5, "1", True])
def test_sb3_seed_refuses_before_anything_changes(cls, seed):
    env = cls(2)
    pending = env.seed(3)
    with pytest.raises(ValueError, match=r"^seed must be None or an integer >= 0"):
        env.seed(seed)
    assert env._seeds == pending
    ref = cls(2)
    ref.seed(3)
    np.testing.assert_array_equal(env.reset(), ref.reset())    # the later reset works


def test_task_reset_with_a_bad_seed_or_state_changes_nothing():
    task = make_task(n=3, num_envs=2)
    task.reset(seeds=[0, 1])
    streams, S = _streams(task), task.S.copy()
    for kw in ({"seeds": [2, -1]}, {"seeds": [2]}, {"seeds": [2, 3], "state": "bad"}):
        with pytest.raises(ValueError):
            task.reset(**kw)
        assert _streams(task) == streams
        np.testing.assert_array_equal(task.S, S)


# ------------------------------------------------------------------ task options
@pytest.mark.parametrize("kw, message", [
    ({"task": "engine_out", "failure_window": (20.0, 30.0)},
     "EnvConfig.failure_window (20, 30) s starts after the episode"),
    ({"task": "engine_out", "failure_window": (3.0, 4.0), "episode_seconds": 2.0},
     "EnvConfig.failure_window (3, 4) s starts after the episode"),
    ({"task": "engine_out", "failure_quad": 3}, "EnvConfig.failure_quad must be None or a quad "
                                                "index in [0, 2], got 3"),
    ({"task": "engine_out", "failure_quad": -1}, "EnvConfig.failure_quad must be None"),
    ({"task": "track", "reference": "circle", "reference_size": 0.5, "reference_speed": 5.0},
     "EnvConfig.reference cannot be flown: the circle reference"),
    ({"task": "track", "reference": "random", "reference_max_accel": 20.0},
     "lower reference_max_accel"),
    ({"task": "track", "reference_speed": 4.0, "reference_size": 1.0},
     "EnvConfig.reference cannot be flown"),
])
def test_inconsistent_task_options_are_refused_at_construction(kw, message):
    with pytest.raises(ValueError) as exc:
        make_task(num_envs=1, **kw)
    assert message in str(exc.value)


@pytest.mark.parametrize("kw", [
    {"task": "engine_out", "failure_window": (2.0, 4.0), "episode_seconds": 3.0},  # overlaps
    {"task": "engine_out", "failure_window": (0.0, 0.0)},
    {"task": "track"},
    {"task": "track", "reference": "circle"},
    {"task": "track", "reference": "random"},
])
def test_consistent_task_options_build(kw):
    task = make_task(num_envs=1, **kw)
    task.reset(seeds=[0])
    assert np.all(np.isfinite(task.S))
