"""Teacher-guided training (agents/training/teacher.py, ``train.py --teacher``): DAgger on a
tiny budget makes the student act like the geometric controller on observations it never
trained on, far better than an untrained network; the CLI checks its teacher flags."""

from __future__ import annotations

import numpy as np
import pytest

from agents.training.cli import main


def _model(venv, seed=0):
    import torch
    from stable_baselines3 import PPO

    kwargs = dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=torch.nn.Tanh,
                  log_std_init=-1.0)
    return PPO("MlpPolicy", venv, n_steps=8, batch_size=8 * venv.num_envs, seed=seed,
               device="cpu", policy_kwargs=kwargs)


def _held_out(config, mode, vn, steps=60, seed=777):
    """Observations of a teacher-flown env on other seeds (normalised with ``vn``'s
    statistics) and the teacher's labels on them."""
    from agents.training.teacher import make_teacher, teacher_labels
    from agents.training.wrappers import make_venv

    _, _, env = make_venv(config, mode, 8, seed)
    teacher = make_teacher("geometric", config)
    low, high = env.action_space.low, env.action_space.high
    env.reset()
    obs, labels = [], []
    for _ in range(steps):
        y = teacher_labels(teacher, env, low, high)
        obs.append(vn.normalize_obs(env._obs().copy()).astype(np.float32))
        labels.append(y)
        env.step(y)
    return np.concatenate(obs), np.concatenate(labels)


@pytest.mark.parametrize("mode", ["central", "shared"])
def test_dagger_student_matches_teacher_on_held_out_observations(mode):
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.training.teacher import action_error, dagger, make_teacher
    from agents.training.wrappers import make_venv
    from slung_env.config import EnvConfig

    torch.set_num_threads(1)
    config = EnvConfig()
    venv, _, env = make_venv(config, mode, 16, 0)
    venv = VecNormalize(venv, clip_obs=10.0)
    model = _model(venv)
    untrained = _model(venv, seed=1)          # same architecture, never fitted
    rec = dagger(model, venv, env, make_teacher("geometric", config),
                 steps=16 * (1 if mode == "central" else 3) * 1000, iterations=2, epochs=30,
                 report=lambda *a, **k: None)
    assert [r["beta"] for r in rec["rounds"]] == [1.0, 0.5]
    obs, labels = _held_out(config, mode, venv)
    e_student = action_error(model.policy, obs, labels)
    e_untrained = action_error(untrained.policy, obs, labels)
    # the teacher's actions vary (B n rows of 4 entries), so matching them is not trivial
    assert float(labels.var(axis=0).sum()) > 1e-3
    assert e_student < 0.25 * e_untrained, (e_student, e_untrained)
    # and the student's labels are in the policy's layout: per quad (shared), joint (central)
    assert labels.shape[1] == (12 if mode == "central" else 4)


@pytest.mark.parametrize("argv, words", [
    (["--teacher-steps", "1000"], "argument --teacher-steps: needs --teacher"),
    (["--value-warmup", "0"], "argument --value-warmup: needs --teacher"),
    (["--teacher", "geometric", "--teacher-steps", "0"],
     "argument --teacher-steps: must be an integer >= 1"),
    (["--teacher", "geometric", "--teacher-iterations", "0"],
     "argument --teacher-iterations: must be an integer >= 1"),
    (["--teacher", "geometric", "--teacher-epochs", "2.5"],
     "argument --teacher-epochs: must be an integer >= 1"),
    (["--teacher", "geometric", "--value-warmup", "-1"],
     "argument --value-warmup: must be an integer >= 0"),
    (["--teacher", "pid"], "argument --teacher: invalid choice: 'pid'"),
])
def test_teacher_flags_are_checked(argv, words, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_teacher_steps_below_one_step_per_round_are_refused(tmp_path, capsys):
    rc = main(["--teacher", "geometric", "--teacher-steps", "10", "--num-envs", "4",
               "--out", str(tmp_path / "x"), "--no-progress", "--no-gif"])
    assert rc == 2
    assert "--teacher-steps 10 is fewer than one step" in capsys.readouterr().err


def test_residual_policy_starts_as_its_teacher_and_moves_away_from_it():
    """A zero action head flies exactly the teacher (the env's residual wrapper and
    PPOPolicy's residual agree); a non-zero head changes the actions by scale x output."""
    import torch

    from agents.geometric import GeometricController
    from agents.ppo import PPOPolicy
    from agents.training.teacher import zero_action_head
    from agents.training.wrappers import make_venv
    from slung_env.config import EnvConfig
    from slung_env.evaluation import evaluate

    config = EnvConfig()
    res = {"teacher": "geometric", "scale": 0.2}
    venv, _, env = make_venv(config, "central", 4, 0, residual=res)
    model = _model(venv)
    zero_action_head(model.policy)
    pol = PPOPolicy(model.policy, None, "central", residual=res)
    a = evaluate(pol, config, episodes=3, seed=5)
    b = evaluate(GeometricController(config), config, episodes=3, seed=5)
    assert a["mean_return"] == pytest.approx(b["mean_return"], rel=1e-9)
    with torch.no_grad():
        model.policy.action_net.bias.fill_(0.5)
    from slung_env.tasks import make_task

    task = make_task(config, 2)
    task.reset(seeds=[1, 2])
    shifted = pol.act_task(task)
    base = np.clip(GeometricController(config).act_task(task), -1, 1)
    np.testing.assert_allclose(shifted, np.clip(base + 0.1, -1, 1), atol=1e-6)
