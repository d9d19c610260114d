"""Rendering of the slung-payload system, and episode recording.

``render_frame`` draws one state as an (H, W, 3) uint8 RGB image with a small pure-numpy
rasteriser (anti-aliased convex polygons, painter's algorithm): no GUI, no matplotlib; a 480 x 480
frame takes ~25-40 ms on a shared 2-core machine. What is drawn:

* the payload box (its three camera-facing faces, shaded by a fixed light),
* the links, from each quad to its attachment point ``x0 + R0 rho_i``,
* each quad as a cross of two arms and four rotor discs in its rotor plane (the body
  e1-e2 plane), the discs' tips at the rotor-tip radius ``config.quad_radius``; quad i has
  colour ``QUAD_COLORS[i % len(QUAD_COLORS)]``,
* shadows (straight down) on a ground grid below the target, and the target as a cross
  (an overlay, drawn last).

Camera: fixed, orthographic, oblique (``azimuth``/``elevation`` in degrees), centred on
the target and scaled to the hover configuration with room to move. The inertial frame has
e3 DOWN, so the camera's screen "up" is ``-e3``: altitude is up on screen.

``record_episode`` writes a GIF (or MP4 where an ffmpeg backend exists) of one rollout and
``plot_episode`` its time-series figure (``slung_env.plotting.plot_timeseries``); both run
the rollout through the env's own API (``rollout``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .physics.dynamics import SlungState, quad_positions
from .params import SystemParams

#: Colours (RGB, 0-255).
BACKGROUND = (246, 247, 249)
GRID_COLOR = (212, 216, 222)
PAYLOAD_COLOR = (70, 110, 190)
LINK_COLOR = (70, 70, 70)
ARM_COLOR = (40, 40, 40)
TARGET_COLOR = (0, 150, 60)
SHADOW_COLOR = (150, 155, 160)
QUAD_COLORS = ((230, 120, 30), (200, 40, 40), (140, 60, 170), (150, 90, 30), (210, 170, 20),
               (30, 150, 150))

_E3 = np.array([0.0, 0.0, 1.0])


# ----------------------------------------------------------------------------- raster
class _Canvas:
    """A uint8 RGB image with anti-aliased convex-polygon fills (coverage from the signed
    distance to the nearest edge, which is exact for edges and ~1 px wide)."""

    def __init__(self, img: np.ndarray):
        self.img = img
        self.h, self.w = img.shape[:2]

    def polygon(self, pts: np.ndarray, color, alpha: float = 1.0) -> None:
        pts = np.asarray(pts, dtype=np.float64)
        if pts.shape[0] < 3 or not np.all(np.isfinite(pts)):
            return
        nxt = np.concatenate([pts[1:], pts[:1]])
        x, y, xn, yn = pts[:, 0], pts[:, 1], nxt[:, 0], nxt[:, 1]
        area = 0.5 * float(np.dot(x, yn) - np.dot(xn, y))
        if abs(area) < 1e-9:
            return
        x0 = max(int(math.floor(x.min())) - 1, 0)
        x1 = min(int(math.ceil(x.max())) + 2, self.w)
        y0 = max(int(math.floor(y.min())) - 1, 0)
        y1 = min(int(math.ceil(y.max())) + 2, self.h)
        if x0 >= x1 or y0 >= y1:
            return
        ex, ey = xn - x, yn - y
        L = np.hypot(ex, ey)
        keep = L > 1e-12
        s = (1.0 if area > 0 else -1.0) / L[keep]
        ex, ey, ax, ay = ex[keep] * s, ey[keep] * s, x[keep], y[keep]
        # signed distance of pixel centres to every edge (> 0 inside): (E, h, w)
        xs = np.arange(x0, x1, dtype=np.float32) + 0.5
        ys = np.arange(y0, y1, dtype=np.float32) + 0.5
        cx = (ey * ax - ex * ay).astype(np.float32)[:, None, None]
        d = (ex.astype(np.float32)[:, None, None] * ys[None, :, None]
             - ey.astype(np.float32)[:, None, None] * xs[None, None, :] + cx)
        a = np.clip(d.min(axis=0) + 0.5, 0.0, 1.0)
        if alpha != 1.0:
            a *= alpha
        region = self.img[y0:y1, x0:x1]
        rf = region.astype(np.float32)
        rf += a[..., None] * (np.asarray(color, dtype=np.float32) - rf)
        np.add(rf, 0.5, out=rf)  # round on the cast back
        region[...] = rf

    def line(self, p, q, width: float, color, alpha: float = 1.0) -> None:
        p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
        d = q - p
        L = math.hypot(d[0], d[1])
        u = d / L if L > 1e-9 else np.array([1.0, 0.0])
        h = 0.5 * max(width, 0.5)
        nrm = np.array([-u[1], u[0]]) * h
        p, q = p - u * h, q + u * h  # square caps
        self.polygon(np.array([p + nrm, q + nrm, q - nrm, p - nrm]), color, alpha)


def _hull(pts: np.ndarray) -> np.ndarray:
    """Convex hull (monotone chain) of 2-D points."""
    P = sorted(map(tuple, pts))
    if len(P) < 3:
        return np.array(P)

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(P), half(reversed(P))
    return np.array(lower[:-1] + upper[:-1])


# ----------------------------------------------------------------------------- scene
def _box_dims(params: SystemParams) -> np.ndarray:
    """Box sides (m) with the payload's mass and inertia (a solid box), else the extent of
    the attachment points."""
    J = np.diag(params.J0)
    sq = 6.0 / params.m0 * np.array([J[1] + J[2] - J[0], J[0] + J[2] - J[1], J[0] + J[1] - J[2]])
    if np.all(sq > 0) and np.allclose(params.J0, np.diag(J)):
        return np.sqrt(sq)
    ext = 2.0 * np.max(np.abs(params.rho), axis=0)
    return np.maximum(ext, 0.05)


class Renderer:
    """A fixed camera and the scene geometry of one system; ``render(state)`` draws a frame.

    ``source`` is an ``EnvConfig`` (its system, target, rotor-tip radius and box dims) or a
    ``SystemParams`` (target default: the origin, box sides from the payload inertia).
    """

    def __init__(self, source, width: int = 480, height: int = 480, target=None,
                 azimuth: float = 35.0, elevation: float = 22.0):
        from .config import EnvConfig

        if isinstance(source, EnvConfig):
            self.params = source.system_params
            self.dims = (np.array(source.dims) if source.params is None
                         else _box_dims(self.params))
            self.quad_radius = float(source.quad_radius)
            default_target = source.target
            self._link_tilt = source.system.link_tilt
        elif isinstance(source, SystemParams):
            self._link_tilt = 0.0
            self.params = source
            self.dims = _box_dims(source)
            self.quad_radius = 0.125
            default_target = None
        else:
            raise ValueError(f"render_frame needs an EnvConfig or a SystemParams, got "
                             f"{type(source).__name__}")
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 16 <= v <= 8192:
                raise ValueError(f"{name} must be an integer in [16, 8192] (pixels), got {v!r}")
        self.width, self.height = int(width), int(height)
        tgt = default_target if target is None else target
        self.target = None if tgt is None else np.asarray(tgt, dtype=np.float64).reshape(3)
        centre = np.zeros(3) if self.target is None else self.target
        # camera: looks along d (slightly downwards), screen up u (~ -e3), right r = d x u
        az, el = math.radians(azimuth), math.radians(elevation)
        h = np.array([math.cos(az), math.sin(az), 0.0])
        self.d = math.cos(el) * h + math.sin(el) * _E3
        u = -_E3 + math.sin(el) * self.d
        self.u = u / np.linalg.norm(u)
        self.r = np.cross(self.d, self.u)
        self.light = -0.5 * _E3 - 0.6 * self.d + 0.45 * self.r
        self.light /= np.linalg.norm(self.light)
        # geometry in body frames
        a, b, c = 0.5 * self.dims
        self.corners = np.array([[sx * a, sy * b, sz * c] for sx in (-1, 1) for sy in (-1, 1)
                                 for sz in (-1, 1)])
        # faces: (corner indices in a cycle, outward normal in the payload frame)
        idx = lambda sx, sy, sz: ((sx > 0) * 4 + (sy > 0) * 2 + (sz > 0))  # noqa: E731
        self.faces = []
        for axis in range(3):
            for s in (-1, 1):
                cyc = []
                for t1, t2 in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                    v = [0, 0, 0]
                    v[axis] = s
                    v[(axis + 1) % 3], v[(axis + 2) % 3] = t1, t2
                    cyc.append(idx(*v))
                nrm = np.zeros(3)
                nrm[axis] = s
                self.faces.append((np.array(cyc), nrm))
        rq = self.quad_radius
        self.rotor_r = 0.4 * rq
        arm = 0.6 * rq / math.sqrt(2.0)
        self.rotors = np.array([[arm, arm, 0.0], [-arm, arm, 0.0], [-arm, -arm, 0.0],
                                [arm, -arm, 0.0]])
        th = np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
        self.circle = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=1)
        # ground below the payload bottom; scale to fit the hover scene
        from .physics.dynamics import hover_state

        hov = hover_state(self.params, centre, link_tilt=self._link_tilt)
        X = quad_positions(self.params, hov)
        span = float(np.max(self.params.l)) + float(np.max(np.linalg.norm(self.params.rho, axis=1)))
        self.ground_z = centre[2] + 0.5 * self.dims[2] + 0.3 * span
        pts = [centre + self.corners, (X[:, None, :] + rq * self.circle[None]).reshape(-1, 3)]
        gpts = np.concatenate(pts)
        ground = np.column_stack([gpts[:, :2], np.full(len(gpts), self.ground_z)])
        gpts = np.concatenate([gpts, ground])
        sx, sy = gpts @ self.r, gpts @ self.u
        w_m = max(float(np.ptp(sx)), 1e-3) * 1.45
        h_m = max(float(np.ptp(sy)), 1e-3) * 1.45
        self.scale = min(self.width / w_m, self.height / h_m)
        self.cx, self.cy = 0.5 * (sx.max() + sx.min()), 0.5 * (sy.max() + sy.min())
        self.lw = max(1.0, self.scale * 0.012)
        self._background = self._draw_background(centre, span)

    # ------------------------------------------------------------------ camera
    def project(self, pts) -> np.ndarray:
        """Pixel coordinates (col, row) of inertial points (..., 3); row 0 is the top."""
        p = np.asarray(pts, dtype=np.float64)
        col = 0.5 * self.width + self.scale * (p @ self.r - self.cx)
        row = 0.5 * self.height - self.scale * (p @ self.u - self.cy)
        return np.stack([col, row], axis=-1)

    def depth(self, pts) -> np.ndarray:
        return np.asarray(pts, dtype=np.float64) @ self.d

    def _draw_background(self, centre, span) -> np.ndarray:
        img = np.empty((self.height, self.width, 3), dtype=np.uint8)
        img[:] = BACKGROUND
        cv = _Canvas(img)
        step = 0.5
        half = step * math.ceil(2.5 * span / step)
        for k in np.arange(-half, half + 1e-9, step):
            for p, q in (((k, -half), (k, half)), ((-half, k), (half, k))):
                a = np.array([centre[0] + p[0], centre[1] + p[1], self.ground_z])
                b = np.array([centre[0] + q[0], centre[1] + q[1], self.ground_z])
                cv.line(self.project(a), self.project(b), 1.0, GRID_COLOR)
        return img

    # ------------------------------------------------------------------ frame
    def render(self, state, target=None) -> np.ndarray:
        """The frame (H, W, 3) uint8 of one unbatched ``SlungState`` (or packed array)."""
        st = state if isinstance(state, SlungState) else SlungState.from_array(
            np.asarray(state), self.params.link_model)
        if st.batched or st.n != self.params.n:
            raise ValueError(f"state must be an unbatched SlungState with n={self.params.n}")
        tgt = self.target if target is None else np.asarray(target, dtype=np.float64).reshape(3)
        img = self._background.copy()
        cv = _Canvas(img)
        P = self.params
        x0, R0 = st.x0, st.R0
        finite = bool(np.all(np.isfinite(st.data)))
        X = quad_positions(P, st) if finite else np.full((P.n, 3), np.nan)
        box = x0 + self.corners @ R0.T
        attach = x0 + P.rho @ R0.T
        # shadows on the ground
        if finite:
            g = np.column_stack([box[:, :2], np.full(8, self.ground_z)])
            cv.polygon(_hull(self.project(g)), SHADOW_COLOR, 0.35)
            for i in range(P.n):
                c = np.array([X[i, 0], X[i, 1], self.ground_z]) + self.quad_radius * self.circle
                cv.polygon(self.project(c), SHADOW_COLOR, 0.3)
        prims = []  # (depth, kind, data)
        for cyc, nrm in self.faces:
            nw = R0 @ nrm
            if nw @ self.d < 0:  # faces the camera
                shade = 0.55 + 0.45 * max(0.0, float(nw @ self.light))
                col = tuple(min(255.0, ch * shade + 25.0 * (1 - shade)) for ch in PAYLOAD_COLOR)
                prims.append((float(self.depth(box[cyc]).mean()), "poly", (box[cyc], col, 1.0)))
        for i in range(P.n):
            mid = 0.5 * (X[i] + attach[i])
            prims.append((float(self.depth(mid)), "line", (X[i], attach[i], self.lw, LINK_COLOR)))
            Ri = st.R[i]
            rot = X[i] + self.rotors @ Ri.T
            color = QUAD_COLORS[i % len(QUAD_COLORS)]
            for a, b in ((0, 2), (1, 3)):
                prims.append((float(self.depth(X[i])) + 1e-6, "line",
                              (rot[a], rot[b], 1.4 * self.lw, ARM_COLOR)))
            for k in range(4):
                disc = rot[k] + self.rotor_r * (self.circle @ Ri.T)
                prims.append((float(self.depth(rot[k])), "poly", (disc, color, 1.0)))
        prims.sort(key=lambda p: -p[0] if math.isfinite(p[0]) else 0.0)
        for _, kind, data in prims:
            if kind == "poly":
                pts, col, alpha = data
                cv.polygon(self.project(pts), col, alpha)
            else:
                p, q, w, col = data
                cv.line(self.project(p), self.project(q), w, col)
        if tgt is not None:
            s = 0.12
            for k in range(3):
                e = np.zeros(3)
                e[k] = s
                cv.line(self.project(tgt - e), self.project(tgt + e), self.lw, TARGET_COLOR)
        return img


_CACHE: list = [None]


def render_frame(config_or_params, state, width: int = 480, height: int = 480,
                 target=None, marker=None) -> np.ndarray:
    """One frame (height, width, 3) uint8 of ``state`` (an unbatched ``SlungState`` or its
    packed array). ``config_or_params``: an ``EnvConfig`` or a ``SystemParams``. ``target``
    (m, inertial) overrides the config's target (the marker and the camera centre);
    ``marker`` (m, inertial) draws the target cross there without moving the camera (a
    system's own target, e.g. a task that draws or moves it). The last camera is cached and
    reused for the same arguments."""
    key = (config_or_params, int(width), int(height),
           None if target is None else tuple(np.asarray(target, dtype=float).ravel()))
    hit = _CACHE[0]
    if hit is None or hit[0][0] is not key[0] or hit[0][1:] != key[1:]:
        hit = (key, Renderer(config_or_params, width, height, target))
        _CACHE[0] = hit
    return hit[1].render(state, target=marker)


# ----------------------------------------------------------------------------- human window
class HumanViewer:
    """A matplotlib window showing frames (``render_mode="human"``)."""

    def __init__(self, title: str = "slung payload"):
        import matplotlib.pyplot as plt

        self._plt = plt
        self.fig, self.ax = plt.subplots(figsize=(6, 6))
        if self.fig.canvas.manager is not None:
            self.fig.canvas.manager.set_window_title(title)
        self.ax.set_axis_off()
        self.fig.subplots_adjust(0, 0, 1, 1)
        self.im = None

    def show(self, frame: np.ndarray, fps: float) -> None:
        if self.im is None:
            self.im = self.ax.imshow(frame)
            self._plt.show(block=False)
        else:
            self.im.set_data(frame)
        self.fig.canvas.draw_idle()
        self._plt.pause(1.0 / max(float(fps), 1.0))

    def close(self) -> None:
        self._plt.close(self.fig)


# ----------------------------------------------------------------------------- episodes
@dataclass
class Rollout:
    """One recorded episode: ``times`` (T+1,) s, packed ``states`` (T+1, D), ``rewards``
    (T,), the final ``reason`` ("" if cut short by ``seconds``), and the ``config``."""

    times: np.ndarray
    states: np.ndarray
    rewards: np.ndarray
    reason: str
    config: object


def _task_of(env):
    from .tasks.base import Task

    if isinstance(env, Task):
        return env
    task = getattr(getattr(env, "unwrapped", env), "task", None)
    if not isinstance(task, Task):
        raise ValueError("expected a SlungParallelEnv, a SlungGymEnv (wrapped or not) or a "
                         f"Task, got {type(env).__name__}")
    return task


def rollout(env, policy, seconds: float | None = None, seed: int | None = None,
            options: dict | None = None) -> Rollout:
    """Run ``policy`` (an ``agents.Policy``) for one episode through ``env``'s own API.

    ``env``: a ``SlungParallelEnv``, a ``SlungGymEnv`` (possibly wrapped) or a ``Task``
    (system 0 is recorded). The episode starts with ``reset(seed=seed, options=options)``
    and stops when it ends or after ``seconds`` (default: the time limit).
    """
    import gymnasium

    from .tasks.base import Task

    task = _task_of(env)
    cfg = task.config
    limit = cfg.max_steps if seconds is None else int(round(float(seconds) * cfg.control_hz))
    if limit < 1:
        raise ValueError(f"seconds must give at least one control step, got {seconds!r}")
    opts = dict(options or {})
    if isinstance(env, Task):
        env.reset(seeds=None if seed is None else [seed], state=opts.get("state"),
                  perturb=bool(opts.get("perturb", True)))
        policy.reset(env)

        def step():
            term, trunc = env.step(policy.act_task(env))
            return bool(term[0]), bool(trunc[0]), float(env.reward[0])
    elif isinstance(env, gymnasium.Env):
        env.reset(seed=seed, options=opts)
        policy.reset(task)

        def step():
            _, r, term, trunc, _ = env.step(policy.act_gym(env))
            return bool(term), bool(trunc), float(r)
    else:
        env.reset(seed=seed, options=opts)
        policy.reset(task)
        first = env.possible_agents[0]

        def step():
            _, r, term, trunc, _ = env.step(policy.act_parallel(env))
            return bool(term[first]), bool(trunc[first]), float(r[first])
    states = [task.S[0].copy()]
    rewards = []
    reason = ""
    for _ in range(limit):
        term, trunc, r = step()
        states.append(task.S[0].copy())
        rewards.append(r)
        if term or trunc:
            reason = task.reason(0, truncated=trunc)
            break
    T = len(rewards)
    return Rollout(np.arange(T + 1) * cfg.control_dt, np.array(states), np.array(rewards),
                   reason, cfg)


def record_episode(env, policy, path, seconds: float | None = None, seed: int | None = None,
                   options: dict | None = None, width: int = 480, height: int = 480,
                   fps: float = 25.0) -> Rollout:
    """Roll ``policy`` out on ``env`` (see ``rollout``) and write the frames to ``path``:
    GIF (``.gif``, imageio + pillow) or MP4 (``.mp4``, needs imageio's ffmpeg or pyav
    backend). Frames are every k-th control step, k = round(control_hz / fps) (>= 1), shown
    in real time. Returns the ``Rollout``."""
    import importlib.util

    import imageio.v3 as iio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"record_episode writes .gif or .mp4, got {path.name!r}")
    if suffix == ".mp4" and not (importlib.util.find_spec("imageio_ffmpeg")
                                 or importlib.util.find_spec("av")):
        raise RuntimeError("writing .mp4 needs the imageio-ffmpeg or av package; write a .gif "
                           "instead")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
    ro = rollout(env, policy, seconds, seed, options)
    cfg = ro.config
    skip = max(1, int(round(cfg.control_hz / fps)))
    renderer = Renderer(cfg, width, height)
    frames = np.stack([renderer.render(s) for s in ro.states[::skip]])
    real_fps = cfg.control_hz / skip
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        iio.imwrite(path, frames, extension=".gif", duration=1000.0 / real_fps, loop=0)
    else:
        iio.imwrite(path, frames, extension=".mp4", fps=real_fps)
    return ro


def plot_episode(env, policy, path, seconds: float | None = None, seed: int | None = None,
                 options: dict | None = None, title: str | None = None) -> Rollout:
    """Roll ``policy`` out on ``env`` (see ``rollout``) and save its time-series figure with
    ``slung_env.plotting.plot_timeseries``. Returns the ``Rollout``."""
    from .plotting import plot_timeseries

    ro = rollout(env, policy, seconds, seed, options)
    if title is None:
        name = getattr(policy, "name", type(policy).__name__)
        title = (f"{name}, n={ro.config.n}: {len(ro.rewards)} steps, return "
                 f"{ro.rewards.sum():.2f}" + (f", ended: {ro.reason}" if ro.reason else ""))
    plot_timeseries(ro.config.system_params, ro.times, ro.states, path, title=title)
    return ro
