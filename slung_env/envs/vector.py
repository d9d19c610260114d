"""Natively batched vector environments: B systems stepped in one call, no per-env loop.

* ``SlungVecEnv(num_envs, **config)``: the batched multi-agent env. ``reset`` returns
  ``(obs (B, n, obs_dim), info)``; ``step(actions (B, n, 4))`` returns
  ``(obs, reward (B,), terminated (B,), truncated (B,), info)``.
* ``SB3SharedVecEnv(num_systems, **config)``: a Stable-Baselines3 ``VecEnv`` with parameter
  sharing: every (system b, quad i) pair is one SB3 sub-env ``k = b n + i``
  (``num_envs = B n``) and one policy drives all quads from their own observations.
* ``SB3CentralVecEnv(num_systems, **config)``: an SB3 ``VecEnv`` for the centralised task:
  one sub-env per system, observation = global state, action = all quads' actions
  concatenated (4 n).
* ``SlungGymVectorEnv(num_envs, **config)``: a ``gymnasium.vector.VectorEnv`` of the
  centralised task (obs (B, state_dim), action (B, 4 n)); ``gymnasium.make_vec(
  "SlungPayload-v0", num_envs=B, vectorization_mode="vector_entry_point")`` builds it.

All of them take ``task="<name>"`` (default ``"hover"``, ``slung_env.task_names()``) and are
thin adapters over that task (``slung_env.tasks``): the same config, reward,
termination, reset perturbations and observations as the PettingZoo and Gymnasium envs,
not a copy. Stepping is one compiled call for the whole batch; the only Python loops on
the step path are SB3's list of per-sub-env info dicts and the resets of the systems that
ended (one ``Task.reset`` call for all of them).

Autoreset ("same-step", Gymnasium's ``AutoresetMode.SAME_STEP``, and SB3's convention): a
system that ends is reset in the same ``step`` call; its returned observation row is the
first of the new episode. The end of the old episode is in ``info["final_obs"]`` /
``info["final_info"]`` (masked by ``info["_final_obs"]``) for the Slung/Gymnasium envs and
in ``infos[k]["terminal_observation"]`` for SB3 (with ``"TimeLimit.truncated"`` True on
time-limit ends only). Auto-resets continue each system's random stream, exactly as
``parallel_env().reset()`` (no seed) does after an episode.

Seeding
    ``SlungVecEnv.reset(seed=s)`` / ``SlungGymVectorEnv.reset(seed=s)`` seed system b with
    ``s + b`` (a list gives one seed per system, ``None`` entries keep that stream): the same
    stream ``parallel_env().reset(seed=s + b)`` uses. SB3: ``seed(s)`` (SB3's convention)
    gives sub-env k the seed ``s + k`` for the next ``reset()``; system b uses the seed of
    its first sub-env, ``b n`` with parameter sharing (so system b of ``SB3SharedVecEnv``
    starts like ``parallel_env().reset(seed=s + b n)``) and ``b`` in ``SB3CentralVecEnv``.

They replace SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` route
(see ``docs/vector.md`` for what that route does with the installed versions).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .. import fields as F
from ..buffers import Recycler
from ..config import EnvConfig
from .spaces import action_box, central_action_box, observation_box, state_box
from ..seeding import check_base_seed, generators
from ..tasks import make_task
from ..tasks.base import NON_FINITE, OK, Task, copy_rows, emit_info_rows

#: Info keys (per system), as in the PettingZoo env's per-agent infos.
INFO_KEYS = ("reason", "tensions", "thrusts", "moments", "quad_positions", "payload_position",
             "reward_terms")
_X0 = slice(F.PAYLOAD_FIELDS["x0"][0], F.PAYLOAD_FIELDS["x0"][0] + 3)
_GPOS = slice(F.GLOBAL_PAYLOAD_FIELDS["position_error"][0],
              F.GLOBAL_PAYLOAD_FIELDS["position_error"][0] + 3)


def build_task(config, num_envs: int, config_kwargs: dict, task: str | None = None) -> Task:
    """The task of an adapter: ``config`` (EnvConfig, dict or None) and flat keywords, with
    ``task`` naming the task (default: the config's, else "hover")."""
    if task is not None:
        config_kwargs = {**config_kwargs, "task": task}
    return make_task(config, num_envs, **config_kwargs)


#: The info arrays a step's compiled pass writes (``_Batched._outputs``), besides the
#: observations and the reward.
_EMITTED = ("tensions", "thrusts", "moments", "quad_positions", "payload_position",
            "reward_terms")


def _flat_rows(a: np.ndarray, B: int | None = None) -> np.ndarray:
    """``a`` as a (B, m) view (B its first axis unless given); raises where that needs a copy
    (the compiled pass must write into ``a`` itself)."""
    return np.reshape(a, (a.shape[0] if B is None else B, -1), copy=False)


def _reason_table(task: Task) -> np.ndarray:
    """``task.REASONS`` plus "time_limit", indexed by termination code (time limit last)."""
    t = task.__dict__.get("_reason_table")
    if t is None:
        t = np.array(list(task.REASONS) + ["time_limit"], dtype=object)
        task.__dict__["_reason_table"] = t
    return t


# --------------------------------------------------------------------------- spaces
# --------------------------------------------------------------------------- shared plumbing
def _seeds_for(seed, B: int) -> list:
    """Per-system generators (None: keep that stream) for ``reset(seed)``: None -> keep
    every stream; an int s >= 0 -> seeds s + b; a sequence -> one seed per system, each
    what ``numpy.random.default_rng`` takes (``slung_env.seeding``). Every seed is checked
    here, before any system changes; ``ValueError`` naming ``seed`` (or ``seed[b]``)."""
    if seed is None:
        return [None] * B
    if isinstance(seed, (int, np.integer, bool, np.bool_)):
        s = check_base_seed(seed)
        return [np.random.default_rng(s + b) for b in range(B)]
    if isinstance(seed, (str, bytes, float, np.floating)) or not hasattr(seed, "__len__"):
        raise ValueError(f"seed must be None, an integer >= 0 or a list of {B} seeds, "
                         f"got {seed!r}")
    return generators(list(seed), B, "seed")


def _reset_task(task: Task, seed, options: dict | None) -> None:
    """``reset(seed, options)`` of the Slung/Gymnasium vector envs. Options, as in the
    ParallelEnv: ``{"perturb": False}`` (exact hover), ``{"state": SlungState}`` (that start
    for every reset system); plus ``{"reset_mask": (B,) bool}``: reset only those systems."""
    options = dict(options or {})
    unknown = set(options) - {"state", "perturb", "reset_mask"}
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; "
                         "known: 'state', 'perturb', 'reset_mask'")
    seeds = _seeds_for(seed, task.B)
    mask = options.get("reset_mask")
    if mask is None:
        idx = np.arange(task.B)
    else:
        mask = np.asarray(mask)
        if mask.shape != (task.B,) or mask.dtype != np.bool_:
            raise ValueError(f"options['reset_mask'] must be a ({task.B},) bool array")
        idx = np.flatnonzero(mask)
        seeds = [seeds[b] for b in idx]
    task.reset(idx, seeds=seeds, state=options.get("state"),
               perturb=bool(options.get("perturb", True)))


