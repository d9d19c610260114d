"""Acceptance tests of train.py / agents.training: smoke training in both modes,
the pretrained reference policy, the equilibrium gate, the baseline registry and the
hyperparameter tables. About a minute on 2 cores."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from agents.base import Policy
from agents.constant_thrust import ConstantThrustPolicy
from agents.ppo import PPOPolicy
from agents.registry import BASELINES, baseline_names, make_baseline
from agents.training import (TASK_HOVER_TOL, GateError, equilibrium_gate,
                             latest_checkpoint)
from agents.training.cli import main
from agents.training.hyperparams import hyperparams, load, validate
from slung_env.config import EnvConfig
from slung_env.evaluation import evaluate
from slung_env.params import SystemParams
from slung_env.tasks.hover import HoverTask

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PRETRAINED = os.path.join(ROOT, "agents", "pretrained")
OUTPUTS = ("model.zip", "vecnormalize.pkl", "config.json", "eval.json", "learning_curve.png",
           "episode.gif", "throughput.json", "eval_log.json")


def _pretrained_dirs():
    if not os.path.isdir(PRETRAINED):
        return []
    return sorted(os.path.join(PRETRAINED, d) for d in os.listdir(PRETRAINED)
                  if os.path.exists(os.path.join(PRETRAINED, d, "model.zip")))


# ---------------------------------------------------------------------------- smoke training
@pytest.mark.parametrize("mode", ["shared", "central", "mappo"])
def test_smoke_training_writes_outputs_and_eval_reads_them(tmp_path, mode, capsys):
    out = tmp_path / mode
    rc = main([
        "--mode", mode, "--total-timesteps", "3000", "--num-envs", "8", "--n-steps", "32",
        "--batch-size", "256", "--n-epochs", "1", "--net", "16,16", "--episode-seconds", "2",
        "--eval-freq", "100000", "--eval-episodes", "2", "--final-episodes", "3",
        "--seed", "1", "--out", str(out), "--no-progress",
        "--perturb-scale", "0.5", "--curriculum", "0.5"])        # exercises the curriculum
    assert rc == 0
    for name in OUTPUTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    meta = json.loads((out / "config.json").read_text())
    assert meta["mode"] == mode and meta["n_quads"] == 3
    cfg = EnvConfig.from_dict(meta["env"])
    assert cfg.episode_seconds == 2.0 and cfg.payload_offset == 0.3   # rebuilt exactly
    assert meta["train_env"]["reset"]["payload_offset"] == pytest.approx(0.15)  # training only
    res = json.loads((out / "eval.json").read_text())
    assert list(res) == [f"ppo_{mode}", *baseline_names()]      # the published eval.json keys
    for m in res.values():
        assert 0.0 <= m["success_rate"] <= 1.0 and m["episodes"] == 3
    thr = json.loads((out / "throughput.json").read_text())
    assert thr["timesteps"] >= 3000 and 0.0 < thr["env_share"] < 1.0

    # eval reads the directory back (in-process CLI), json elsewhere
    path = tmp_path / f"{mode}_eval.json"
    assert main(["eval", str(out), "--episodes", "2", "--seed", "5",
                       "--json", str(path), "--no-baselines"]) == 0
    again = json.loads(path.read_text())
    assert list(again) == [f"ppo_{mode}"] and again[f"ppo_{mode}"]["seed"] == 5
    assert "ppo_" in capsys.readouterr().out

    # the loaded policy reproduces the in-training normalisation and is deterministic
    pol = PPOPolicy.load(str(out))
    a = evaluate(pol, cfg, episodes=2, seed=5)
    assert a["mean_return"] == pytest.approx(again[f"ppo_{mode}"]["mean_return"], rel=1e-9)


def test_resume_continues_from_latest_checkpoint(tmp_path):
    out = tmp_path / "r"
    common = ["--total-timesteps", "1536", "--num-envs", "8", "--n-steps", "32",
              "--batch-size", "256", "--n-epochs", "1", "--net", "16,16", "--episode-seconds",
              "1", "--eval-freq", "100000", "--eval-episodes", "2", "--final-episodes", "2",
              "--checkpoint-freq", "768", "--out", str(out), "--no-progress", "--no-gif"]
    assert main(common) == 0
    ck = latest_checkpoint(str(out))
    assert ck is not None and ck[1] is not None and ck[2] >= 1536
    common[1] = "3072"
    assert main(common + ["--resume"]) == 0
    assert latest_checkpoint(str(out))[2] > ck[2]


# ---------------------------------------------------------------------------- pretrained
def _pretrained_params():
    """Every shipped policy: the README's default (``shared_n3``) in the unit suite, the
    others in the slow suite (each compiles the kernels of its own config)."""
    dirs = _pretrained_dirs()
    if not dirs:
        return [None]
    return [d if os.path.basename(d) == "shared_n3" else pytest.param(d, marks=pytest.mark.slow)
            for d in dirs]


@pytest.mark.parametrize("directory", _pretrained_params())
def test_pretrained_beats_constant_thrust_and_matches_record(directory, tmp_path):
    if directory is None:
        pytest.fail("no pretrained policy in agents/pretrained/")
    size = sum(os.path.getsize(os.path.join(directory, f)) for f in os.listdir(directory))
    assert size < 1_000_000
    meta = json.loads(open(os.path.join(directory, "config.json")).read())
    recorded = json.loads(open(os.path.join(directory, "eval.json")).read())
    cfg = EnvConfig.from_dict(meta["env"])
    # the evaluation perturbations are the protocol's (its task's) defaults, not shrunk
    assert cfg.reset == EnvConfig(task=cfg.task, n=cfg.n).reset

    path = tmp_path / "not_yet_made" / "eval10.json"   # --json creates its folder
    assert main(["eval", directory, "--episodes", "10", "--json", str(path)]) == 0
    res = json.loads(path.read_text())
    name = f"ppo_{meta['mode']}"
    ppo, ct = res[name], res["constant_thrust"]
    assert ppo["success_rate"] > ct["success_rate"]
    assert ppo["mean_return"] > ct["mean_return"]
    # within noise of the recorded 100-episode rate: binomial 3 sigma for 10 episodes (the
    # 10 seeds are the first 10 of the 100, so this also guards against a changed policy)
    p = recorded[name]["success_rate"]
    assert recorded[name]["episodes"] >= 100
    sigma = math.sqrt(max(p * (1 - p), 0.05 * 0.95) / 10)
    assert abs(ppo["success_rate"] - p) <= 3 * sigma + 1e-9, (ppo["success_rate"], p)


def test_eval_under_a_preset_writes_its_own_file(tmp_path, capsys):
    """``train.py eval DIR --preset realistic``: the policy meets the preset's wind, noise and
    latencies (different episodes from its own env), into a file of its own; a bad preset
    is refused naming the parameter."""
    directory = os.path.join(ROOT, "agents", "pretrained", "shared_n3")
    plain, windy = tmp_path / "plain.json", tmp_path / "windy.json"
    assert main(["eval", directory, "--episodes", "2", "--no-baselines", "--json", str(plain)]) == 0
    assert main(["eval", directory, "--episodes", "2", "--no-baselines", "--preset", "realistic",
                 "--json", str(windy)]) == 0
    a, b = (json.loads(f.read_text())["ppo_shared"] for f in (plain, windy))
    assert a["mean_return"] != b["mean_return"]
    assert main(["eval", directory, "--episodes", "1", "--preset", "gale"]) == 2
    assert "preset" in capsys.readouterr().err


def test_eval_set_evaluates_a_changed_config_into_its_own_file(tmp_path, capsys):
    """``train.py eval DIR --set FIELD=VALUE``: the shipped policy flies the changed config
    (its result is ``evaluate`` on that config, not on the run's own), into a file of its
    own that records the change; a change of the policy's observation size is refused by
    field, before anything runs, as is a --json onto the record, and a bad field or value
    is refused with training's own message. The recorded eval.json is never touched."""
    import shutil

    from slung_env.evaluation import EVAL_SEED

    run = tmp_path / "run"
    shutil.copytree(os.path.join(PRETRAINED, "shared_n3"), run)
    record, files = (run / "eval.json").read_bytes(), sorted(os.listdir(run))
    assert main(["eval", str(run), "--episodes", "2", "--no-baselines",
                 "--set", "payload_mass=2.0", "--set", "w_position=4"]) == 0
    name = f"eval_hover_payload_mass=2.0_w_position=4_seed{EVAL_SEED}_episodes2.json"
    assert sorted(os.listdir(run)) == sorted(files + [name])
    res = json.loads((run / name).read_text())
    assert res["config"]["changes"] == {"payload_mass": 2.0, "w_position": 4}
    saved = EnvConfig.from_dict(json.loads((run / "config.json").read_text())["env"])
    changed = EnvConfig.from_dict(res["config"]["env"])
    assert changed == saved.replace(payload_mass=2.0, w_position=4) != saved
    pol = PPOPolicy.load(str(run))
    ran = res["ppo_shared"]["mean_return"]
    assert ran == pytest.approx(evaluate(pol, changed, episodes=2)["mean_return"], rel=1e-9)
    assert ran != pytest.approx(evaluate(pol, saved, episodes=2)["mean_return"], rel=1e-6)
    capsys.readouterr()

    def refused(*argv):
        assert main(["eval", str(run), "--episodes", "2", "--no-baselines", *argv]) == 2
        out = capsys.readouterr()
        assert "wrote" not in out.out and sorted(os.listdir(run)) == sorted(files + [name])
        return out.err

    err = refused("--set", "payload_mass=2.0", "--set", "n=4")
    assert ("--set n=4 would change the policy's observation or action size: the policy "
            "takes observations of size 55 and gives actions of size 4; task 'hover' (n = 4) "
            "has observations of size 61") in err and "payload_mass" not in err
    assert "recorded eval.json" in refused("--set", "payload_mass=2.0", "--json",
                                           str(run / "eval.json"))
    # the same parser and checks as training's --set
    for item, words in (("nosuch=1", "unknown EnvConfig field(s) ['nosuch']"),
                        ("thrust_ratio=0.5", "thrust_ratio"), ("w_position", "FIELD=VALUE")):
        assert words in refused("--set", item)
        assert main(["--set", item, "--out", str(tmp_path / "x"), "--no-progress"]) == 2
        assert words in capsys.readouterr().err
    assert (run / "eval.json").read_bytes() == record


# ---------------------------------------------------------------------------- equilibrium gate
def test_gate_refuses_payload_outside_attachment_hull(tmp_path, capsys):
    p = SystemParams.paper_example(3).to_dict()
    p["rho"] = (np.asarray(p["rho"]) + [2.0, 0.0, 0.0]).tolist()   # CoM outside the hull
    cfg_file = tmp_path / "unbalanced.json"
    cfg_file.write_text(json.dumps({"n": 3, "params": p}))
    out = tmp_path / "run"
    rc = main(["--config", str(cfg_file), "--out", str(out), "--total-timesteps", "1000",
                     "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "REFUSING TO TRAIN" in err and "convex hull" in err and "Traceback" not in err
    assert not (out / "model.zip").exists()


def test_gate_refuses_drifting_hover_action():
    class Biased(Policy):
        name = "biased"

        def act_task(self, task):   # a hover action mis-mapped by 1e-3 of the hover share
            a = np.zeros((task.B, task.n, 4))
            a[..., 0] = 1e-3
            return a

    cfg = EnvConfig()
    drift = equilibrium_gate(cfg, duration=1.0, verbose=False)
    assert max(drift["task"].values()) < TASK_HOVER_TOL
    with pytest.raises(GateError, match="drift"):
        equilibrium_gate(cfg, duration=1.0, policy=Biased(), verbose=False)
    assert max(equilibrium_gate(cfg, duration=1.0, policy=ConstantThrustPolicy(),
                                      verbose=False)["physics"].values()) < 1e-10


@pytest.mark.parametrize("mode", ["normalized", "ctbr"])
def test_gate_passes_the_realistic_preset_in_still_air(mode):
    """``--preset realistic`` trains: the gate's rollout runs without the wind, pushes,
    randomisation and noise (they move the hover on purpose), keeping the motor lag,
    latencies and the action mode, and a mis-mapped hover action still fails it."""
    from agents.training.gate import undisturbed

    cfg = EnvConfig(n=3, preset="realistic", action_mode=mode)
    calm = undisturbed(cfg).realism
    assert calm.active and calm.motor_tau == cfg.realism.motor_tau and calm.obs_latency == 1
    assert not (calm.wind_on or calm.push_on or calm.randomization_on)
    assert calm.noise_position == 0 and calm.bias_link == 0 and cfg.realism.wind_on
    drift = equilibrium_gate(cfg, duration=1.0, verbose=False)
    assert max(drift["task"].values()) < TASK_HOVER_TOL

    class Biased(Policy):
        name = "biased"

        def act_task(self, task):
            a = np.zeros((task.B, task.n, 4))
            a[..., 0] = 1e-3
            return a

    with pytest.raises(GateError, match="drift"):
        equilibrium_gate(cfg, duration=1.0, policy=Biased(), verbose=False)


def test_gate_refuses_invalid_set_value(tmp_path, capsys):
    rc = main(["--set", "thrust_ratio=0.5", "--out", str(tmp_path / "x"), "--no-progress"])
    assert rc == 2 and "thrust_ratio" in capsys.readouterr().err


def test_registry_lists_exactly_the_baselines_and_each_builds():
    assert baseline_names() == ("constant_thrust", "geometric") == tuple(BASELINES)
    cfg = EnvConfig()
    task = HoverTask(cfg, 2)
    task.reset(seeds=[0, 1])
    for name in baseline_names():
        pol = make_baseline(name, cfg)
        assert isinstance(pol, Policy) and not isinstance(pol, PPOPolicy)
        assert pol.name == name                       # the key of its results in eval.json
        pol.reset(task)
        a = pol.act_task(task)
        assert a.shape == (2, cfg.n, 4) and np.all(np.isfinite(a))
    with pytest.raises(ValueError, match="unknown baseline"):
        make_baseline("ppo_shared", cfg)


# ---------------------------------------------------------------------------- hyperparameters
def test_hyperparams_tables_are_valid_and_copied():
    hp = hyperparams("shared")
    assert hp["net_arch"] == (128, 128) and hp["num_envs"] == 64
    central = hyperparams("central")        # the fast default (docs/training.md, "Time to policy")
    assert central["net_arch"] == (128, 128) and central["lr_schedule"] == "constant"
    hp["learning_rate"] = -1.0                        # a copy: the table is unchanged
    assert hyperparams("shared")["learning_rate"] > 0
    with pytest.raises(ValueError, match="unknown mode"):
        hyperparams("decentral")
    tables = json.loads(json.dumps(load()))
    tables["shared"]["n_step"] = 64                   # a typo must not pass silently
    with pytest.raises(ValueError, match="unknown"):
        validate(tables)
    tables = json.loads(json.dumps(load()))
    tables["central"]["reward"] = {"w_position": 1.0}   # the reward is the env's, not PPO's
    with pytest.raises(ValueError, match="unknown"):
        validate(tables)


def test_training_package_and_cli_import_without_torch():
    code = ("import sys, agents.training, agents.training.cli, agents.registry, slung_env; "
            "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    assert out.strip() == "[]"


def test_linear_lr_anneals_over_steps_or_the_wall_time_cap_whichever_ends_first():
    import pickle
    import time as _time

    from agents.training.schedules import LinearLR

    lr = LinearLR(1e-3, floor=0.05)
    assert lr(1.0) == 1e-3 and lr(0.5) == 5e-4 and lr(0.0) == 5e-5      # steps only
    lr.set_time_budget(0.2)
    assert lr(1.0) <= 1e-3 and lr(0.1) == pytest.approx(1e-4, rel=1e-6)  # steps end first
    _time.sleep(0.1)
    assert lr(1.0) < 0.6e-3                                              # half the time gone
    _time.sleep(0.15)
    assert lr(1.0) == 5e-5                                               # the cap has passed
    back = pickle.loads(pickle.dumps(lr))                                # stored in model.zip
    assert back(1.0) == 5e-5
    back.set_time_budget(None)
    assert back(1.0) == 1e-3
    with pytest.raises(ValueError, match="lr"):
        LinearLR(0.0)


def test_preset_and_action_mode_flags_reach_the_config(tmp_path, capsys):
    from agents.training.cli import _train_parser
    from agents.training.config_io import build_config

    args = _train_parser().parse_args(["--preset", "realistic", "--action-mode", "ctbr"])
    cfg = build_config(args)
    assert cfg.realism.preset == "realistic" and cfg.action_mode == "ctbr"
    assert cfg.realism.motor_tau > 0                      # the preset's values, not just its name
    # ... also over a --config whose realism group is written out (a plain run's config.json)
    plain = os.path.join(PRETRAINED, "central_n3", "config.json")
    over = build_config(_train_parser().parse_args(["--config", plain, "--preset", "realistic"]))
    assert over.realism == cfg.realism and over.payload_mass == cfg.payload_mass
    rc = main(["--preset", "bogus", "--out", str(tmp_path / "x"), "--no-progress"])
    assert rc == 2 and "preset" in capsys.readouterr().err


def test_control_hz_flag_keeps_the_physics_step(tmp_path):
    """``--control-hz HZ`` keeps the 5 ms physics step (or a ``--config``'s own): 100 Hz
    gives 2 substeps, 50 Hz 4; ``--set substeps=K`` beside it rules; a rate that does not
    divide the physics rate is refused with the way out."""
    import json

    from agents.training.cli import _train_parser
    from agents.training.config_io import build_config
    from agents.training.gate import GateError

    def cfg(*flags):
        return build_config(_train_parser().parse_args(list(flags)))

    for hz, sub in ((100, 2), (50, 4), (25, 8), (200, 1)):
        c = cfg("--control-hz", str(hz))
        assert (c.control_hz, c.timing.substeps, c.physics_dt) == (hz, sub, pytest.approx(0.005))
    c = cfg("--control-hz", "100", "--set", "substeps=8")
    assert c.timing.substeps == 8 and c.physics_dt == pytest.approx(0.00125)
    path = tmp_path / "fine.json"
    path.write_text(json.dumps({"control_hz": 100.0, "substeps": 4}))   # a 2.5 ms step
    c = cfg("--config", str(path), "--control-hz", "50")
    assert c.timing.substeps == 8 and c.physics_dt == pytest.approx(0.0025)
    with pytest.raises(GateError, match=r"--control-hz 30 is not a whole fraction of the "
                                        r"physics rate \(200 Hz.*--set substeps=K"):
        cfg("--control-hz", "30")
    c = cfg("--control-hz", "30", "--set", "substeps=7")
    assert c.timing.substeps == 7


def test_torchrl_mappo_reads_the_env_flags_as_train_py_does(capsys):
    """``agents.torchrl_mappo``'s ``--control-hz`` / ``--set`` give the same EnvConfig
    keywords as ``train.py``'s (no torchrl needed to check them); a bad one exits 2 with
    the parameter named, before any training."""
    import argparse

    from agents import torchrl_mappo as T

    def over(*flags):
        ap = argparse.ArgumentParser()
        ap.add_argument("--control-hz", type=float, default=None)
        ap.add_argument("--set", action="append", default=[])
        return T.env_overrides(ap.parse_args(list(flags)))

    assert over() == {}
    assert over("--control-hz", "100") == {"control_hz": 100.0, "substeps": 2}
    assert over("--set", "episode_seconds=4", "--set", "n=4") == {"episode_seconds": 4,
                                                                  "n": 4}
    assert T.main(["--set", "w_bogus=1"]) == 2
    assert "w_bogus" in capsys.readouterr().err
    assert T.main(["--control-hz", "30"]) == 2
    assert "--control-hz 30" in capsys.readouterr().err
