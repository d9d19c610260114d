"""Training survives a crash: SIGKILL mid-run then --resume continues from the last
checkpoint (model, optimizer, normalisation statistics, step counter); a corrupt
checkpoint is refused by name and the one before it is used; SIGINT saves one; and
``train.py eval`` never overwrites the recorded eval.json with another protocol. The two
signal tests run a training subprocess each: they are in the slow suite (``make
test-all``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile

import pytest

from agents.training import checkpoints
from agents.training.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: A tiny shared-mode run: 8 systems x 3 quads = 24 SB3 envs, 768 samples per rollout (3
#: minibatches).
TINY = ["--mode", "shared", "--num-envs", "8", "--n-steps", "32", "--batch-size", "256", "--n-epochs", "1",
        "--net", "16,16", "--episode-seconds", "1", "--eval-freq", "100000000",
        "--eval-episodes", "2", "--final-episodes", "2", "--checkpoint-freq", "768",
        "--no-progress", "--no-gif", "--seed", "3"]


def _start(out, total):
    return subprocess.Popen([sys.executable, "train.py", "--total-timesteps", str(total),
                             "--out", str(out), *TINY], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _wait_for(out, count, proc, timeout=240.0):
    t0 = time.time()
    while len(checkpoints.checkpoints(str(out))) < count:
        if proc.poll() is not None:
            pytest.fail(f"training exited early ({proc.returncode}):\n{proc.stdout.read()}")
        if time.time() - t0 > timeout:
            proc.kill()
            pytest.fail("no checkpoint in time")
        time.sleep(0.1)


def _stats(directory):
    """(obs_rms count, Adam step count, timesteps) of a checkpoint directory."""
    import pickle

    import torch

    with open(os.path.join(directory, "vecnormalize.pkl"), "rb") as fh:
        vn = pickle.load(fh)
    with zipfile.ZipFile(os.path.join(directory, "model.zip")) as z:
        with z.open("policy.optimizer.pth") as fh:
            opt = torch.load(fh, weights_only=False)
    step = float(next(iter(opt["state"].values()))["step"])
    return float(vn.obs_rms.count), step, checkpoints.verify(directory)["timesteps"]


@pytest.mark.slow      # a training subprocess killed mid-run (make test-all)
def test_sigkill_then_resume_continues_from_the_checkpoint(tmp_path, capsys):
    out = tmp_path / "k"
    proc = _start(out, 10_000_000)
    _wait_for(out, 2, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    d, manifest = checkpoints.latest_valid(str(out))
    count0, adam0, steps0 = _stats(d)
    assert steps0 >= 2 * 768
    # resume for two more rollouts
    assert main(["--total-timesteps", str(steps0 + 2 * 768), "--out", str(out), "--resume",
                 *TINY]) == 0
    assert f"resuming from {d} ({steps0} steps" in capsys.readouterr().out
    d1, _ = checkpoints.latest_valid(str(out))
    count1, adam1, steps1 = _stats(d1)
    assert steps1 == steps0 + 2 * 768                      # the step counter went on
    # the statistics went on: the steps since, plus the first observation of the 24 sub-envs
    # that the resumed run's reset adds (a restart would have begun again from ~0)
    assert count1 - count0 == pytest.approx(steps1 - steps0 + 24)
    assert adam1 == adam0 + 2 * 3                          # the optimizer went on (3 / update)


def test_corrupt_checkpoint_is_refused_and_the_previous_used(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["--total-timesteps", str(3 * 768), "--out", str(out), *TINY]) == 0
    found = checkpoints.checkpoints(str(out))
    assert len(found) == 3
    newest, previous = found[0][1], found[1][1]
    with open(os.path.join(newest, "model.zip"), "r+b") as fh:      # a torn write
        fh.truncate(100)
    with pytest.raises(checkpoints.CheckpointError, match="model.zip does not match"):
        checkpoints.verify(newest)
    messages = []
    assert checkpoints.latest_valid(str(out), messages.append)[0] == previous
    assert "checkpoint refused" in messages[0] and newest in messages[0]
    os.remove(os.path.join(previous, "manifest.json"))               # a partial one
    with pytest.raises(checkpoints.CheckpointError, match="partial"):
        checkpoints.verify(previous)
    capsys.readouterr()
    assert main(["--total-timesteps", str(4 * 768), "--out", str(out), "--resume", *TINY]) == 0
    text = capsys.readouterr().out
    assert "does not match its SHA-256" in text and "no manifest.json" in text
    assert f"resuming from {found[2][1]} ({found[2][0]} steps" in text


def _normalisation(path):
    """(observation statistics (count, mean, var), return statistics count) of a
    vecnormalize.pkl."""
    import pickle

    with open(path, "rb") as fh:
        vn = pickle.load(fh)
    return (vn.obs_rms.count, vn.obs_rms.mean.copy(), vn.obs_rms.var.copy()), vn.ret_rms.count


def test_resume_with_freeze_obs_norm_keeps_the_checkpoints_statistics(tmp_path, capsys):
    """``--resume --freeze-obs-norm``: the observation statistics stay the checkpoint's
    through the resumed training while the return statistics go on; resuming that run
    again without the flag keeps them frozen (a run continues as it was saved); the flag
    with --resume but no checkpoint (nor --init-from) is refused before anything is
    written."""
    out = tmp_path / "f"
    assert main(["--total-timesteps", str(2 * 768), "--out", str(out), *TINY]) == 0
    d0, m0 = checkpoints.latest_valid(str(out))
    obs0, ret0 = _normalisation(os.path.join(d0, "vecnormalize.pkl"))
    capsys.readouterr()

    def same(obs):
        return obs[0] == obs0[0] and (obs[1] == obs0[1]).all() and (obs[2] == obs0[2]).all()

    assert main(["--total-timesteps", str(4 * 768), "--out", str(out), "--resume",
                 "--freeze-obs-norm", *TINY]) == 0
    assert "frozen at the checkpoint's (--freeze-obs-norm)" in capsys.readouterr().out
    d1, m1 = checkpoints.latest_valid(str(out))
    assert m1["timesteps"] == m0["timesteps"] + 2 * 768              # it trained on
    for path in (os.path.join(d1, "vecnormalize.pkl"), out / "last_vecnormalize.pkl"):
        obs, ret = _normalisation(path)
        assert same(obs) and ret == pytest.approx(ret0 + 2 * 768)     # the returns go on
    assert json.loads((out / "config.json").read_text())["obs_norm_frozen"] is True

    assert main(["--total-timesteps", str(5 * 768), "--out", str(out), "--resume", *TINY]) == 0
    assert "stay frozen, as in the run resumed" in capsys.readouterr().out
    d2, m2 = checkpoints.latest_valid(str(out))
    assert m2["timesteps"] == m1["timesteps"] + 768
    assert same(_normalisation(os.path.join(d2, "vecnormalize.pkl"))[0])

    empty = tmp_path / "none"
    assert main(["--total-timesteps", "768", "--out", str(empty), "--resume",
                 "--freeze-obs-norm", *TINY]) == 2
    err = capsys.readouterr().err
    assert "--freeze-obs-norm needs --init-from DIR, or --resume" in err
    assert f"--resume: none in {empty / 'checkpoints'}" in err
    assert not empty.exists()


@pytest.mark.slow      # a training subprocess interrupted (make test-all)
def test_sigint_saves_a_checkpoint_and_exits(tmp_path):
    out = tmp_path / "i"
    proc = _start(out, 10_000_000)
    _wait_for(out, 1, proc)
    before = checkpoints.checkpoints(str(out))[0][0]
    proc.send_signal(signal.SIGINT)
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, text
    assert "interrupted (SIGINT)" in text
    after = checkpoints.latest_valid(str(out))
    assert after is not None and after[1]["timesteps"] >= before


def test_eval_with_other_seeds_does_not_overwrite_the_record(tmp_path):
    import shutil

    src = os.path.join(ROOT, "agents", "pretrained", "shared_n3")
    run = tmp_path / "run"
    shutil.copytree(src, run)
    recorded = (run / "eval.json").read_text()
    assert main(["eval", str(run), "--episodes", "3", "--seed", "7", "--no-baselines"]) == 0
    assert (run / "eval.json").read_text() == recorded
    other = json.loads((run / "eval_hover_seed7_episodes3.json").read_text())
    assert other["ppo_shared"]["episodes"] == 3 and other["ppo_shared"]["seed"] == 7


def test_init_from_starts_a_new_run_from_a_trained_policy(tmp_path, capsys):
    """``--init-from DIR``: a fresh run (step counter at 0) under another config starts from
    DIR's policy weights and normalisation statistics; a run with other networks, or at
    another control rate than DIR's, is refused by name, before any training."""
    import pickle

    import torch
    from stable_baselines3 import PPO

    src = tmp_path / "src"
    at_100hz = ["--set", "control_hz=100", "--set", "substeps=2"]    # the preset's timing
    assert main(["--total-timesteps", str(2 * 768), "--out", str(src), *at_100hz, *TINY]) == 0
    dst = tmp_path / "dst"
    # one rollout at learning rate 0: the weights stay the loaded ones, the statistics go on
    assert main(["--total-timesteps", "768", "--out", str(dst), "--init-from", str(src),
                 "--preset", "realistic", "--learning-rate", "0", "--lr-schedule", "constant",
                 *TINY]) == 0
    assert f"initialised from {src}" in capsys.readouterr().out
    a = PPO.load(str(src / "model.zip"), device="cpu").policy.state_dict()
    b = PPO.load(str(dst / "model.zip"), device="cpu").policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    with open(src / "vecnormalize.pkl", "rb") as fh, open(dst / "vecnormalize.pkl", "rb") as gh:
        va, vb = pickle.load(fh), pickle.load(gh)
    assert vb.obs_rms.count > va.obs_rms.count + 768       # continued, not restarted
    # --freeze-obs-norm: the observation statistics stay DIR's, the return statistics adapt;
    # a run started from that one without the flag updates them again
    frz = tmp_path / "frozen"
    assert main(["--total-timesteps", "768", "--out", str(frz), "--init-from", str(src),
                 "--freeze-obs-norm", "--preset", "realistic", *TINY]) == 0
    assert "frozen (--freeze-obs-norm)" in capsys.readouterr().out
    with open(frz / "vecnormalize.pkl", "rb") as fh:
        vf = pickle.load(fh)
    assert vf.obs_rms.count == va.obs_rms.count
    assert (vf.obs_rms.mean == va.obs_rms.mean).all() and (vf.obs_rms.var == va.obs_rms.var).all()
    assert vf.ret_rms.count > va.ret_rms.count
    again = tmp_path / "again"
    assert main(["--total-timesteps", "768", "--out", str(again), "--init-from", str(frz),
                 *at_100hz, *TINY]) == 0
    with open(again / "vecnormalize.pkl", "rb") as fh:
        assert pickle.load(fh).obs_rms.count > vf.obs_rms.count
    assert main(["--total-timesteps", "768", "--out", str(tmp_path / "nofrom"),
                 "--freeze-obs-norm", *TINY]) == 2
    assert "--freeze-obs-norm needs --init-from" in capsys.readouterr().err
    bad = [a_ if a_ != "16,16" else "8,8" for a_ in TINY]
    assert main(["--total-timesteps", "768", "--out", str(tmp_path / "bad"), "--init-from",
                 str(src), *at_100hz, *bad]) == 2
    assert "--init-from" in capsys.readouterr().err
    # the 25 Hz default against DIR's 100 Hz: refused, with the flags that match it
    assert main(["--total-timesteps", "768", "--out", str(tmp_path / "rate"), "--init-from",
                 str(src), *TINY]) == 2
    err = capsys.readouterr().err
    assert "trained at 100 Hz with 2 substeps, this run is at 25 Hz with 8" in err
    assert "--set control_hz=100 --set substeps=2" in err and not (tmp_path / "rate" /
                                                                      "model.zip").exists()
