"""The PettingZoo environment: one agent per quadrotor, all acting at once.

``parallel_env(**config)`` (also ``slung_env.parallel_env(**config)``: the module is
callable) gives the ``ParallelEnv`` (``SlungParallelEnv``), ``env(**config)``
the AEC version (``parallel_to_aec`` + ``OrderEnforcingWrapper``), ``raw_env(**config)`` the
AEC version without wrappers. The keyword arguments are ``render_mode``, ``task`` (a
registered task name, default "hover") and ``config`` (an ``EnvConfig`` or a dict) plus any
``EnvConfig`` field.

The env is a thin adapter over its task (``slung_env.tasks``) with B = 1: the dynamics,
observations, reward and termination all live there.
"""

from __future__ import annotations

import operator
import sys
import types
import warnings

import numpy as np
from gymnasium import logger, spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .. import fields as F
from ..config import EnvConfig
from .spaces import action_box, observation_box, state_box
from ..tasks import make_task, task_class
from ..tasks.base import Task

#: The keys ``reset(options=...)`` understands.
RESET_OPTIONS = ("state", "perturb")


def _fps(config: EnvConfig):
    hz = config.control_hz
    return int(hz) if float(hz).is_integer() else float(hz)


def check_reset_options(options, strict: bool) -> dict:
    """``reset(options=...)`` as a dict: ``{"state": SlungState}`` and/or
    ``{"perturb": bool}``. Unknown keys raise ``ValueError`` if ``strict``, else are ignored
    with a ``UserWarning`` (PettingZoo's API tests reset with a made-up key)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict or None, got {type(options).__name__}")
    unknown = sorted(set(options) - set(RESET_OPTIONS), key=str)
    if unknown:
        msg = f"unknown reset option(s) {unknown}; known: {list(RESET_OPTIONS)}"
        if strict:
            raise ValueError(msg)
        warnings.warn(msg + " (ignored)", UserWarning, stacklevel=3)
    perturb = options.get("perturb", True)
    if not isinstance(perturb, (bool, np.bool_)):
        raise ValueError(f"options['perturb'] must be a bool, got {perturb!r}")
    return options


class TaskRow:
    """Views of system 0's rows of a task's buffers (which the task updates in place), and
    the info dict built from them: the adapters' cheap read path."""

    __slots__ = ("task", "obs", "state", "tensions", "inputs", "quad_pos", "x0", "reward",
                 "code", "target", "terms", "pos_err", "term_names", "episode_hook",
                 "terminated", "truncated")

    def __init__(self, task: Task):
        self.task = task
        self.obs = task.obs[0]
        self.state = task.global_state[0]
        self.tensions = task.tensions[0]
        self.inputs = task.inputs[0]
        self.quad_pos = task.quad_pos[0]
        self.x0 = task.S[0, F.PAYLOAD_FIELDS["x0"][0]:F.PAYLOAD_FIELDS["x0"][0] + 3]
        self.pos_err = self.state[F.global_state_structure(task.n)["position_error"]]
        self.reward = task.reward
        self.code = task.code
        self.target = task.target[0]
        self.terms = task.reward_terms[0]
        self.term_names = task.REWARD_TERMS
        self.terminated, self.truncated = task.terminated, task.truncated
        # the task's own info keys for system 0 (e.g. engine_out's LP verdict), or None
        self.episode_hook = getattr(task, "episode_info", None)

    def __reduce__(self):  # rebuild the views on unpickling (pickled views would detach)
        return (TaskRow, (self.task,))

    def ends(self) -> tuple[bool, bool]:
        """``(terminated, truncated)`` of system 0's last step (``Task.advance``)."""
        return self.terminated.item(0), self.truncated.item(0)

    def info(self, reason: str) -> dict:
        """The team's info: fresh copies (the thrusts and moments are views of one copy)."""
        U = self.inputs.copy()
        if reason == "non_finite":  # the state blew up: the last finite payload position
            x0 = self.pos_err.astype(np.float64) + self.target
        else:
            x0 = self.x0.copy()
        info = {"reason": reason, "tensions": self.tensions.copy(), "thrusts": U[:, 0],
                "moments": U[:, 1:], "quad_positions": self.quad_pos.copy(),
                "payload_position": x0,
                "reward_terms": dict(zip(self.term_names, self.terms.tolist()))}
        if self.episode_hook is not None:
            info.update(self.episode_hook(0))
        return info


