"""Teacher-guided training (``train.py --teacher geometric``): DAgger, then PPO.

``dagger(model, venv, env, teacher, ...)`` fits the actor of a fresh SB3 PPO ``model`` to a
teacher ``Policy`` (e.g. ``agents.geometric.GeometricController``) on the states the student
visits, in the run's own batched vector env, before PPO starts from those weights:

1. Roll the SB3 env ``venv`` (its ``VecNormalize``: the observation statistics are the
   ones PPO then keeps using) for ``steps / iterations`` timesteps. Every step, each system
   executes the teacher's action with probability ``beta_k = 0.5 ** k`` (iteration k = 0:
   the teacher alone, i.e. behaviour cloning; then ever more of the student's own mean
   action), and every visited observation is labelled with the teacher's action.
2. The label is the teacher's ``act_task(task)`` in the config's action mode, clipped to
   the policy's action box, in the policy's layout: per quad ``(B n, 4)`` for shared /
   mappo, the joint ``(B, 4 n)`` for central. The teacher keeps its own memory (integral
   terms, one-step history) per system, keyed on the task's step counter, so it is called
   on every step of every system and sees the resets.
3. Aggregate the labelled observations (raw, normalised with the current statistics when
   fitted) and regress the actor's mean action on them (MSE, Adam, ``epochs`` passes per
   iteration over the whole aggregate); only the actor's parameters (its MLP and action
   head) change. ``log_std`` stays at ``--log-std-init``.

Before each fit, the student's error on the freshly collected (on-policy, not yet trained
on) observations is recorded: that is DAgger's held-out number.

Then PPO continues from those weights. Its critic starts untrained, and an untrained
critic's advantages would pull the cloned actor anywhere in the first updates; so the
first ``value_warmup`` timesteps of PPO run with the actor frozen (``FrozenActor``): the
critic learns the student's own return, with the same reward normalisation, GAE and
bootstrapping at truncation that PPO then uses. (Fitting it to the teacher's returns
instead would give the teacher's value, not the student's, and would need its own
bootstrapping at the time limit.)

The student of DAgger is a plain SB3 policy: the shipped policy needs no teacher at
execution time. The second lever, ``--residual-scale S`` (``ResidualVecEnv``), needs it:
the env executes ``clip(teacher + S x policy output)``, the policy's action head starts at
zero (so PPO starts from the teacher itself) and ``PPOPolicy`` adds the teacher back at
evaluation (``config.json``'s ``"residual"``); no DAgger then.
"""

from __future__ import annotations

import time

import numpy as np

#: Registered teachers: name -> factory(config) -> Policy.
TEACHERS = ("geometric",)

#: Supervised fit: Adam step size and minibatch size.
FIT_LR = 1e-3
FIT_BATCH = 512


def make_teacher(name: str, config):
    """The teacher ``name`` (``TEACHERS``) built for ``config``."""
    if name == "geometric":
        from agents.geometric import GeometricController

        return GeometricController(config)   # realistic_gains() where realism is on
    raise ValueError(f"unknown teacher {name!r}; known: {', '.join(TEACHERS)}")


