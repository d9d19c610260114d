"""Mixed team sizes in one SB3 VecEnv (``slung_env.envs.teams``, ``train.py --team-sizes``):
the mixed env is, bit for bit, each team size's own ``SB3SharedVecEnv`` laid end to end
(seeds, observations, rewards, dones, resets); bad sizes and configs are refused by name;
a short training run over two sizes validates each and records them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.training.cli import main
from slung_env import EnvConfig
from slung_env.envs.teams import SB3MixedTeamVecEnv, team_configs
from slung_env.envs.vector import SB3SharedVecEnv

SIZES = (3, 5, 2)


def test_the_mixed_env_is_each_teams_own_env_end_to_end():
    cfg = EnvConfig.make(neighbors=3, episode_seconds=0.4)   # 10 steps: resets happen
    B, seed = 2, 11
    mixed = SB3MixedTeamVecEnv(B, cfg, SIZES)
    assert mixed.num_envs == B * sum(SIZES) and mixed.team_sizes == list(SIZES)
    assert mixed.observation_space.shape == (43 + 5 + 21,)
    alone, edge = [], 0
    for n in SIZES:
        e = SB3SharedVecEnv(B, cfg.replace(n=n))
        e.seed(seed + edge)                  # sub-env k of the mixed env gets seed + k
        alone.append(e)
        edge += B * n
    mixed.seed(seed)
    obs = mixed.reset()
    np.testing.assert_array_equal(obs, np.concatenate([e.reset() for e in alone]))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(25):
        a = rng.uniform(-0.3, 0.3, (mixed.num_envs, 4)).astype(np.float32)
        mixed.step_async(a)
        o, r, d, info = mixed.step_wait()
        parts = [e.step(a[lo:hi]) for e, lo, hi in
                 zip(alone, mixed._edges[:-1], mixed._edges[1:])]
        np.testing.assert_array_equal(o, np.concatenate([p[0] for p in parts]))
        np.testing.assert_array_equal(r, np.concatenate([p[1] for p in parts]))
        np.testing.assert_array_equal(d, np.concatenate([p[2] for p in parts]))
        assert [i.get("reason") for i in info] == [i.get("reason") for p in parts for i in p[3]]
        ended += int(d.sum())
    assert ended > 0                         # the comparison covered resets
    # the streams of every system, team after team (what a checkpoint saves)
    assert mixed.task.rngs == [g for e in mixed.teams for g in e.task.rngs]
    assert mixed.get_attr("n", [0, B * 3, mixed.num_envs - 1]) == [3, 5, 2]
    calls = []
    for e in mixed.teams:
        e.count_me = lambda e=e: calls.append(e.n) or e.n
    assert mixed.env_method("count_me") == [n for n in SIZES for _ in range(B * n)]
    assert calls == list(SIZES)                  # once per team, not once per sub-env
    mixed.set_attr("tag", 7, list(range(B * 3)))             # all of the first team
    assert mixed.teams[0].tag == 7 and not hasattr(mixed.teams[1], "tag")
    with pytest.raises(ValueError, match="share one task"):
        mixed.set_attr("tag", 8, [0])                        # a strict part of a team
    with pytest.raises(IndexError, match="out of range"):
        mixed.get_attr("n", [mixed.num_envs])
    with pytest.raises(ValueError, match="actions must have shape"):
        mixed.step_async(np.zeros((mixed.num_envs - 1, 4)))


@pytest.mark.parametrize("sizes,config,words", [
    ((3, 4), EnvConfig.make(), "team_sizes needs neighbors=K"),
    ((3, 3), EnvConfig.make(neighbors=2), "team_sizes must be distinct"),
    ((3, 0), EnvConfig.make(neighbors=2), "team_sizes must be integers >= 1"),
    ((), EnvConfig.make(neighbors=2), "team_sizes must be integers >= 1"),
])
def test_bad_team_sizes_are_refused_by_name(sizes, config, words):
    with pytest.raises(ValueError, match=words):
        team_configs(config, sizes)


def test_each_size_gets_its_own_layout_and_hover_shares():
    cs = team_configs(EnvConfig.make(neighbors=2), (3, 6))
    assert [c.n for c in cs] == [3, 6]
    assert len(cs[1].hover_thrusts) == 6 and cs[1].hover_thrusts[0] < cs[0].hover_thrusts[0]


@pytest.mark.parametrize("argv,words", [
    (["--mode", "central", "--team-sizes", "3", "4"], "only with --mode shared"),
    (["--mode", "shared", "--team-sizes", "3", "4", "--n-quads", "3"], "not with --n-quads"),
    (["--mode", "shared", "--team-sizes", "3", "4", "--teacher", "geometric", "--residual-scale",
      "0.5"], "not with --residual-scale"),
    (["--mode", "shared", "--team-sizes", "3", "3"], "must be distinct"),
    (["--mode", "shared", "--team-sizes", "3", "0"], "argument --team-sizes"),
    (["--mode", "shared", "--team-sizes", "3", "4"], "needs neighbors=K"),
])
def test_train_refuses_bad_team_size_flags_before_any_work(tmp_path, capsys, argv, words):
    out = tmp_path / "run"
    assert main([*argv, "--out", str(out), "--no-progress"]) == 2
    assert words in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_a_mixed_run_validates_each_size_and_evaluates_any_size(tmp_path, capsys):
    out = tmp_path / "mixed"
    assert main(["--mode", "shared", "--set", "neighbors=2", "--team-sizes", "2", "3",
                 "--total-timesteps", "2000", "--num-envs", "4", "--n-steps", "32",
                 "--batch-size", "160", "--n-epochs", "1", "--net", "16,16",
                 "--episode-seconds", "1", "--eval-episodes", "2", "--final-episodes", "2",
                 "--seed", "1", "--out", str(out), "--no-progress", "--no-gif"]) == 0
    meta = json.loads((out / "config.json").read_text())
    assert meta["team_sizes"] == [2, 3] and meta["n_quads"] == 2
    log = json.loads((out / "eval_log.json").read_text())
    assert all(set(e["by_team_size"]) == {"2", "3"} for e in log["evals"])
    assert main(["eval", str(out), "--episodes", "2", "--no-baselines", "--set", "n=5"]) == 0
    assert "ppo_shared" in capsys.readouterr().out


def test_dagger_labels_each_team_with_its_own_teacher():
    """Over several team sizes the teacher's labels are each team's own controller's, in the
    mixed env's sub-env order, and each sub-env maps to its own system."""
    from agents.training.teacher import make_teacher, system_of_sub_env, teacher_labels, teachers_for

    cfg = EnvConfig.make(neighbors=2)
    mixed = SB3MixedTeamVecEnv(2, cfg, (3, 4))
    mixed.seed(3)
    mixed.reset()
    low, high = mixed.action_space.low, mixed.action_space.high
    teachers = teachers_for("geometric", mixed, cfg)
    assert [t.config.n for t in teachers] == [3, 4]
    got = teacher_labels(teachers, mixed, low, high)
    want = np.concatenate([teacher_labels(make_teacher("geometric", e.config), e, low, high)
                           for e in mixed.teams])
    np.testing.assert_array_equal(got, want)
    assert system_of_sub_env(mixed).tolist() == [0] * 3 + [1] * 3 + [2] * 4 + [3] * 4


@pytest.mark.slow
@pytest.mark.parametrize("n", [4, 7])
def test_the_shipped_any_n_policy_flies_sizes_as_recorded(n, tmp_path):
    """``train.py eval agents/pretrained/shared_any_n --set n=K`` on the protocol's first 10
    seeds: within binomial noise of the record ``experiments/team_sizes.py`` wrote."""
    import math
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    run = os.path.join(root, "agents", "pretrained", "shared_any_n")
    with open(os.path.join(root, "experiments", "results", "team_sizes", "summary.json")) as fh:
        rec = {r["n"]: r for r in json.load(fh)["hover"]}[n]
    path = tmp_path / f"n{n}.json"
    assert main(["eval", run, "--episodes", "10", "--no-baselines", "--set", f"n={n}",
                 "--json", str(path)]) == 0
    got = json.loads(path.read_text())["ppo_shared"]["success_rate"]
    p = rec["policy"]
    assert abs(got - p) <= 3 * math.sqrt(max(p * (1 - p), 0.05 * 0.95) / 10) + 1e-9