class TaskRendering:
    """What both single-system envs share: building ``self.task`` (B = 1) from a config
    with a checked render mode, and ``render()`` / ``close()``: a frame (rgb_array), a window
    (human) or None."""

    _renderer = None
    _viewer = None

    def _init_task(self, render_mode, config, config_kwargs, task=None) -> EnvConfig:
        if task is not None:
            config_kwargs = {**config_kwargs, "task": task}
        self.config = cfg = EnvConfig.make(config, **config_kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": _fps(cfg)}
        self.task = make_task(cfg, 1)
        if cfg.task != "hover":
            self.__doc__ = task_doc(type(self), cfg.task)
        return cfg

    def render(self):
        mode = self.render_mode
        if mode is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or "
                        "'human' when making the env")
            return None
        if self._renderer is None:
            from ..rendering import Renderer

            self._renderer = Renderer(self.task.config)
        frame = self._renderer.render(self.task.state(0), target=self.task.target[0])
        if mode == "rgb_array":
            return frame
        if self._viewer is None:
            from ..rendering import HumanViewer

            self._viewer = HumanViewer(self.metadata.get("name", "slung"))
        self._viewer.show(frame, self.metadata["render_fps"])
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        self._renderer = None


def task_doc(cls, task: str = "hover") -> str | None:
    """An env class's docstring followed by its task's spec (the task module's docstring:
    the action, observation, reward and termination tables)."""
    base = cls.__dict__.get("_class_doc", cls.__doc__)
    spec = sys.modules[task_class(task).__module__].__doc__
    if not base or not spec:  # (None under python -OO)
        return base
    return base + "\n" + "\n".join("    " + ln if ln else "" for ln in spec.splitlines())


def append_task_doc(cls) -> None:
    """Append the hover task's spec to an env class's docstring (``help(parallel_env)``);
    an instance of another task carries that task's spec in its ``__doc__``."""
    cls._class_doc = cls.__doc__
    cls.__doc__ = task_doc(cls, "hover")


