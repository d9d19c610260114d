"""Shared-policy PPO on Ray RLlib (extra ``rllib``: pip install -e ".[rllib]").

Starts a real local Ray instance (``ray start --head --block`` on 127.0.0.1, its own port
and temp dir), joins it by address, trains a few PPO iterations with 2 remote env
runners, and stops that instance (its own process group only)."""

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

pytestmark = pytest.mark.rllib
ray = pytest.importorskip("ray", reason="needs the 'rllib' extra: pip install -e \".[rllib]\"")
pytest.importorskip("ray.rllib", reason="needs the 'rllib' extra: pip install -e \".[rllib]\"")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def compiled():
    """The env kernels compiled here first, into the on-disk cache the runners load from
    (``SLUNG_CACHE_DIR``, inherited through the head): after an edit of the package, two
    runners compiling them at once on 2 cores outlast RLlib's 60 s sample timeout, and
    the first iteration comes back without samples."""
    from slung_env.envs.parallel_env import parallel_env
    from slung_env.envs.vector import SlungGymVectorEnv

    vec = SlungGymVectorEnv(2, autoreset_mode="NextStep", n=3)
    vec.reset(seed=0)
    vec.step(np.zeros((2, *vec.single_action_space.shape), dtype=np.float32))
    env = parallel_env(n=3)
    env.reset(seed=0)
    env.step({a: np.zeros(env.action_space(a).shape, dtype=np.float32) for a in env.agents})


@pytest.fixture(scope="module")
def ray_head(compiled):
    """A head node of our own on loopback, yielded as its address; stopped at the end."""
    port = _free_port()
    tmp = tempfile.mkdtemp(prefix="r14", dir="/tmp")          # short: unix socket paths
    exe = os.path.join(os.path.dirname(sys.executable), "ray")
    cmd = [exe, "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={port}",
           "--num-cpus=2", "--num-gpus=0", "--include-dashboard=false", "--disable-usage-stats",
           f"--temp-dir={tmp}", "--object-store-memory=150000000"]
    # Ray >= 2.5x turns token authentication on: a fresh token of our own, passed to the
    # head and to this driver (and its workers) by RAY_AUTH_TOKEN_PATH, never ~/.ray
    token = os.path.join(tmp, "auth_token")
    with open(token, "w") as fh:
        fh.write(secrets.token_hex(32))
    # loopback only: Ray turns --node-ip-address=127.0.0.1 into the host's routable address
    # unless its single-machine mode is on (ENABLE_RAY_CLUSTER=False, read from this
    # variable at import: set for the head, this driver and, through the raylet, workers)
    env = {"RAY_AUTH_TOKEN_PATH": token, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    old_env = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    import ray._private.ray_constants as rc

    old_cluster, rc.ENABLE_RAY_CLUSTER = rc.ENABLE_RAY_CLUSTER, False
    log = open(os.path.join(tmp, "head.log"), "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.time() + 120
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"ray start exited: {open(log.name).read()[-2000:]}")
            try:
                ray.init(address=address, log_to_driver=False)
                break
            except Exception:
                if time.time() > deadline:
                    raise
                time.sleep(2)
        yield address
    finally:
        ray.shutdown()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)               # our head's process group
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=30)
        log.close()
        shutil.rmtree(tmp, ignore_errors=True)
        rc.ENABLE_RAY_CLUSTER = old_cluster
        for k, v in old_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def test_ppo_learns_through_two_remote_env_runners(ray_head):
    from slung_env.integrations.rllib import train

    res = train(address=ray_head, num_env_runners=2, iterations=10,
                env_config={"n": 3, "episode_seconds": 2.0}, rollout_fragment_length=400,
                minibatch_size=200, num_epochs=8, lr=1e-3, seed=0)
    # the run went through Ray workers: two remote runner processes, not the driver
    pids = res["runner_pids"]
    assert len(pids) == 2 and len(set(pids)) == 2 and os.getpid() not in pids
    assert res["cluster_resources"].get("CPU") == 2.0 and res["nodes"] == 1
    assert {n["NodeManagerAddress"] for n in ray.nodes()} == {"127.0.0.1"}     # loopback
    rows = res["iterations"]
    assert rows[-1]["env_steps"] >= 10 * 800
    ret = np.array([r["episode_return_mean"] for r in rows if r["episode_return_mean"] is not None])
    assert len(ret) >= 8
    # the mean return rises: a positive trend over the iterations, and the last three
    # above the first two (RLlib's mean is over the last 20 episodes)
    slope = np.polyfit(np.arange(len(ret)), ret, 1)[0]
    assert slope > 0 and ret[-3:].mean() > ret[:2].mean(), ret.round(1).tolist()


