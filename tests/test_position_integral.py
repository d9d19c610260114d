"""The position-integral observation (``position_integral=True``, ``slung_env.tasks.base``):
checked against its definition (a clipped running sum of the observed position error),
for every task, with partial resets and with the sensors on."""

from __future__ import annotations

import numpy as np
import pytest

from slung_env import EnvConfig, task_names
from slung_env.envs.gym_env import SlungGymEnv
from slung_env.tasks import make_task

TASKS = task_names()


def _run(config, steps, B=5, seed=3, reset_at=None):
    """Step a task with seeded random actions; return the task and per-step copies of its
    observations and global states (index 0: after the reset)."""
    task = make_task(config, num_envs=B)
    task.reset(seeds=list(range(seed, seed + B)))
    rng = np.random.default_rng(seed)
    obs, states, resets = [task.obs.copy()], [task.global_state.copy()], []
    for k in range(steps):
        a = rng.uniform(-0.15, 0.15, (B, task.n, task.action_map.action_dim))
        term, trunc = task.step(a)
        done = np.flatnonzero(term | trunc)
        if reset_at is not None and k == reset_at:
            done = np.union1d(done, [1])
        if done.size:
            task.reset(done)
        resets.append(done)
        obs.append(task.obs.copy())
        states.append(task.global_state.copy())
    return task, np.array(obs), np.array(states), resets


def _reference(task, obs, resets):
    """The definition, in numpy: I = 0 at reset, then I += dt e (clipped), e the observed
    position error of quad 0."""
    dt, lim = task.config.control_dt, task.config.options.position_integral_limit
    e_slice = task.obs_structure["position_error"]
    I = np.zeros((obs.shape[1], 3))
    out = [I.copy()]
    for k, done in enumerate(resets):
        I = np.clip(I + dt * obs[k + 1][:, 0, e_slice].astype(np.float64), -lim, lim)
        I[done] = 0.0
        out.append(I.copy())
    return np.array(out)


@pytest.mark.parametrize("task_name", TASKS)
def test_the_integral_is_the_clipped_sum_of_the_observed_error(task_name):
    cfg = EnvConfig.make(task=task_name, position_integral=True, position_integral_limit=0.02)
    task, obs, states, resets = _run(cfg, steps=60, reset_at=20)
    plain = EnvConfig.make(task=task_name)
    ptask = make_task(plain, num_envs=1)
    base = ptask.obs_dim
    assert task.obs_dim == base + 3 and task.state_dim == ptask.state_dim + 3
    assert task.obs_structure["position_integral"] == slice(base, base + 3)
    assert task.state_structure["position_integral"] == slice(ptask.state_dim,
                                                              ptask.state_dim + 3)
    want = _reference(task, obs, resets)
    got_obs = obs[:, :, :, base:base + 3].astype(np.float64)
    for i in range(task.n):                       # every quad sees the same integral
        np.testing.assert_allclose(got_obs[:, :, i], want, atol=1e-6)
    np.testing.assert_allclose(states[:, :, ptask.state_dim:], want, atol=1e-6)
    assert np.all(np.abs(want) <= 0.02 + 1e-12)
    assert np.any(np.isclose(np.abs(want), 0.02)), "the bound was never reached: test too weak"
    assert np.all(want[21][1] == 0.0)             # system 1 was reset after step 20


@pytest.mark.parametrize("task_name", TASKS)
def test_the_rest_of_the_observation_is_unchanged(task_name):
    """Switching the integral on only appends columns: the task's own fields, the rewards
    and the terminations are the plain task's, bit for bit."""
    on = _run(EnvConfig.make(task=task_name, position_integral=True), steps=40)
    off = _run(EnvConfig.make(task=task_name), steps=40)
    d_obs, d_state = off[0].obs_dim, off[0].state_dim
    np.testing.assert_array_equal(on[1][..., :d_obs], off[1])
    np.testing.assert_array_equal(on[2][..., :d_state], off[2])
    for a, b in zip(on[3], off[3]):
        np.testing.assert_array_equal(a, b)


def test_the_integral_reads_the_measured_error_under_the_sensors():
    """With the realistic preset the integral is of what the policy observes (noise, bias,
    latency), not of the true error."""
    cfg = EnvConfig.make(preset="realistic", position_integral=True, position_integral_limit=5.0)
    task, obs, states, resets = _run(cfg, steps=30)
    base = task.obs_structure["position_integral"].start
    want = _reference(task, obs, resets)
    np.testing.assert_allclose(obs[:, :, 0, base:base + 3], want, atol=1e-6)


def test_the_gym_env_and_its_space_carry_the_integral():
    env = SlungGymEnv(position_integral=True)
    plain = SlungGymEnv()
    assert env.observation_space.shape[0] == plain.observation_space.shape[0] + 3
    o, _ = env.reset(seed=0)
    assert env.observation_space.contains(o)
    np.testing.assert_array_equal(o[-3:], 0.0)
    o, *_ = env.step(env.action_space.sample() * 0.0)
    assert np.any(o[-3:] != 0.0)


@pytest.mark.parametrize("field,value", [("position_integral", "yes"),
                                         ("position_integral", 1),
                                         ("position_integral_limit", 0.0),
                                         ("position_integral_limit", -1.0),
                                         ("position_integral_limit", float("nan"))])
def test_bad_integral_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"EnvConfig.{field}"):
        EnvConfig.make(**{field: value})


def test_the_realism_ablation_switches_exactly_one_family():
    """``experiments/realism_ablation.py``'s variants: every preset field is in one family;
    "X only" differs from no realism in X's fields alone, "preset without X" from the
    preset in X's fields alone."""
    import dataclasses
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "experiments"))
    from realism_ablation import FAMILIES, variants

    from slung_env.config import REALISM_PRESETS

    def diff(a, b):
        return {f.name for f in dataclasses.fields(a.realism) if f.name != "preset"
                and getattr(a.realism, f.name) != getattr(b.realism, f.name)}

    v = variants(EnvConfig.make(position_integral=True))
    assert len(v) == 2 + 2 * len(FAMILIES)
    assert not v["none"].realism.active and v["preset"].realism.active
    assert all(c.options.position_integral for c in v.values())   # the policy's own options
    from slung_env.config import RealismConfig

    default = RealismConfig()
    preset = {k for k, x in REALISM_PRESETS["realistic"].items()
              if getattr(default, k) != getattr(RealismConfig.from_preset("realistic"), k)}
    for name, fields in FAMILIES.items():
        on = set(fields) & preset            # the fields the preset actually changes
        assert on, name
        assert diff(v[f"{name} only"], v["none"]) == on
        assert diff(v[f"preset without {name}"], v["preset"]) == on
