"""The fixed-size observation (``neighbors=K``, ``slung_env.tasks.hover``): one size for
every team size, checked against its definition computed here in numpy from the task's
own quad positions and velocities, for every task; the own part is the default
observation's, bit for bit; a released quad leaves the team; the API checkers pass."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from slung_env import EnvConfig, task_names
from slung_env import fields as F
from slung_env.envs.parallel_env import parallel_env
from slung_env.tasks import make_task

from .test_all_tasks import run_checked

TASKS = task_names()


def _stepped(config, B=3, steps=12, seed=5):
    """A task stepped with seeded small random actions (``steps`` of them)."""
    task = make_task(config, num_envs=B)
    task.reset(seeds=list(range(seed, seed + B)))
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        task.step(rng.uniform(-0.2, 0.2, (B, task.n, task.action_map.action_dim)))
    return task


def _reference_slots(task, K):
    """The team block and the neighbour slots by their definition: per quad i the other
    attached quads sorted by (distance, index), the first K of them in the payload frame,
    then empty slots; (B, n, 5 + 7 K) float64."""
    B, n = task.B, task.n
    att = np.ones((B, n)) if task.attached is None else task.attached
    c = task.config.system
    out = np.zeros((B, n, F.TEAM_DIM + F.NEIGHBOR_DIM * K))
    for b in range(B):
        R0 = task.S[b, 6:15].reshape(3, 3)
        X, V = task.quad_pos[b], task.quad_vel[b]
        for i in range(n):
            out[b, i, :5] = [c.payload_mass, *c.dims, att[b].sum()]
            others = [j for j in range(n) if j != i and att[b, j] != 0]
            others.sort(key=lambda j: (np.sum((X[j] - X[i]) ** 2), j))
            for k, j in enumerate(others[:K]):
                o = F.TEAM_DIM + F.NEIGHBOR_DIM * k
                out[b, i, o:o + 3] = R0.T @ (X[j] - X[i])
                out[b, i, o + 3:o + 6] = R0.T @ (V[j] - V[i])
                out[b, i, o + 6] = 1.0
    return out


@pytest.mark.parametrize("task_name", TASKS)
@pytest.mark.parametrize("n,K", [(3, 4), (5, 2), (6, 5)])
def test_the_slots_are_the_nearest_attached_quads_in_the_payload_frame(task_name, n, K):
    task = _stepped(EnvConfig.make(task=task_name, n=n, neighbors=K))
    hover = F.obs_dim(n, K)
    assert task.hover_obs_dim == hover == 43 + 5 + 7 * K
    got = task.obs[:, :, F.OBS_OWN_DIM:hover].astype(np.float64)
    np.testing.assert_allclose(got, _reference_slots(task, K), rtol=1e-6, atol=1e-6)
    s = task.obs_structure
    assert s["team"] == slice(43, 48) and s["neighbors"] == slice(48, hover)
    assert s[f"neighbors[{K - 1}].present"] == slice(hover - 1, hover)
    # nearest first: the distances of the present slots never decrease
    rel = got[..., 5:].reshape(task.B, n, K, 7)
    d = np.where(rel[..., 6] > 0, np.linalg.norm(rel[..., :3], axis=-1), 1e9)
    assert np.all(np.diff(d, axis=-1) >= -1e-6)
    assert np.all(rel[..., 6][..., : n - 1].sum(-1) == min(K, n - 1))


@pytest.mark.parametrize("task_name", TASKS)
def test_the_own_part_and_everything_after_the_hover_fields_are_the_default_ones(task_name):
    """Same seeds, same actions: the own 43 numbers, the task's own fields after the hover
    block (track's reference) and the global state are those of the default observation;
    only engine_out's health flags are not in it (they stay in the global state)."""
    plain = _stepped(EnvConfig.make(task=task_name, n=4))
    nb = _stepped(EnvConfig.make(task=task_name, n=4, neighbors=2))
    np.testing.assert_array_equal(nb.obs[..., :F.OBS_OWN_DIM], plain.obs[..., :F.OBS_OWN_DIM])
    np.testing.assert_array_equal(nb.global_state, plain.global_state)
    np.testing.assert_array_equal(nb.S, plain.S)
    extra = plain.obs_dim - plain.hover_obs_dim
    if task_name == "engine_out":
        assert nb.obs_dim == nb.hover_obs_dim
    else:
        assert nb.obs_dim - nb.hover_obs_dim == extra
        np.testing.assert_array_equal(nb.obs[..., nb.hover_obs_dim:],
                                      plain.obs[..., plain.hover_obs_dim:])


def test_one_size_for_every_team_size_and_the_default_is_unchanged():
    for n in range(1, 9):
        t = make_task(EnvConfig.make(n=n, neighbors=3), num_envs=1)
        t.reset(seeds=[0])
        assert t.obs.shape == (1, n, 43 + 5 + 21)
        assert make_task(EnvConfig.make(n=n), num_envs=1).obs_dim == 43 + 6 * (n - 1)
    t = make_task(EnvConfig.make(n=1, neighbors=3), num_envs=1)
    t.reset(seeds=[0])
    assert np.all(t.obs[0, 0, 48:] == 0) and t.obs[0, 0, 47] == 1.0     # alone: no slots


def test_a_released_quad_leaves_the_others_slots_and_the_team_size():
    cfg = EnvConfig.make(task="engine_out", n=5, neighbors=4, failure_mode="release",
                         failure_quad=2, failure_window=(0.2, 0.2))
    task = make_task(cfg, num_envs=2)
    task.reset(seeds=[1, 2])
    team = task.obs_structure["team_size"]
    assert np.all(task.obs[:, :, team] == 5)
    for _ in range(int(0.4 * cfg.control_hz)):
        task.step(np.zeros((2, 5, 4)))
    assert np.all(task.attached[:, 2] == 0)
    assert np.all(task.obs[:, :, team] == 4)
    np.testing.assert_allclose(task.obs[:, :, 43:].astype(np.float64), _reference_slots(task, 4),
                               rtol=1e-6, atol=1e-6)
    present = task.obs[:, :, 48 + 6::7]
    assert np.all(present[:, [0, 1, 3, 4]].sum(-1) == 3)        # the 4th slot is empty
    assert task.obs_dim == F.obs_dim(5, 4)                      # no health flags


@pytest.mark.parametrize("neighbors", [4, None])
def test_a_release_gives_the_others_the_hover_shares_of_the_smaller_team(neighbors):
    """With ``neighbors`` the survivors' hover shares (the normalized thrust's zero) become
    the static hover shares of the team without the released quad: the zero action then
    holds that team's statics (a net payload force and moment of zero from the survivors'
    tensions). A reset restores the nominal shares. Without ``neighbors`` nothing moves."""
    from slung_env.physics.dynamics import hover_thrusts

    cfg = EnvConfig.make(task="engine_out", n=6, neighbors=neighbors, failure_mode="release",
                         failure_quad=1, failure_window=(0.2, 0.2))
    task = make_task(cfg, num_envs=2)
    task.reset(seeds=[1, 2])
    nominal = np.broadcast_to(task.hover_f, (2, 6)).copy()
    for _ in range(int(0.4 * cfg.control_hz)):
        task.step(np.zeros((2, 6, 4)))
    hf = np.broadcast_to(task.hover_f, (2, 6))
    if neighbors is None:
        np.testing.assert_array_equal(hf, nominal)
        return
    keep = [0, 2, 3, 4, 5]
    p = task.params
    sub = p.replace(rho=p.rho[keep], m=p.m[keep], J=p.J[keep], l=p.l[keep])
    want = hover_thrusts(sub)
    np.testing.assert_allclose(hf[:, keep], np.broadcast_to(want, (2, 5)), rtol=1e-12)
    assert np.all(hf[:, keep].sum(1) > nominal[:, keep].sum(1))   # they carry the lost share
    np.testing.assert_array_equal(task.inputs[:, keep, 0], hf[:, keep])   # the zero action
    T = want - sub.m * sub.g                                       # the survivors' tensions
    np.testing.assert_allclose(T.sum(), p.m0 * p.g, rtol=1e-12)
    np.testing.assert_allclose(T @ sub.rho[:, :2], 0.0, atol=1e-9)
    task.reset(idx=[0], seeds=[3])
    np.testing.assert_array_equal(np.broadcast_to(task.hover_f, (2, 6))[0], nominal[0])
    np.testing.assert_array_equal(np.broadcast_to(task.hover_f, (2, 6))[1, keep], want)


@pytest.mark.parametrize("bad", [-1, 33, 2.5, True, "4"])
def test_bad_neighbors_are_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"neighbors must be None or an integer in \[0, 32\]"):
        EnvConfig.make(neighbors=bad)


def test_the_config_round_trips_and_the_pettingzoo_checker_passes():
    cfg = EnvConfig.make(n=4, neighbors=3)
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg
    run_checked(parallel_api_test, parallel_env(n=4, neighbors=3), num_cycles=50)


def test_a_new_task_keeps_the_changed_shared_options_and_its_own_defaults():
    """``EnvConfig.replace(task=...)`` (``train.py eval --task``): the fields the two option
    groups share keep the user's values (``neighbors``, ``target``); the rest are the new
    task's defaults, and an untouched field takes the new task's own default."""
    cfg = EnvConfig.make(n=4, neighbors=4, target=(0.0, 0.0, -1.0), w_precision_tilt=0.5)
    eo = cfg.replace(task="engine_out")
    assert eo.options.neighbors == 4 and eo.options.target == (0.0, 0.0, -1.0)
    assert eo.reward.w_precision_tilt == 0.5
    assert eo.options.failure_mode == EnvConfig.make(task="engine_out").options.failure_mode
    back = eo.replace(task="hover")
    assert back == cfg
    assert make_task(eo, num_envs=1).obs_dim == make_task(cfg, num_envs=1).obs_dim