def teacher_labels(teacher, env, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The teacher's actions for the current state of every system of the slung_env SB3
    vector env ``env``, in its sub-env layout: (num_envs, action size), clipped to
    [low, high] (the policy's action box). Over several team sizes
    (``SB3MixedTeamVecEnv``) ``teacher`` is a list, one per team, as ``teachers_for``
    builds it."""
    teams = getattr(env, "teams", None)
    if teams is not None:
        return np.concatenate([teacher_labels(t, e, low, high) for t, e in zip(teacher, teams)])
    a = np.asarray(teacher.act_task(env.task), dtype=np.float64)      # (B, n, 4)
    a = a.reshape(env.num_envs, -1)
    return np.clip(a, low, high).astype(np.float32)


def teachers_for(name: str, env, config):
    """The teacher ``name`` for the slung_env SB3 vector env ``env``: one built for
    ``config``, or over several team sizes one per team (each for its own n)."""
    teams = getattr(env, "teams", None)
    if teams is not None:
        return [make_teacher(name, e.config) for e in teams]
    return make_teacher(name, config)


def system_of_sub_env(env) -> np.ndarray:
    """(num_envs,) index of the system each sub-env belongs to (sub-envs of one system
    are consecutive: n with parameter sharing, 1 for central; over several team sizes,
    each team's own n)."""
    teams = getattr(env, "teams", None)
    if teams is not None:
        out, first = [], 0
        for e in teams:
            out.append(first + system_of_sub_env(e))
            first += e.num_systems
        return np.concatenate(out)
    return np.repeat(np.arange(env.num_systems), env.num_envs // env.num_systems)


def actor_parameters(policy) -> list:
    """The parameters of an SB3 ``ActorCriticPolicy``'s mean action: its policy MLP and
    action head (not the critic, not ``log_std``)."""
    return list(policy.mlp_extractor.policy_net.parameters()) + \
        list(policy.action_net.parameters())


def mean_actions(policy, obs) -> "torch.Tensor":      # noqa: F821
    """The Gaussian's mean of ``policy`` on normalised observations ``obs`` (a tensor)."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    latent = policy.mlp_extractor.forward_actor(features)
    return policy.action_net(latent)


def action_error(policy, obs: np.ndarray, labels: np.ndarray) -> float:
    """Mean squared error of ``policy``'s clipped mean action against ``labels`` on the
    normalised observations ``obs`` (per action entry)."""
    import torch

    low = torch.as_tensor(policy.action_space.low)
    high = torch.as_tensor(policy.action_space.high)
    err, count = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(obs), 65536):
            o = torch.as_tensor(obs[i:i + 65536], device=policy.device)
            a = torch.clamp(mean_actions(policy, o).cpu(), low, high)
            err += float(((a - torch.as_tensor(labels[i:i + 65536])) ** 2).sum())
            count += a.numel()
    return err / max(count, 1)


def fit_actor(policy, obs: np.ndarray, labels: np.ndarray, epochs: int, rng,
              optimizer=None):
    """``epochs`` passes of minibatch MSE regression of ``policy``'s mean action on
    ``labels`` (normalised observations ``obs``); returns the optimizer (reused across
    DAgger iterations)."""
    import torch

    params = actor_parameters(policy)
    if optimizer is None:
        optimizer = torch.optim.Adam(params, lr=FIT_LR)
    policy.set_training_mode(True)
    o_all = torch.as_tensor(obs)
    y_all = torch.as_tensor(labels)
    for _ in range(int(epochs)):
        order = torch.as_tensor(rng.permutation(len(obs)))
        for i in range(0, len(obs), FIT_BATCH):
            idx = order[i:i + FIT_BATCH]
            pred = mean_actions(policy, o_all[idx].to(policy.device))
            loss = ((pred - y_all[idx].to(policy.device)) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            optimizer.step()
    policy.set_training_mode(False)
    return optimizer


def dagger(model, venv, env, teacher, steps: int, iterations: int, epochs: int,
           seed: int = 0, report=print) -> dict:
    """DAgger (see the module docstring) on ``model``'s actor: ``steps`` SB3 timesteps of
    rollouts in ``venv`` (the run's ``VecNormalize``; ``env`` the slung_env SB3 vector env
    under it) in ``iterations`` rounds, ``epochs`` fitting passes per round. Returns the
    record (per round: beta, samples, the student's error on the round's new observations
    before fitting on them, episodes ended and their mean length; wall time)."""
    import torch

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    policy = model.policy
    low = np.asarray(model.action_space.low, dtype=np.float32)
    high = np.asarray(model.action_space.high, dtype=np.float32)
    system = system_of_sub_env(env)                      # sub-env -> its system
    first = np.flatnonzero(np.diff(system, prepend=-1))  # each system's first sub-env
    per_round = max(1, int(steps) // int(iterations) // venv.num_envs)
    raw_obs, labels, rounds = [], [], []
    optimizer = None
    venv.reset()
    for it in range(int(iterations)):
        beta = 0.5 ** it
        o_round, y_round = [], []
        ended, lengths = 0, []
        for _ in range(per_round):
            raw = venv.get_original_obs()
            y = teacher_labels(teacher, env, low, high)
            o_round.append(np.asarray(raw, dtype=np.float32).copy())
            y_round.append(y)
            if beta >= 1.0:
                act = y
            else:
                with torch.no_grad():
                    o = torch.as_tensor(venv.normalize_obs(raw), device=policy.device)
                    act = np.clip(mean_actions(policy, o).cpu().numpy(), low, high)
                if beta > 0.0:
                    use = (rng.random(env.num_systems) < beta)[system]
                    act = np.where(use[:, None], y, act)
            _, _, dones, infos = venv.step(act)
            for i in first[dones[first]]:
                ended += 1
                ep = infos[i].get("episode")
                if ep is not None:
                    lengths.append(ep["l"])
        o_new, y_new = np.concatenate(o_round), np.concatenate(y_round)
        err_new = action_error(policy, venv.normalize_obs(o_new).astype(np.float32), y_new)
        raw_obs.append(o_new)
        labels.append(y_new)
        o_all = venv.normalize_obs(np.concatenate(raw_obs)).astype(np.float32)
        y_all = np.concatenate(labels)
        optimizer = fit_actor(policy, o_all, y_all, epochs, rng, optimizer)
        err_fit = action_error(policy, o_all, y_all)
        row = {"round": it, "beta": beta, "samples": int(len(o_new)),
               "aggregate": int(len(o_all)), "error_new_before_fit": round(err_new, 6),
               "error_aggregate_after_fit": round(err_fit, 6), "episodes_ended": ended,
               "mean_episode_steps": round(float(np.mean(lengths)), 1) if lengths else None,
               "wall_s": round(time.perf_counter() - t0, 1)}
        rounds.append(row)
        report(f"DAgger round {it}: beta {beta:.3f}, {len(o_new)} new samples "
               f"({len(o_all)} in all), student error on them {err_new:.4f} -> aggregate "
               f"{err_fit:.4f} after the fit; {ended} episodes ended"
               + (f" (mean {row['mean_episode_steps']} steps)" if lengths else "")
               + f"  [{row['wall_s']} s]", flush=True)
    venv.reset()                                          # PPO starts from fresh episodes
    return {"rounds": rounds, "timesteps": int(per_round * iterations * venv.num_envs),
            "wall_s": round(time.perf_counter() - t0, 1)}


def make_residual_venv(env, teacher, scale: float):
    """``env`` (the slung_env SB3 vector env) as a ``VecEnvWrapper`` whose actions are
    residuals: it steps ``clip(teacher + scale x action)`` (the teacher's action for the
    current state, clipped to the box, in the sub-env layout)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class ResidualVecEnv(VecEnvWrapper):
        def __init__(self):
            super().__init__(env)
            self.low = np.asarray(env.action_space.low, dtype=np.float32)
            self.high = np.asarray(env.action_space.high, dtype=np.float32)

        def reset(self):
            return self.venv.reset()

        def step_async(self, actions):
            base = teacher_labels(teacher, env, self.low, self.high)
            a = np.clip(base + np.float32(scale) * np.asarray(actions, dtype=np.float32),
                        self.low, self.high)
            self.venv.step_async(a)

        def step_wait(self):
            return self.venv.step_wait()

    return ResidualVecEnv()


def zero_action_head(policy) -> None:
    """Set the action head's weights and bias to 0: the mean action is 0 everywhere (a
    residual policy then starts as its teacher)."""
    import torch

    with torch.no_grad():
        policy.action_net.weight.zero_()
        policy.action_net.bias.zero_()


def make_frozen_actor_callback(warmup: int, on_release=None):
    """An SB3 callback that keeps ``model``'s actor (``actor_parameters`` and ``log_std``)
    frozen for the first ``warmup`` timesteps of ``learn`` (only the critic learns), then
    releases it before the next rollout and calls ``on_release()``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class FrozenActor(BaseCallback):
        def __init__(self):
            super().__init__()
            self.frozen = []

        def _params(self):
            p = self.model.policy
            return actor_parameters(p) + ([p.log_std] if hasattr(p, "log_std") else [])

        def _on_training_start(self):
            if warmup > 0 and self.num_timesteps < warmup:
                self.frozen = [q for q in self._params() if q.requires_grad]
                for q in self.frozen:
                    q.requires_grad_(False)
                print(f"value warm-up: the actor is frozen for the first {warmup} timesteps",
                      flush=True)

        def _on_step(self):
            return True

        def _on_rollout_start(self):     # after the update of the last warm-up rollout
            if self.frozen and self.num_timesteps >= warmup:
                self._release()

        def _release(self):
            for q in self.frozen:
                q.requires_grad_(True)
            self.frozen = []
            print(f"value warm-up done at {self.num_timesteps} timesteps: PPO trains the "
                  "actor too", flush=True)
            if on_release is not None:
                on_release()

        def _on_training_end(self):
            for q in self.frozen:
                q.requires_grad_(True)
            self.frozen = []

    return FrozenActor()


__all__ = ["TEACHERS", "action_error", "actor_parameters", "dagger", "fit_actor",
           "make_frozen_actor_callback", "make_residual_venv", "make_teacher", "mean_actions",
           "system_of_sub_env", "teacher_labels", "teachers_for", "zero_action_head"]