def test_central_mode_samples_batched_vector_envs_and_evaluates(ray_head):
    """The central mode: each remote runner steps ONE SlungGymVectorEnv of its systems
    (RLlib's VECTOR_ENTRY_POINT), every runner's policy is the learner's and starts at the
    asked log std and SB3's head (the module's own setup applies them: a runner that
    missed a weight sync would still start there), the observation filter's statistics
    come back, and the trained module acts on the evaluation protocol through RLlibPolicy
    with that filter."""
    import torch

    from slung_env import EnvConfig
    from slung_env.evaluation import evaluate
    from slung_env.integrations.rllib import CENTRAL_MODULE, RLlibPolicy, obs_filter, ppo_config
    from slung_env.envs.vector import SlungGymVectorEnv

    env_config = {"n": 3, "episode_seconds": 1.0}
    cfg = ppo_config(2, env_config, mode="central", num_envs_per_env_runner=8,
                     rollout_fragment_length=25, minibatch_size=200, log_std_init=-1.5)
    algo = cfg.build_algo()
    try:
        def head(pi):
            """(log std, the output layer's row norms, whether its bias is zero) of ``pi``."""
            logstd = [p.detach().numpy().copy() for n_, p in pi.named_parameters()
                      if n_.endswith("log_std")]
            last = [m for m in pi.modules() if isinstance(m, torch.nn.Linear)][-1]
            return (logstd[0], np.linalg.norm(last.weight.detach().numpy(), axis=1),
                    not last.bias.detach().numpy().any())

        def probe(runner):
            env = runner.env.unwrapped
            pi = {k: v.detach().numpy().copy() for k, v in runner.module.pi.state_dict().items()}
            return type(env).__name__, env.num_envs, head(runner.module.pi), pi

        learner_pi = algo.learner_group._learner.module[CENTRAL_MODULE].pi
        mine = {k: v.detach().numpy() for k, v in learner_pi.state_dict().items()}
        info = algo.env_runner_group.foreach_env_runner(probe, local_env_runner=False)
        assert [i[:2] for i in info] == [(SlungGymVectorEnv.__name__, 8)] * 2
        for logstd, norms, zero_bias in [head(learner_pi)] + [i[2] for i in info]:
            # a free log std at -1.5; SB3's policy head: orthogonal rows of norm 0.01, zero bias
            assert np.all(logstd == -1.5) and np.allclose(norms, 0.01) and zero_bias
        for _, _, _, pi in info:                    # each runner samples the learner's policy
            assert pi.keys() == mine.keys() and all(np.array_equal(pi[k], mine[k]) for k in pi)
        rows = [algo.train() for _ in range(2)]
        assert rows[-1]["env_runners"]["num_env_steps_sampled_lifetime"] >= 2 * 2 * 8 * 25
        mean, std, clip = obs_filter(algo)
        dim = EnvConfig(**env_config).n * 22 + 18
        assert mean.shape == std.shape == (dim,) and np.all(std > 0) and clip == 10.0
        # the free log std stays one number per action, state-independent, on the learner
        mod = algo.get_module(CENTRAL_MODULE)
        ls = [p for n_, p in mod.named_parameters() if n_.endswith("log_std")][0]
        assert ls.shape == (12,) and torch.all((ls + 1.5).abs() < 0.1)
        pol = RLlibPolicy(mod, mode="central", obs_filter=(mean, std, clip))
        m = evaluate(pol, EnvConfig(**env_config), episodes=4)
        assert m["episodes"] == 4 and np.isfinite(m["mean_return"])
    finally:
        algo.stop()


