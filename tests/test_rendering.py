"""Rendering (``slung_env.rendering``) and the envs' ``render()``: frame format, that the
frame follows the state, "up is up" (e3 points DOWN in the physics), and the episode
recorders (GIF, time-series plot)."""

from __future__ import annotations

import importlib.util
import math

import imageio.v3 as iio
import numpy as np
import pytest

from agents.constant_thrust import ConstantThrustPolicy
from slung_env.config import EnvConfig
from slung_env.physics.dynamics import hover_state, quad_positions
from slung_env.envs.gym_env import SlungGymEnv
from slung_env.envs.parallel_env import parallel_env
from slung_env.rendering import (PAYLOAD_COLOR, QUAD_COLORS, Renderer, plot_episode,
                                 record_episode, render_frame)
from slung_env.tasks.hover import HoverTask


def color_mask(frame: np.ndarray, color, tol: float = 12.0) -> np.ndarray:
    return np.linalg.norm(frame.astype(float) - np.asarray(color, float), axis=-1) < tol


def hue_mask(frame: np.ndarray, color, cos_min: float = 0.9995) -> np.ndarray:
    """Pixels whose colour is a shade of ``color`` (same direction in RGB space)."""
    f = frame.astype(float)
    c = np.asarray(color, float)
    cos = (f @ c) / (np.linalg.norm(f, axis=-1) * np.linalg.norm(c) + 1e-9)
    return cos > cos_min


@pytest.mark.parametrize("n", [1, 3, 6])
def test_frame_format(n):
    cfg = EnvConfig.make(n=n)
    f = render_frame(cfg, hover_state(cfg.system_params), width=320, height=240)
    assert f.shape == (240, 320, 3) and f.dtype == np.uint8
    assert len(np.unique(f.reshape(-1, 3), axis=0)) > 20  # something is drawn


def test_frame_follows_state():
    cfg = EnvConfig.make(n=3)
    s = hover_state(cfg.system_params)
    f0 = render_frame(cfg, s, 200, 200)
    f0b = render_frame(cfg, s.copy(), 200, 200)
    np.testing.assert_array_equal(f0, f0b)  # deterministic
    moved = hover_state(cfg.system_params, (0.0, 0.3, -0.2))
    f1 = render_frame(cfg, moved, 200, 200)
    assert np.count_nonzero(np.any(f0 != f1, axis=-1)) > 200
    # payload climbs 0.3 m (e3 down: z decreases): its pixels move up on screen
    rows0 = np.nonzero(hue_mask(f0, PAYLOAD_COLOR))[0]
    up = hover_state(cfg.system_params, (0.0, 0.0, -0.3))
    rows1 = np.nonzero(hue_mask(render_frame(cfg, up, 200, 200), PAYLOAD_COLOR))[0]
    assert rows1.mean() < rows0.mean() - 10


def test_up_is_up():
    """Quads hang 1 m ABOVE the payload (x_i[2] < x0[2] with e3 down): on screen they are
    higher, i.e. at smaller row indices, both by the camera and in the drawn pixels."""
    cfg = EnvConfig.make(n=3)
    s = hover_state(cfg.system_params)
    r = Renderer(cfg, 300, 300)
    X = quad_positions(cfg.system_params, s)
    rows_q = r.project(X)[:, 1]
    row_p = r.project(s.x0)[1]
    assert np.all(rows_q < row_p - 50)
    frame = r.render(s)
    for i in range(3):
        mq = color_mask(frame, QUAD_COLORS[i])
        assert mq.sum() > 10
        assert np.nonzero(mq)[0].mean() < row_p
    mp = hue_mask(frame, PAYLOAD_COLOR)
    assert mp.sum() > 500
    assert np.nonzero(color_mask(frame, QUAD_COLORS[0]))[0].max() < np.nonzero(mp)[0].mean()


def test_render_params_and_non_finite_state():
    cfg = EnvConfig.make(n=2)
    f = render_frame(cfg.system_params, hover_state(cfg.system_params), 100, 100)  # a SystemParams
    assert f.shape == (100, 100, 3)
    bad = hover_state(cfg.system_params)
    bad.data[5] = np.nan
    f2 = render_frame(cfg, bad, 100, 100)  # a blown-up state still gives a frame
    assert f2.shape == (100, 100, 3) and f2.dtype == np.uint8
    with pytest.raises(ValueError, match="EnvConfig or a SystemParams"):
        render_frame("paper", hover_state(cfg.system_params))
    with pytest.raises(ValueError, match="width"):
        render_frame(cfg, hover_state(cfg.system_params), width=0)
    with pytest.raises(ValueError, match="n=2"):
        render_frame(cfg, hover_state(EnvConfig.make(n=3).system_params))


