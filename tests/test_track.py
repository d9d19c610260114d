"""The ``track`` task: references, the observation's future points, the
tracking metrics and the geometric controller's feed-forward."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents import GeometricController
from slung_env import EnvConfig
from slung_env import fields as F
from slung_env.evaluation import evaluate
from slung_env.envs.parallel_env import parallel_env
from slung_env.tasks import make_task
from slung_env.tasks.track import SNAP_A, SNAP_V, _snap


def _ref(task, b=0, T=12.0, dt=0.005):
    ts = np.arange(0.0, T, dt)
    x, v, a, p, dp = task.reference_at([b], ts[None])
    return ts, x[0], v[0], a[0], p[0], dp[0]


@pytest.mark.parametrize("kind", ["circle", "figure_eight", "random"])
def test_reference_is_smooth_bounded_and_starts_at_rest(kind):
    t = make_task(task="track", n=3, reference=kind, reference_size=2.0, reference_speed=1.0,
                  target=(0.5, -0.5, -1.0))
    t.reset(seeds=[4])
    ts, x, v, a, p, dp = _ref(t)
    np.testing.assert_allclose(x[0], [0.5, -0.5, -1.0], atol=1e-12)
    np.testing.assert_allclose(v[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(a[0], 0.0, atol=1e-12)
    assert p[0] == 0.0
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= 1.0 + 1e-9
    if kind != "random":            # random: segments stretch to keep reference_max_accel
        assert speed.max() >= 0.99                              # the peak is the bound
    np.testing.assert_allclose(np.gradient(x, ts, axis=0)[2:-2], v[2:-2], atol=2e-4)
    np.testing.assert_allclose(np.gradient(v, ts, axis=0)[2:-2], a[2:-2], atol=2e-3)
    np.testing.assert_allclose(np.gradient(p, ts)[2:-2], dp[2:-2], atol=2e-3)
    np.testing.assert_allclose(x[:, 2], -1.0)                    # a horizontal reference
    if kind == "random":
        assert np.linalg.norm(a, axis=1).max() <= 1.0 + 1e-9     # reference_max_accel
    else:
        width = np.ptp(x[:, 0]) if kind == "figure_eight" else np.ptp(x[:, 1])
        assert width == pytest.approx(2.0, abs=1e-3)
    assert np.degrees(np.abs(p).max()) <= 15.0 + 1e-9


def test_min_snap_constants():
    s = np.linspace(0, 1, 10001)
    h, dh, ddh = _snap(s)
    assert h[0] == 0 and h[-1] == 1 and dh.max() == pytest.approx(SNAP_V)
    assert np.abs(ddh).max() == pytest.approx(SNAP_A, rel=1e-6)
    # velocity, acceleration and jerk vanish at both ends
    assert dh[0] == dh[-1] == 0 and ddh[0] == 0 and abs(ddh[-1]) < 1e-12


def test_random_reference_is_drawn_per_system_and_seeded():
    a = make_task(task="track", n=3, reference="random", num_envs=2)
    b = make_task(task="track", n=3, reference="random", num_envs=2)
    a.reset(seeds=[1, 2])
    b.reset(seeds=[1, 2])
    xa, xb = _ref(a, 0)[1], _ref(b, 0)[1]
    np.testing.assert_array_equal(xa, xb)
    assert not np.allclose(_ref(a, 0)[1], _ref(a, 1)[1])


def test_target_follows_the_reference_and_observation_carries_future_points():
    cfg = dict(task="track", n=3, reference="figure_eight", reference_horizon=3,
               reference_spacing=0.2)
    t = make_task(**cfg)
    t.reset(seeds=[0])
    assert t.obs_dim == F.obs_dim(3) + 1 + 4 * 3
    assert t.state_dim == F.global_state_dim(3) + 1 + 4 * 3
    hz = t.config.control_hz
    for _ in range(150):
        t.step(np.zeros((1, 3, 4)))
    now = t.t[0] / hz
    x, v, a, p, dp = t.reference_at([0], np.array([[now, now + 0.2, now + 0.4, now + 0.6]]))
    np.testing.assert_allclose(t.target[0], x[0, 0], atol=1e-12)
    np.testing.assert_allclose(t.ref_acc[0], a[0, 0], atol=1e-12)
    s = t.observation_structure(3, 3)
    x0 = t.state(0).x0
    for i in range(3):
        ob = t.obs[0, i]
        assert ob[s["reference.yaw"]][0] == pytest.approx(p[0, 0], abs=1e-6)
        for k in range(3):
            np.testing.assert_allclose(ob[s[f"reference[{k}].position"]], x[0, k + 1] - x0,
                                       atol=1e-5)
            assert ob[s[f"reference[{k}].yaw"]][0] == pytest.approx(p[0, k + 1], abs=1e-6)
        np.testing.assert_allclose(ob[0:3], x0 - t.target[0], atol=1e-5)   # hover's error
    e = parallel_env(**cfg)
    obs, _ = e.reset(seed=0)
    assert e.observation_space("quad_0").shape == (t.obs_dim,)


def test_reward_is_one_on_the_reference():
    t = make_task(task="track", n=3, reference="circle")
    t.reset(seeds=[0], perturb=False)
    assert t.reward[0] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("bad, match", [
    ({"reference": "square"}, "EnvConfig.reference"),
    ({"reference_size": 0.0}, "EnvConfig.reference_size"),
    ({"reference_speed": -1.0}, "EnvConfig.reference_speed"),
    ({"reference_horizon": -1}, "EnvConfig.reference_horizon"),
    ({"reference_horizon": 2.5}, "EnvConfig.reference_horizon"),
    ({"reference_spacing": 0.0}, "EnvConfig.reference_spacing"),
    ({"reference_yaw_deg": 120.0}, "EnvConfig.reference_yaw_deg"),
    ({"reference_max_accel": 0.0}, "EnvConfig.reference_max_accel"),
    ({"rms_tol": 0.0}, "EnvConfig.rms_tol"),
])
def test_bad_options_name_the_parameter(bad, match):
    with pytest.raises(ValueError, match=match):
        make_task(task="track", **bad)


def test_geometric_tracks_the_figure_eight_within_5_cm():
    """Acceptance: figure-eight 2 m wide at 1 m/s peak, n = 3: geometric RMS <= 0.05 m."""
    cfg = EnvConfig.make(task="track", n=3, reference="figure_eight", reference_size=2.0,
                         reference_speed=1.0)
    m = evaluate(GeometricController(cfg), cfg, episodes=4)
    assert m["rms_position_error"] <= 0.05, m
    assert m["max_position_error"] < 0.15 and m["success_rate"] == 1.0
    assert m["reference"] == "figure_eight" and m["rms_tol_m"] == 0.10


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["circle", "random"])
def test_geometric_tracks_the_other_references(kind):
    cfg = EnvConfig.make(task="track", n=4, reference=kind)
    m = evaluate(GeometricController(cfg), cfg, episodes=6)
    # 0.08 m: at the default 25 Hz each action is held 40 ms (the random references' turns
    # cost most); the acceptance bound (figure-eight, n = 3) is the test above
    assert m["success_rate"] == 1.0 and m["rms_position_error"] <= 0.08, m


def test_track_success_needs_the_rms_bound():
    cfg = EnvConfig.make(task="track", n=3, reference="figure_eight", rms_tol=0.001,
                         episode_seconds=3.0)
    m = evaluate(GeometricController(cfg), cfg, episodes=2)
    assert m["success_rate"] == 0.0 and math.isfinite(m["rms_position_error"])