def test_bad_mode_and_settings_are_refused():
    from slung_env.integrations.rllib import ppo_config

    with pytest.raises(ValueError, match="mode must be one of"):
        ppo_config(1, mode="mappo")
    with pytest.raises(ValueError, match=r"unknown settings \['lr_schedule'\]"):
        ppo_config(1, mode="central", lr_schedule="linear")


def test_shared_mode_filter_is_per_agent_and_evaluates(ray_head):
    """The shared mode with ``normalize_obs``: RLlib's multi-agent filter keeps one set of
    statistics per quad; ``obs_filter`` returns them by agent and ``RLlibPolicy`` applies
    quad i's to quad i's observation."""
    from slung_env import EnvConfig
    from slung_env import fields as F
    from slung_env.evaluation import evaluate
    from slung_env.integrations.rllib import MODULE, RLlibPolicy, obs_filter, ppo_config

    env_config = {"n": 3, "episode_seconds": 1.0}
    cfg = ppo_config(2, env_config, mode="shared", rollout_fragment_length=50,
                     minibatch_size=100, normalize_obs=True, log_std_init=-1.0,
                     pi_output_gain=0.01)
    algo = cfg.build_algo()
    try:
        algo.train()
        f = obs_filter(algo)
        assert sorted(f) == ["quad_0", "quad_1", "quad_2"]
        dim = F.obs_dim(3)
        assert all(m.shape == s.shape == (dim,) and np.all(np.isfinite(m)) and np.all(s >= 0)
                   for m, s, _ in f.values())
        # each quad has its own statistics: its own attachment point rho_i (constant, so
        # its std is 0 and its mean is rho_i in the payload frame)
        o, k = F.OBS_FIELDS["rho"]
        rho = slice(o, o + k)
        assert not np.allclose(f["quad_0"][0][rho], f["quad_1"][0][rho])
        assert np.allclose(f["quad_0"][1][rho], 0.0)
        m = evaluate(RLlibPolicy(algo.get_module(MODULE), mode="shared", obs_filter=f),
                     EnvConfig(**env_config), episodes=3)
        assert m["episodes"] == 3 and np.isfinite(m["mean_return"])
    finally:
        algo.stop()


def test_train_py_forwards_its_environment_flags(monkeypatch, capsys):
    """``train.py --backend rllib`` builds every env copy with the same EnvConfig keywords
    as an SB3 run (``--set``, ``--control-hz``, ``--preset``, ...; ``flag_overrides``);
    ``--config`` and invalid keywords are refused before Ray is touched."""
    from agents.training.cli import main
    from slung_env.integrations import rllib

    seen = {}

    def fake_train(**kw):
        seen.update(kw)
        return {}

    monkeypatch.setattr(rllib, "train", fake_train)
    assert main(["--backend", "rllib", "--mode", "central", "--n-quads", "4", "--preset",
                 "realistic", "--set", "control_hz=100", "--set", "substeps=2",
                 "--episode-seconds", "2", "--iterations", "1", "--out", "/tmp/unused"]) == 0
    assert seen["env_config"] == {"n": 4, "preset": "realistic", "control_hz": 100,
                                  "substeps": 2, "episode_seconds": 2.0}
    assert main(["--backend", "rllib", "--config", "x.json"]) == 2
    assert "not --config" in capsys.readouterr().err
    assert main(["--backend", "rllib", "--set", "substeps=0", "--iterations", "1"]) == 2
    assert "EnvConfig.substeps must be an integer in [1, 1000]" in capsys.readouterr().err
