"""The single-agent Gymnasium environment: one centralised controller for all n quads.

``SlungGymEnv(render_mode=None, config=None, **config_kwargs)``, registered as
``SlungPayload-v0`` (``gymnasium.make("SlungPayload-v0", n=3)``, ``task="<name>"`` for any
registered task). A thin adapter over its task (``slung_env.tasks``) with B = 1, like the
PettingZoo env.
"""

from __future__ import annotations

import gymnasium
import numpy as np

from ..config import EnvConfig
from .spaces import central_action_box, state_box
from .parallel_env import (TaskRendering, TaskRow, _fps, append_task_doc,
                           check_reset_options)

from .registration import ENV_ID, register_envs  # noqa: F401  (re-exported)


class SlungGymEnv(TaskRendering, gymnasium.Env):
    """n quadrotors carry one rigid-body payload on rigid links; one controller commands all.

    Description
        The same task as ``SlungParallelEnv`` (same dynamics, reward, termination, reset),
        with a centralised controller: it sees the global state and sends every quad's
        action at once.

    Action space (``Box(-1, 1, (4 n,), float32)``, or physical)
        The n per-quad actions concatenated, quad i at ``[4 i, 4 i + 4)``:
        ======  ===================================================================
        a[0]    thrust: -1 -> 0 N, 0 -> the quad's hover share, +1 -> thrust_limit
        a[1:4]  body moments, as a fraction of ``config.moment_limits`` (N m)
        ======  ===================================================================
        With ``action_mode="physical"``: ``(f, M1, M2, M3)`` per quad in N and N m, bounds
        ``[0, thrust_limit] x [-moment_limits, moment_limits]`` tiled n times. Out-of-range
        actions are CLIPPED; non-finite actions or a wrong shape raise ``ValueError``.

    Observation space (``Box(-inf, inf, (18 + 22 n,), float32)``)
        ========  ====================================================================
        0:18      payload position error (from the target), velocity, attitude R0 (9),
                  body rate
        18 + 22i  quad i: link direction q_i (3), link rate omega_i (3), attitude R_i (9),
                  body rate Omega_i (3, / 5 rad/s), last action (4, normalized)
        ========  ====================================================================
        (the PettingZoo env's ``state()``).

    Rewards
        ``(exp(-cost) + precision bonus) / (1 + w_precision)`` in (0, 1] (the table in
        ``slung_env.tasks.hover``), 1 exactly only at the hover at the target with the quads
        at the target heading; 0 on the step whose state stops being finite (``non_finite``).

    Starting state
        ``reset(seed)``: the seeded perturbed hover; ``options={"perturb": False}`` the exact
        hover; ``options={"state": SlungState}`` that exact state. Unknown option keys raise
        ``ValueError`` (as in the vector envs). The env's ``np_random`` is the task's
        generator, so ``reset(seed=s)`` starts where the PettingZoo env's ``reset(seed=s)``
        and ``Task.reset(seeds=[s])`` do.

    Episode end
        ``terminated``: payload position error, payload tilt, quad tilt, quad collision, slack
        link, or a non-finite state (the observation is then the last finite one).
        ``truncated``: the time limit ``config.max_steps`` (episode_seconds x control_hz),
        counted by the task; ``SlungPayload-v0`` is registered with
        ``max_episode_steps=None`` so ``gymnasium.make`` adds no second ``TimeLimit``. After
        either, ``step`` raises ``RuntimeError`` until ``reset``.

    Info
        ``reason`` ("" while running, else the termination reason or "time_limit"),
        ``tensions`` (n,) N, ``thrusts`` (n,) N, ``moments`` (n, 3) N m, ``quad_positions``
        (n, 3) m, ``payload_position`` (3,) m: fresh copies every step.

    Arguments
        ``render_mode`` (None, "rgb_array", "human"), ``task`` (a registered task name,
        default "hover"), ``config`` (an ``EnvConfig`` or dict), and any ``EnvConfig`` field
        by keyword (``gymnasium.make(ENV_ID, n=4)``).

    Conventions
        SI units; the inertial frame has e3 pointing DOWN (gravity +g e3, altitude -z).

    The exact tables are the task's (``slung_env.tasks.hover`` for the default), quoted below.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": _fps(EnvConfig())}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | dict | None = None,
                 task: str | None = None, **config_kwargs):
        cfg = self._init_task(render_mode, config, config_kwargs, task)
        n = self.n = cfg.n
        self.action_space = central_action_box(self.task)
        self.observation_space = state_box(self.task)
        self._k = self.task.action_map.action_dim
        self._shape = (self._k * n,)
        self._row = TaskRow(self.task)
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        opts = check_reset_options(options, strict=True)
        super().reset(seed=seed)
        self.task.rngs[0] = self.np_random  # one generator: Gymnasium's
        self.task.reset(state=opts.get("state"), perturb=bool(opts.get("perturb", True)))
        self._done = False
        if self.render_mode == "human":
            self.render()
        return self._row.state.copy(), self._row.info("")

    def step(self, action):
        if self._done:
            raise RuntimeError("step() after the episode ended (or before reset()); call reset()")
        a = action if type(action) is np.ndarray else np.asarray(action)
        if a.shape != self._shape or a.dtype.kind not in "fiub":
            raise ValueError(f"action must be {self._shape[0]} real numbers, shape "
                             f"{self._shape}; got shape {a.shape}, dtype {a.dtype}")
        terminated, truncated = self.task.step(a.reshape(1, self.n, self._k))
        term, trunc = bool(terminated[0]), bool(truncated[0])
        row = self._row
        if term or trunc:
            self._done = True
            info = row.info(self.task.reason(0, trunc))
        else:
            info = row.info("")
        if self.render_mode == "human":
            self.render()
        return row.state.copy(), row.reward.item(), term, trunc, info

append_task_doc(SlungGymEnv)


register_envs()