def _reasons(task: Task, truncated: np.ndarray | None = None) -> np.ndarray:
    """Reason strings (B,) object: the termination reason, "time_limit" where truncated
    (and not terminated), "" while running."""
    table = _reason_table(task)
    if truncated is None or not truncated.any():
        return table[task.code]
    code = task.code.copy()
    code[truncated & (code == OK)] = len(task.REASONS)
    return table[code]


def _info(task: Task, reasons: np.ndarray, rows: np.ndarray | None = None,
          zeros=None) -> dict:
    """Per-system info arrays (copies), the PettingZoo env's per-agent infos stacked. With
    ``rows``, only those rows are filled (the others are zero / ""), which costs O(rows);
    ``zeros(shape, dtype)`` then makes the zero arrays (default ``np.zeros``; the vector
    envs pass their ``Recycler.zeros`` for these rows).
    Where the state blew up (``non_finite``) the payload position is the last finite one,
    as in the PettingZoo env. (A step's own arrays come from its compiled pass instead:
    ``_Batched._outputs``.)"""
    B = task.B
    if rows is None:
        x0 = np.copy(task.S[:, _X0])
        blown = task.code == NON_FINITE
        if blown.any():
            x0[blown] = (task.global_state[blown, _GPOS].astype(np.float64)
                         + task.target[blown])
        return {"reason": reasons, "tensions": np.copy(task.tensions),
                "thrusts": np.copy(task.inputs[:, :, 0]), "moments": np.copy(task.inputs[:, :, 1:]),
                "quad_positions": np.copy(task.quad_pos), "payload_position": x0,
                "reward_terms": np.copy(task.reward_terms), **_task_info(task, None)}
    part = _info(_Rows(task, rows), reasons[rows])
    zeros = np.zeros if zeros is None else zeros
    out = {}
    for k, v in part.items():
        full = np.full(B, "", dtype=object) if k == "reason" else zeros((B, *v.shape[1:]), v.dtype)
        full[rows] = v
        out[k] = full
    out.update(_task_info(task, rows))
    return out