def test_env_render_modes():
    p = parallel_env(render_mode="rgb_array", n=3)
    p.reset(seed=0)
    f0 = p.render()
    assert f0.shape == (480, 480, 3) and f0.dtype == np.uint8
    np.testing.assert_array_equal(f0, render_frame(p.config, p.task.state(0)))
    for _ in range(8):                                 # 0.32 s of climbing and rolling
        p.step({a: np.array([1.0, 0.5, 0.0, 0.0]) for a in p.agents})
    assert p.agents and not np.array_equal(p.render(), f0)
    p.close()
    g = SlungGymEnv(render_mode="rgb_array", n=2)
    g.reset(seed=0)
    assert g.render().shape == (480, 480, 3)
    g.close()
    g.close()  # closing twice is fine
    none = parallel_env(n=2)
    none.reset()
    with pytest.warns(UserWarning, match="render_mode"):
        assert none.render() is None


def test_record_episode_gif(tmp_path):
    e = parallel_env(n=3, control_hz=100.0, substeps=2)
    path = tmp_path / "ep.gif"
    ro = record_episode(e, ConstantThrustPolicy(), path, seconds=0.4, seed=0, width=96,
                        height=80, fps=25.0)
    assert len(ro.rewards) == 40 and ro.states.shape == (41, e.task.S.shape[1])
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == 11 and frames.shape[1:3] == (80, 96)  # every 4th of 41 states
    # the same rollout, driven through the task and the Gymnasium env
    t = HoverTask(e.config, 1)
    ro_t = record_episode(t, ConstantThrustPolicy(), tmp_path / "t.gif", seconds=0.4, seed=0,
                          width=32, height=32)
    g = SlungGymEnv(config=e.config)
    ro_g = record_episode(g, ConstantThrustPolicy(), tmp_path / "g.gif", seconds=0.4, seed=0,
                          width=32, height=32)
    np.testing.assert_array_equal(ro.states, ro_t.states)
    np.testing.assert_array_equal(ro.states, ro_g.states)
    with pytest.raises(ValueError, match="gif"):
        record_episode(e, ConstantThrustPolicy(), tmp_path / "ep.avi", seconds=0.1)


def test_record_episode_mp4(tmp_path):
    e = parallel_env(n=2)
    have_ffmpeg = bool(importlib.util.find_spec("imageio_ffmpeg") or importlib.util.find_spec("av"))
    if have_ffmpeg:
        record_episode(e, ConstantThrustPolicy(), tmp_path / "ep.mp4", seconds=0.2, width=64,
                       height=64)
        assert (tmp_path / "ep.mp4").stat().st_size > 0
    else:
        with pytest.raises(RuntimeError, match="imageio-ffmpeg"):
            record_episode(e, ConstantThrustPolicy(), tmp_path / "ep.mp4", seconds=0.2)


def test_plot_episode(tmp_path):
    e = parallel_env(n=2, episode_seconds=0.2)
    ro = plot_episode(e, ConstantThrustPolicy(), tmp_path / "ep.png", seed=0,
                      options={"perturb": False})
    assert (tmp_path / "ep.png").stat().st_size > 1000
    assert ro.reason == "time_limit" and np.all(ro.rewards == 1.0)
    assert math.isclose(ro.times[-1], 0.2)


def test_each_system_draws_its_own_target():
    """A vector env's frames mark each system's own target (``task.target[b]``, which a
    task may draw per system), with the camera of the config; cable states render too."""
    from slung_env.envs.vector import SlungGymVectorEnv
    from slung_env.rendering import TARGET_COLOR

    env = SlungGymVectorEnv(2, render_mode="rgb_array", link_model="cable")
    env.reset(seed=0)
    env.task.target[1] = env.task.target[0] + (0.6, 0.0, 0.0)
    f0, f1 = env.render()
    px = [np.argwhere(color_mask(f, TARGET_COLOR)) for f in (f0, f1)]
    assert px[0].size and px[1].size
    shift = np.linalg.norm(px[1].mean(axis=0) - px[0].mean(axis=0))
    assert shift > 10, shift                # the marker moved with system 1's target