class SlungParallelEnv(TaskRendering, ParallelEnv):
    """n quadrotors carry one rigid-body payload on rigid links and must hold it at the target.

    Description
        The model of Lee, Sreenath & Kumar (2013, corrected): a payload box hangs from n
        quadrotors on rigid massless links. Each quad is one agent that commands its own
        total thrust and body moments. The team shares one reward for holding the payload
        level, still, at ``config.target``. Agents are ``quad_0 .. quad_{n-1}``; the index
        is the quad's attachment point ``rho_i`` (its role, also in its observation).

    Action space (per agent; ``Box(-1, 1, (4,), float32)``, or physical)
        ======  ===================================================================
        a[0]    thrust: -1 -> 0 N, 0 -> the quad's hover share, +1 -> thrust_limit
        a[1:4]  body moments, as a fraction of ``config.moment_limits`` (N m)
        ======  ===================================================================
        With ``action_mode="physical"`` the action is ``(f, M1, M2, M3)`` in N and N m in
        ``Box([0, -m], [thrust_limit, m])``, m = ``moment_limits``. Out-of-range actions are
        CLIPPED to the box (silently, as Gymnasium does); non-finite ones, a wrong shape,
        a missing or an unknown agent raise ``ValueError``.

    Observation space (per agent; ``Box(-inf, inf, (43 + 6 (n - 1),), float32)``)
        ========  ====================================================================
        0:18      payload position error, velocity, attitude R0 (9), body rate
        18:36     own link direction and rate, attitude and body rate (payload frame)
        36:43     own attachment point rho_i (role) and own last action
        43:       relative position and velocity of every other quad (payload frame)
        ========  ====================================================================
        ``state()`` is the global state ``Box(-inf, inf, (18 + 22 n,), float32)``.

    Rewards
        One team reward ``(exp(-cost) + precision bonus) / (1 + w_precision)`` in (0, 1],
        the same for every agent, 1 exactly only at the hover at the target (zero errors,
        rates and moments, hover thrusts, quads at the target heading); 0 on the step whose
        state stops being finite (``non_finite``). The named terms (costs and the bonus)
        are in ``info["reward_terms"]``; the table is in ``slung_env.tasks.hover``.

    Starting state
        ``reset(seed)``: the hover configuration at the target with seeded uniform
        perturbations (``EnvConfig`` "reset perturbations"); ``options={"perturb": False}``:
        the exact hover; ``options={"state": SlungState}``: that exact state (not checked
        against the termination bounds). A seeded reset equals
        ``HoverTask.reset(seeds=[seed])`` (and the Gymnasium env's); an unseeded one continues
        the stream. Unknown option keys are ignored with a ``UserWarning`` (PettingZoo's API
        tests pass a made-up key); a bad ``perturb`` or ``state`` raises ``ValueError``.

    Episode end
        All agents end together. ``terminations`` are True when the payload strays further
        than ``max_position_error``, tilts too much, a quad tilts too much, two quads collide,
        a link goes slack, or the state stops being finite (``non_finite``: the observation is
        then the last finite one). ``truncations`` are True at the time limit
        (``config.max_steps`` = episode_seconds x control_hz steps). After either, ``agents``
        is empty; ``step`` then raises ``RuntimeError`` until ``reset``.

    Infos (per agent, each a dict of fresh copies; the arrays are shared between agents)
        ``reason`` ("" while running, else the termination reason or "time_limit"),
        ``tensions`` (n,) N, ``thrusts`` (n,) applied thrusts f N, ``moments`` (n, 3) N m,
        ``quad_positions`` (n, 3) m, ``payload_position`` (3,) m (inertial), ``reward_terms``
        ({name: float}, the reward's named cost terms), and the agent's own ``tension`` and
        ``thrust`` (floats).

    Arguments
        ``SlungParallelEnv(render_mode=None, config=None, task=None, **config_kwargs)``:
        ``task`` a registered task name (``slung_env.task_names()``, default "hover"),
        ``config`` an ``EnvConfig`` or dict, overridden by any ``EnvConfig`` field given by
        keyword.
        ``render_mode``: None, "rgb_array" (``render()`` returns an (H, W, 3) uint8 frame)
        or "human" (a matplotlib window).

    Conventions
        SI units. The inertial frame has e3 pointing DOWN (gravity is +g e3, altitude is
        -z); thrust acts along -R_i e3. Positions in observations are relative to the target;
        per-quad quantities are in the payload body frame. Rendering flips e3 so that up is
        up on screen.

    The exact tables (every index, scale and weight) are the task's (``slung_env.tasks.hover``
    for the default), quoted below.
    """

    metadata = {"name": "slung_payload_v0", "render_modes": ["human", "rgb_array"],
                "render_fps": _fps(EnvConfig()), "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | dict | None = None,
                 task: str | None = None, **config_kwargs):
        cfg = self._init_task(render_mode, config, config_kwargs, task)
        n = cfg.n
        self.possible_agents = [f"quad_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._names = names = tuple(self.possible_agents)
        self._pairs = tuple(enumerate(self.possible_agents))
        self._running = dict.fromkeys(names, False)  # terminations / truncations mid-episode
        self.observation_spaces = {a: observation_box(self.task) for a in self.possible_agents}
        self.action_spaces = {a: action_box(self.task) for a in self.possible_agents}
        self.state_space = state_box(self.task)
        self._k = self.task.action_map.action_dim
        self._A = np.zeros((1, n, self._k))
        # every agent's action in one C call: a tuple of them, stacked (n, k) (of one agent
        # its action itself, (k,)), one agent per row of ``_A[0]``
        self._gather = operator.itemgetter(*names)
        self._shape = (n, self._k) if n > 1 else (self._k,)
        self._row = TaskRow(self.task)

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        opts = check_reset_options(options, strict=False)
        self.task.reset(seeds=None if seed is None else [seed], state=opts.get("state"),
                        perturb=bool(opts.get("perturb", True)))
        self.agents = list(self.possible_agents)
        obs = dict(zip(self._names, self._row.obs.copy()))
        if self.render_mode == "human":
            self.render()
        return obs, self._infos("")

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() with no live agents: the episode is over (or reset() "
                               "was never called); call reset()")
        self._read_actions(actions)
        self.task.advance(self._A)
        row = self._row
        term, trunc = row.ends()
        agents = self._names  # all agents live and end together
        obs = dict(zip(agents, row.obs.copy()))
        rewards = dict.fromkeys(agents, row.reward.item())
        if term or trunc:
            terminations = dict.fromkeys(agents, term)
            truncations = dict.fromkeys(agents, trunc)
            infos = self._infos(self.task.reason(0, trunc))
            self.agents = []
        else:
            terminations = self._running.copy()
            truncations = self._running.copy()
            infos = self._infos("")
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _read_actions(self, actions) -> None:
        """Copy the actions dict into the (1, n, k) buffer, checking keys and shapes (the
        task checks finiteness and clips): one stacked copy when every agent's action is
        k real numbers, else the per-agent checks, which name the first bad agent."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict {{agent: action}}, got "
                             f"{type(actions).__name__}")
        if len(actions) == len(self._names):
            try:
                X = np.array(self._gather(actions))
            except Exception:  # a missing agent or a ragged action: checked one by one below
                X = None
            if X is not None and X.shape == self._shape and X.dtype.kind in "fiub":
                self._A[0] = X
                return
        self._check_actions(actions)

    def _check_actions(self, actions: dict) -> None:
        """The per-agent copy of ``_read_actions``, raising on the first bad key or action."""
        A = self._A[0]
        for i, agent in self._pairs:
            try:
                a = actions[agent]
            except KeyError:
                missing = [g for g in self.agents if g not in actions]
                raise ValueError(f"actions is missing agent(s) {missing}") from None
            if type(a) is not np.ndarray:
                a = np.asarray(a)
            if a.shape != (self._k,) or a.dtype.kind not in "fiub":
                raise ValueError(f"action of {agent} must be {self._k} real numbers, shape "
                                 f"({self._k},); got shape {a.shape}, dtype {a.dtype}")
            A[i] = a
        if len(actions) != len(self._pairs):
            extra = sorted((k for k in actions if k not in self.observation_spaces), key=str)
            raise ValueError(f"actions has unknown agent(s) {extra}; agents are "
                             f"{self.possible_agents}")

    def _infos(self, reason: str) -> dict:
        """One info dict per agent: the team's (its arrays shared) plus the agent's own
        ``tension`` and ``thrust``."""
        row = self._row
        common = row.info(reason)
        infos = {}
        for agent, tension, thrust in zip(self._names, row.tensions.tolist(),
                                          common["thrusts"].tolist()):
            info = infos[agent] = common.copy()
            info["tension"] = tension
            info["thrust"] = thrust
        return infos

    def state(self) -> np.ndarray:
        """The global state (``state_space``), a copy."""
        return self._row.state.copy()

append_task_doc(SlungParallelEnv)


def parallel_env(render_mode: str | None = None, config: EnvConfig | dict | None = None,
                 task: str | None = None, **config_kwargs) -> SlungParallelEnv:
    """The PettingZoo ``ParallelEnv`` (see ``SlungParallelEnv``) of ``task`` (default "hover")."""
    return SlungParallelEnv(render_mode=render_mode, config=config, task=task, **config_kwargs)


def raw_env(render_mode: str | None = None, config: EnvConfig | dict | None = None,
            task: str | None = None, **config_kwargs):
    """The AEC env without wrappers: ``parallel_to_aec_wrapper(parallel_env(...))``."""
    return parallel_to_aec_wrapper(parallel_env(render_mode, config, task, **config_kwargs))


def env(render_mode: str | None = None, config: EnvConfig | dict | None = None,
        task: str | None = None, **config_kwargs):
    """The AEC env (agents act in turn; the physics steps after the last one):
    ``OrderEnforcingWrapper(raw_env(...))``. PettingZoo's ``ClipOutOfBoundsWrapper`` is not
    applied: the env clips out-of-range actions itself (see ``SlungParallelEnv``), and the
    wrapper would also warn on every in-range float64 action (its ``Box.contains`` check
    rejects float64 for a float32 box)."""
    return OrderEnforcingWrapper(raw_env(render_mode, config, task, **config_kwargs))


class _CallableModule(types.ModuleType):
    """``slung_env.envs.parallel_env`` names both this module and its ``parallel_env()``; with
    lazy package imports either may be what ``slung_env.envs.parallel_env`` resolves to, so the
    module is callable too: ``slung_env.envs.parallel_env(n=3)`` works either way."""

    def __call__(self, *args, **kwargs) -> SlungParallelEnv:
        return parallel_env(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