def _task_info(task, rows) -> dict:
    """A task's own per-system info arrays (its optional ``episode_info_arrays(rows)``, e.g.
    ``engine_out``'s LP verdict as ``lp_feasible``, ``lp_required_thrust``, ...); {} else."""
    hook = getattr(task, "episode_info_arrays", None)
    return {} if hook is None else hook(rows)


class _Rows:
    """The buffers ``_info`` reads, restricted to some rows of a task."""

    def __init__(self, task: Task, rows: np.ndarray):
        self.B, self.config = len(rows), task.config
        for name in ("S", "code", "global_state", "tensions", "inputs", "quad_pos", "target",
                     "reward_terms"):
            setattr(self, name, getattr(task, name)[rows])


def _with_masks(info: dict, mask: np.ndarray) -> dict:
    """Gymnasium's vector-info convention: every key ``k`` paired with a bool mask ``_k``."""
    out = {}
    for k, v in info.items():
        out[k] = v
        out["_" + k] = mask.copy()
    return out


class _Batched:
    """Reset/step logic shared by ``SlungVecEnv`` and ``SlungGymVectorEnv`` (one task)."""

    task: Task
    _rec: Recycler                      # set by the subclass constructors
    _final_rec: Recycler                # the ended systems' final arrays (``zeros``)
    _needs_reset = True

    def _obs(self) -> np.ndarray:
        raise NotImplementedError

    def _reset(self, seed, options):
        _reset_task(self.task, seed, options)
        self._needs_reset = False
        return self._obs().copy(), _info(self.task, _reasons(self.task))

    def _step(self, actions):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        task = self.task
        out, emit = self._outputs()
        terminated, truncated = task.step(actions, emit=emit)
        ended_mask = terminated | truncated
        ended = np.flatnonzero(ended_mask)
        final = None
        if ended.size:
            obs_now = self._obs()
            # zero but for the ended rows: recycled, re-zeroed where last written (O(rows))
            def zeros(shape, dtype):
                return self._final_rec.zeros(shape, dtype, ended)

            final_obs = zeros(obs_now.shape, obs_now.dtype)
            final_obs[ended] = obs_now[ended]
            final_state = zeros(task.global_state.shape, task.global_state.dtype)
            final_state[ended] = task.global_state[ended]
            final = (final_obs, final_state,
                     _info(task, _reasons(task, truncated), ended, zeros), ended_mask)
            task.reset(ended)
            # the reset systems' rows describe their new episodes' starts (not the reward)
            now = _info(_Rows(task, ended), _reasons(task)[ended])
            out["obs"][ended] = self._obs()[ended]
            for k in _EMITTED:
                out[k][ended] = now[k]
        obs, reward = out.pop("obs"), out.pop("reward")
        info = {"reason": _reasons(task), **out, **_task_info(task, None)}
        return obs, reward, terminated, truncated, info, final

    def _outputs(self) -> tuple[dict, tuple]:
        """The arrays this step hands out (from the recycler; ``obs``, ``reward`` and the
        info arrays of ``_EMITTED``) and the job that fills them at the end of the task's
        compiled pass (``emit_info_rows``), while each chunk's rows are in cache."""
        task, rec = self.task, self._rec
        O, U = self._obs(), task.inputs
        B, n = U.shape[:2]
        out = {"obs": rec.empty(O.shape, O.dtype), "reward": rec.empty((B,), task.reward.dtype),
               "tensions": rec.empty(task.tensions.shape, task.tensions.dtype),
               "thrusts": rec.empty((B, n), U.dtype), "moments": rec.empty((B, n, 3), U.dtype),
               "quad_positions": rec.empty(task.quad_pos.shape, task.quad_pos.dtype),
               "payload_position": rec.empty((B, 3), task.S.dtype),
               "reward_terms": rec.empty(task.reward_terms.shape, task.reward_terms.dtype)}
        job = (emit_info_rows, (_flat_rows(O), _flat_rows(out["obs"]), task.reward,
                                out["reward"], task.tensions, out["tensions"], U, out["thrusts"],
                                out["moments"], _flat_rows(task.quad_pos),
                                _flat_rows(out["quad_positions"]), task.S, _X0.start,
                                out["payload_position"], task.reward_terms,
                                out["reward_terms"]))
        return out, (job,)


