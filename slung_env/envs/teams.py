"""``SB3MixedTeamVecEnv``: one SB3 VecEnv over several team sizes at once.

With ``neighbors=K`` (``slung_env.tasks.hover``) a quad's observation has the same size for
every n, so a parameter-sharing policy can train on teams of several sizes in one run.
This adapter keeps the batched speed by keeping one batch per team size: a
``SB3SharedVecEnv`` of ``num_systems`` systems for each n in ``team_sizes``, each its own
task (its own hover layout, hover shares and compiled pass), laid end to end::

    sub-envs [0, B n_0)            quads of the n_0 team's systems (system-major)
    sub-envs [B n_0, B (n_0 + n_1)) the n_1 team's, ...

Each step hands every team its slice of the actions, and concatenates the results. The
cost over one batch of the same total size is one compiled pass per team size and the
concatenation (``benchmarks/bench_teams.py``).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from ..config import EnvConfig
from ..seeding import check_base_seed
from .vector import SB3SharedVecEnv


class _Teams:
    """The tasks of the team sizes, seen as one where the training tools reach for
    ``env.task``: ``rngs`` (every system's stream, team after team: checkpoints save and
    restore them) and ``set_reset_ranges`` (the perturbation curriculum: every team)."""

    def __init__(self, tasks):
        self.tasks = list(tasks)

    @property
    def rngs(self) -> list:
        return [g for t in self.tasks for g in t.rngs]

    def set_reset_ranges(self, ranges) -> None:
        for t in self.tasks:
            t.set_reset_ranges(ranges)


def team_configs(config: EnvConfig, team_sizes: Sequence[int]) -> list[EnvConfig]:
    """``config`` at each team size (each with its own layout and hover shares); refused
    with a ``ValueError`` naming the parameter unless the sizes are distinct integers >= 1
    and ``config`` has ``neighbors`` set (without it the observation size depends on n)."""
    sizes = list(team_sizes)
    if not sizes or any(isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1
                        for k in sizes):
        raise ValueError(f"team_sizes must be integers >= 1, got {sizes!r}")
    if len(set(sizes)) != len(sizes):
        raise ValueError(f"team_sizes must be distinct, got {sizes!r}")
    if config.options.neighbors is None:
        raise ValueError("team_sizes needs neighbors=K (an observation of one size for every "
                         "n; e.g. --set neighbors=4): without it quad observations have "
                         "43 + 6 (n - 1) numbers")
    return [config.replace(n=int(k)) for k in sizes]


class SB3MixedTeamVecEnv(VecEnv):
    """SB3 VecEnv with parameter sharing over teams of several sizes (module docstring):
    ``num_systems`` systems per size in ``team_sizes``, ``num_envs = num_systems * sum(
    team_sizes)`` sub-envs, one quad each. ``config`` gives everything but n."""

    def __init__(self, num_systems: int, config: EnvConfig, team_sizes: Sequence[int]):
        configs = team_configs(config, team_sizes)
        self.teams = [SB3SharedVecEnv(num_systems, c) for c in configs]
        self.team_sizes = [c.n for c in configs]
        self.config = configs[0]
        self.configs = configs
        self.num_systems = num_systems * len(configs)
        self.task = _Teams(t.task for t in self.teams)
        first = self.teams[0]
        for t in self.teams[1:]:
            assert t.observation_space == first.observation_space, "neighbors fixes the size"
        self._edges = np.cumsum([0] + [t.num_envs for t in self.teams])
        super().__init__(int(self._edges[-1]), first.observation_space, first.action_space)

    def _parts(self, a):
        return [a[lo:hi] for lo, hi in zip(self._edges[:-1], self._edges[1:])]

    def reset(self):
        for t, s, o in zip(self.teams, self._parts(self._seeds), self._parts(self._options)):
            t._seeds, t._options = list(s), list(o)
        obs = np.concatenate([t.reset() for t in self.teams])
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [i for t in self.teams for i in t.reset_infos]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions)
        if a.shape != (self.num_envs, *self.action_space.shape):
            raise ValueError(f"actions must have shape {(self.num_envs, *self.action_space.shape)}, "
                             f"got {a.shape}")
        for t, part in zip(self.teams, self._parts(a)):
            t.step_async(part)

    def step_wait(self):
        out = [t.step_wait() for t in self.teams]
        return (np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out]),
                np.concatenate([o[2] for o in out]), [i for o in out for i in o[3]])

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next ``reset``: sub-env k gets ``seed + k`` (SB3's convention), over
        the teams laid end to end; a team's system uses its first quad's."""
        return super().seed(check_base_seed(seed))

    def close(self) -> None:
        for t in self.teams:
            t.close()

    def _team_of(self, indices) -> list[tuple[int, int]]:
        """(team, its own sub-env index) of each requested sub-env."""
        idx = range(self.num_envs) if indices is None else \
            ([int(indices)] if isinstance(indices, (int, np.integer)) else list(indices))
        out = []
        for i in idx:
            if not -self.num_envs <= i < self.num_envs:
                raise IndexError(f"sub-env index {i} out of range for {self.num_envs} sub-envs")
            i %= self.num_envs
            k = int(np.searchsorted(self._edges, i, side="right")) - 1
            out.append((k, i - int(self._edges[k])))
        return out

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.teams[k], attr_name) for k, _ in self._team_of(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set it on each team named by ``indices`` through that team's own ``set_attr``
        (which refuses a strict subset of its sub-envs: they share one task)."""
        local = {}
        for k, j in self._team_of(indices):
            local.setdefault(k, []).append(j)
        for k, js in local.items():
            self.teams[k].set_attr(attr_name, value, js)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        """The method called once per team named by ``indices`` (as each team's own
        ``env_method``), its result returned once per requested sub-env."""
        pairs = self._team_of(indices)
        out = {k: getattr(self.teams[k], method_name)(*method_args, **method_kwargs)
               for k in dict.fromkeys(k for k, _ in pairs)}
        return [out[k] for k, _ in pairs]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._team_of(indices)]

    def get_images(self):
        return [im for t in self.teams for im in t.get_images()]