# --------------------------------------------------------------------------- SlungVecEnv
class SlungVecEnv(_Batched):
    """B independent slung-payload systems (n quads each) stepped together, multi-agent.

    ``task`` names the task (default "hover"); ``config`` (an ``EnvConfig`` or dict) and
    keyword arguments configure every system. ``seed`` (None or an integer s >= 0) seeds
    system b's stream with ``s + b`` for the first ``reset()`` that gives no seed.

    ``info`` (reset and step) holds per-system arrays, the ParallelEnv's per-agent infos
    stacked: ``reason`` (B,) object, ``tensions`` (B, n) N, ``thrusts`` (B, n) N,
    ``moments`` (B, n, 3) N m, ``quad_positions`` (B, n, 3) m, ``payload_position`` (B, 3) m,
    ``reward_terms`` (B, len(task.REWARD_TERMS)) (the reward's named cost terms, columns in
    ``task.REWARD_TERMS`` order).
    After a same-step autoreset the top-level rows of the reset systems describe the new
    episode's start (as the ParallelEnv's ``reset()`` infos); the step that ended is in
    ``info["final_obs"]`` (B, n, obs_dim), ``info["final_state"]`` (B, state_dim) and
    ``info["final_info"]`` (the same keys; ``reason`` = why it ended), valid where
    ``info["_final_obs"]`` (= ``info["_final_info"]``) is True, and zero (``""``) in the
    other rows. These keys are present only on steps where some system ended. Like every
    array a step hands out, they are recycled only once nothing refers to them
    (``slung_env.buffers``).
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, config: EnvConfig | dict | None = None,
                 task: str | None = None, seed=None, **config_kwargs):
        seed = check_base_seed(seed)
        self.task = build_task(config, num_envs, config_kwargs, task)
        if seed is not None:            # the streams the first reset() draws from
            self.task.rngs = _seeds_for(seed, self.task.B)
        self.config = self.task.config
        self.num_envs = self.task.B
        self.n = self.config.n
        self.single_action_space = action_box(self.task)
        self.single_observation_space = observation_box(self.task)
        self.state_space = state_box(self.task)
        self._needs_reset = True
        self._rec = Recycler(8)         # the step's result arrays (slung_env.buffers)
        self._final_rec = Recycler(8)   # final_obs / final_info of the ended systems

    def _obs(self):
        return self.task.obs

    def reset(self, seed=None, options: dict | None = None):
        """Reset every system (or ``options["reset_mask"]``'s); see ``_reset_task``."""
        return self._reset(seed, options)

    def step(self, actions):
        """``actions`` (B, n, 4) (clipped to the box; non-finite raises ``ValueError``)."""
        obs, reward, terminated, truncated, info, final = self._step(actions)
        if final is not None:
            final_obs, final_state, final_info, mask = final
            info.update({"final_obs": final_obs, "_final_obs": mask, "final_state": final_state,
                         "final_info": final_info, "_final_info": mask})
        return obs, reward, terminated, truncated, info

    def state(self) -> np.ndarray:
        """Global states (B, state_dim) for centralised critics."""
        return self.task.global_state.copy()

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- Gymnasium
class SlungGymVectorEnv(_Batched, VectorEnv):
    """``gymnasium.vector.VectorEnv`` of the centralised task over B systems.

    Observation: the global state, (B, ``state_dim``) float32 (``single_observation_space``
    is ``Box(-inf, inf, (state_dim,))``); action: every quad's action concatenated, (B, 4 n)
    (``single_action_space``: quad i at ``[4 i, 4 i + 4)``; (B, n, 4) is accepted too).
    Reward (B,) float64, one team reward per system. Infos follow Gymnasium's convention
    (each key ``k`` with a bool mask ``_k``), with the keys of ``SlungVecEnv``.

    ``autoreset_mode`` (``metadata["autoreset_mode"]``, a ``gymnasium.vector.AutoresetMode``
    or its value string):

    * ``SAME_STEP`` (default; SB3's convention, as ``SlungVecEnv``): an ended system is reset
      in the same ``step``; ``info["final_obs"]`` (B, state_dim) and ``info["final_info"]``
      (with masks ``_final_obs`` / ``_final_info``) hold the step that ended, present only on
      steps where some system ended. Gymnasium's ``RecordEpisodeStatistics`` and
      ``NormalizeReward`` support it; its observation wrappers (``NormalizeObservation``,
      ``TransformObservation``, ...) refuse it.
    * ``NEXT_STEP`` (Gymnasium's default, accepted by every Gymnasium wrapper): the step that
      ends returns the terminal observation; the next ``step`` ignores that system's action,
      resets it and returns its first observation with reward 0 and
      ``terminated = truncated = False``.
    * ``DISABLED``: no autoreset; call ``reset(options={"reset_mask": mask})``.

    Seeding: ``reset(seed=s)`` seeds system b with ``s + b`` (a list: one seed per system),
    the stream of ``SlungGymEnv().reset(seed=s + b)``. ``max_episode_steps`` (what
    ``make_vec`` passes when the registration sets it) is the time limit in control steps,
    i.e. ``episode_seconds = max_episode_steps / control_hz``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, num_envs: int = 1, config: EnvConfig | dict | None = None,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
                 task: str | None = None, **config_kwargs):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be an AutoresetMode or one of "
                             f"{[m.value for m in AutoresetMode]}, got {autoreset_mode!r}") from None
        if task is not None:
            config_kwargs = {**config_kwargs, "task": task}
        cfg = EnvConfig.make(config, **config_kwargs)
        if max_episode_steps is not None and int(max_episode_steps) != cfg.max_steps:
            explicit = ("episode_seconds" in config_kwargs or isinstance(config, EnvConfig)
                        or (isinstance(config, dict) and "episode_seconds" in config))
            if explicit or int(max_episode_steps) < 1:
                raise ValueError(f"max_episode_steps={max_episode_steps} contradicts "
                                 f"episode_seconds={cfg.episode_seconds} ({cfg.max_steps} steps)")
            cfg = cfg.replace(episode_seconds=int(max_episode_steps) / cfg.control_hz)
        self.task = make_task(cfg, num_envs)
        self.config = cfg
        self.num_envs = self.task.B
        self.n = cfg.n
        self.render_mode = render_mode
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.single_observation_space = state_box(self.task)
        self.single_action_space = central_action_box(self.task)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._needs_reset = True
        self._pending = np.zeros(self.num_envs, dtype=bool)   # NEXT_STEP: reset at next step
        self._rec = Recycler(8)         # the step's result arrays (slung_env.buffers)
        self._final_rec = Recycler(8)   # final_obs / final_info of the ended systems

    def _obs(self):
        return self.task.global_state

    def reset(self, *, seed=None, options: dict | None = None):
        """Seed ``s``: system b gets ``s + b`` (a list: one per system). Options: ``state``,
        ``perturb``, ``reset_mask`` (see ``_reset_task``)."""
        if isinstance(seed, (int, np.integer, bool, np.bool_)):
            check_base_seed(seed)       # named, before Gymnasium's own seeding sees it
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        obs, info = self._reset(seed, options)
        mask = (options or {}).get("reset_mask")
        if mask is None:
            self._pending[:] = False
        else:
            self._pending &= ~np.asarray(mask, dtype=bool)
        return obs, _with_masks(info, np.ones(self.num_envs, dtype=bool))

    def step(self, actions):
        a = np.asarray(actions)
        k = self.task.action_map.action_dim
        if a.shape == (self.num_envs, k * self.n):
            a = a.reshape(self.num_envs, self.n, k)
        elif a.shape != (self.num_envs, self.n, k):
            raise ValueError(f"actions must have shape {(self.num_envs, k * self.n)}, got {a.shape}")
        ones = np.ones(self.num_envs, dtype=bool)
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            obs, reward, terminated, truncated, info, final = self._step(a)
            info = _with_masks(info, ones)
            if final is not None:
                final_obs, _, final_info, mask = final
                info.update({"final_obs": final_obs, "_final_obs": mask,
                             "final_info": _with_masks(final_info, mask), "_final_info": mask})
            return obs, reward, terminated, truncated, info
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        task = self.task
        terminated, truncated = task.step(a)
        reward = task.reward.copy()
        reasons = _reasons(task, truncated)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP and self._pending.any():
            idx = np.flatnonzero(self._pending)
            task.reset(idx)          # the step above also advanced them: overwritten here
            reward[idx] = 0.0
            terminated[idx] = truncated[idx] = False
            reasons[idx] = ""
        self._pending = terminated | truncated
        return (task.global_state.copy(), reward, terminated, truncated,
                _with_masks(_info(task, reasons), ones))

    def render(self):
        """One RGB frame (H, W, 3) uint8 per system (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        from ..rendering import render_frame

        return tuple(render_frame(self.config, self.task.state(b), marker=self.task.target[b])
                     for b in range(self.num_envs))

    def close_extras(self, **kwargs) -> None:
        pass


# --------------------------------------------------------------------------- SB3
class _SB3Adapter(VecEnv):
    """Shared SB3 plumbing over one task; subclasses say how sub-envs map to it.

    Each system is viewed by ``per_system`` sub-envs (n with parameter sharing, else 1):
    sub-env ``k`` belongs to system ``k // per_system``.

    There is one task object behind all sub-envs, so ``get_attr`` / ``set_attr`` /
    ``env_method`` act on this adapter (``get_attr("config")``, ``get_attr("task")``,
    ``env_method("state_of", b)``, ...): ``get_attr`` returns the value once per requested
    sub-env; ``set_attr`` sets it for all of them (a strict subset of ``indices`` raises);
    ``env_method`` calls the method once and returns its result once per requested sub-env.
    """

    shared: bool = False

    def __init__(self, num_systems: int, config: EnvConfig | dict | None = None,
                 render_mode: str | None = None, task: str | None = None, **config_kwargs):
        self.task = build_task(config, num_systems, config_kwargs, task)
        self.config = self.task.config
        self.num_systems = self.task.B
        self.n = self.config.n
        self.per_system = self.n if self.shared else 1
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        obs_space, act_space = self._spaces()
        self._act_shape = act_space.shape
        super().__init__(self.num_systems * self.per_system, obs_space, act_space)
        self._actions = None
        self._needs_reset = True
        self._info_pool: list[dict] = [{} for _ in range(self.num_envs)]
        self._rec = Recycler()          # the observations handed out (slung_env.buffers)

    # --- subclass hooks
    def _spaces(self):
        raise NotImplementedError

    def _obs(self) -> np.ndarray:
        """(num_envs, obs) view of the task's buffers (copied on return)."""
        raise NotImplementedError

    # --- VecEnv
    def reset(self):
        """Reset every system with the seeds of ``seed()`` / options of ``set_options()``
        (then forgotten, as in SB3): system b uses those of sub-env ``b * per_system``."""
        k = self.per_system
        seeds = [self._seeds[b * k] for b in range(self.num_systems)]
        opts = [self._options[b * k] or {} for b in range(self.num_systems)]
        for o in opts:
            unknown = set(o) - {"state", "perturb"}
            if unknown:
                raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: 'state', 'perturb'")
        if all(o == {} for o in opts):
            self.task.reset(seeds=seeds)
        else:
            for b, (sd, o) in enumerate(zip(seeds, opts)):
                self.task.reset([b], seeds=[sd], state=o.get("state"),
                                perturb=bool(o.get("perturb", True)))
        self._reset_seeds()
        self._reset_options()
        self._needs_reset = False
        self._actions = None
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs().copy()

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions)
        if a.shape != (self.num_envs, *self._act_shape):
            raise ValueError(f"actions must have shape {(self.num_envs, *self._act_shape)}, "
                             f"got {a.shape}")
        self._actions = a

    def step_wait(self):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        if self._actions is None:
            raise RuntimeError("step_async() must be called before step_wait()")
        actions, self._actions = self._actions, None
        task = self.task
        out, emit = self._emit()
        terminated, truncated = task.step(actions.reshape(self.num_systems, self.n, -1),
                                          emit=emit)
        k = self.per_system
        ended_mask = terminated | truncated
        rewards = np.repeat(task.reward, k).astype(np.float32) if k > 1 \
            else task.reward.astype(np.float32)
        dones = np.repeat(ended_mask, k) if k > 1 else ended_mask
        infos = self._step_infos()
        ended = np.flatnonzero(ended_mask)
        if ended.size:
            final = self._obs()[ended_mask.repeat(k)] if k > 1 else self._obs()[ended]
            reasons = _reasons(task, truncated)
            episode = getattr(task, "episode_info", None)   # e.g. engine_out's "lp" verdict
            j = 0
            for b in ended.tolist():
                tl = bool(truncated[b])
                extra = episode(b) if episode is not None else {}
                for s in range(b * k, (b + 1) * k):
                    infos[s] = {"terminal_observation": final[j], "TimeLimit.truncated": tl,
                                "reason": reasons[b], **extra}
                    j += 1
            task.reset(ended)
            if out is not None:                 # the reset systems' new starts
                src = _flat_rows(self._obs_rows())
                _flat_rows(out, src.shape[0])[ended] = src[ended]
        return (self._obs_out() if out is None else out), rewards, dones, infos

    def _obs_out(self) -> np.ndarray:
        """A copy of the observations (from ``_rec``) for the caller."""
        return self._rec.copy(self._obs())

    def _obs_rows(self) -> np.ndarray | None:
        """The task buffer the observations are, one row per system ((B, ...)), or None
        where they are built otherwise (``_obs_out``)."""
        return None

    def _emit(self) -> tuple:
        """(the observations this step hands out, the job that copies them at the end of the
        task's compiled pass, ``copy_rows``), or (None, ()) without ``_obs_rows``."""
        src = self._obs_rows()
        if src is None:
            return None, ()
        out = self._rec.empty((self.num_envs, *self.observation_space.shape), src.dtype)
        return out, ((copy_rows, (_flat_rows(src), _flat_rows(out, src.shape[0]))),)

    def _step_infos(self) -> list[dict]:
        """A new list of ``num_envs`` empty info dicts for one step.

        Building B n new dicts every step was half of the adapter's cost, so the empty
        dicts come from a pool reused from step to step (the list itself is new each
        step, and the ended sub-envs get new dicts of their own). A pool dict that
        someone wrote into is replaced before it is handed out again, so every returned
        dict of a running sub-env is empty, as with new ones.
        """
        pool = self._info_pool
        if any(pool):                       # C-speed scan: some caller filled one
            pool[:] = [d if not d else {} for d in pool]
        return list(pool)

    def close(self) -> None:
        pass

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next ``reset``: sub-env k gets ``seed + k`` (SB3's convention);
        system b uses the seed of its first sub-env, ``b * per_system``. ``seed``: None (a
        random one) or an integer >= 0, else ``ValueError`` (and the pending seeds stay)."""
        return super().seed(check_base_seed(seed))

    def state_of(self, b: int):
        """A copy of system b's physical state (``SlungState``)."""
        return self.task.state(b)

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        idx = [int(indices)] if isinstance(indices, (int, np.integer)) else [int(i) for i in indices]
        for i in idx:
            if not -self.num_envs <= i < self.num_envs:
                raise IndexError(f"sub-env index {i} out of range for {self.num_envs} sub-envs")
        return idx

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        idx = self._indices(indices)
        if len({i % self.num_envs for i in idx}) != self.num_envs:
            raise ValueError("the sub-envs share one task: set_attr sets an attribute for all "
                             "of them (indices=None)")
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        idx = self._indices(indices)
        out = getattr(self, method_name)(*method_args, **method_kwargs)
        return [out for _ in idx]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self):
        """One RGB frame per sub-env (``render_mode="rgb_array"``); the sub-envs of one
        system share its frame."""
        from ..rendering import render_frame

        frames = [render_frame(self.config, self.task.state(b), marker=self.task.target[b])
                  for b in range(self.num_systems)]
        return [frames[s // self.per_system] for s in range(self.num_envs)]


class SB3SharedVecEnv(_SB3Adapter):
    """SB3 VecEnv with parameter sharing over ``num_systems`` systems: sub-env
    ``k = b n + i`` is quad i of system b (``num_envs = num_systems * n``).

    Observations are each quad's own (``obs_dim``); actions are one quad's (4,). The team
    reward is given to every quad of a system; all quads of a system end (and reset)
    together, so their ``terminal_observation`` and ``TimeLimit.truncated`` come together.
    """

    shared = True

    def _spaces(self):
        return observation_box(self.task), action_box(self.task)

    def _obs(self):
        return self.task.obs.reshape(self.num_envs, -1)

    def _obs_rows(self):
        return self.task.obs


class SB3MAPPOVecEnv(SB3SharedVecEnv):
    """``SB3SharedVecEnv`` for centralised training with decentralised execution (MAPPO):
    sub-env ``k = b n + i``'s observation is quad i's own observation followed by system
    b's global state, ``[obs (task.obs_dim) | state (task.state_dim)]``. The actor of
    ``agents.mappo.MAPPOPolicy`` reads only the first ``local_dim`` entries, the critic only
    the rest."""

    def _spaces(self):
        lo = observation_box(self.task)
        st = state_box(self.task)
        self.local_dim, self.state_dim = int(lo.shape[0]), int(st.shape[0])
        from gymnasium import spaces

        box = spaces.Box(np.concatenate([lo.low, st.low]).astype(np.float32),
                         np.concatenate([lo.high, st.high]).astype(np.float32), dtype=np.float32)
        return box, action_box(self.task)

    def _obs(self):
        return mappo_observations(self.task)

    def _obs_rows(self):
        return None

    def _obs_out(self):
        t = self.task
        return mappo_observations(t, self._rec.empty((t.B * t.n, t.obs_dim + t.state_dim),
                                                     np.float32))


def mappo_observations(task: Task, out: np.ndarray | None = None) -> np.ndarray:
    """``[obs_i | state]`` of every (system b, quad i), row ``b n + i``: (B n, obs_dim +
    state_dim) float32 (``SB3MAPPOVecEnv``'s observation), in ``out`` if given, else a new
    array."""
    B, n = task.B, task.n
    if out is None:
        out = np.empty((B * n, task.obs_dim + task.state_dim), np.float32)
    o = out.reshape(B, n, -1)
    o[:, :, :task.obs_dim] = task.obs
    o[:, :, task.obs_dim:] = task.global_state[:, None, :]
    return out


class SB3CentralVecEnv(_SB3Adapter):
    """SB3 VecEnv for the centralised task: one sub-env per system, observation = global
    state (``state_dim``), action = every quad's action concatenated (4 n)."""

    def _spaces(self):
        return state_box(self.task), central_action_box(self.task)

    def _obs(self):
        return self.task.global_state

    def _obs_rows(self):
        return self.task.global_state


__all__ = [
    "INFO_KEYS",
    "SB3CentralVecEnv",
    "SB3MAPPOVecEnv",
    "SB3SharedVecEnv",
    "SlungGymVectorEnv",
    "SlungVecEnv",
    "build_task",
    "mappo_observations",
    "action_box",
    "central_action_box",
    "observation_box",
    "state_box",
]
