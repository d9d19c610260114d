"""Gymnasium registration of ``SlungPayload-v0`` (cheap: entry points are strings, nothing
heavy is imported until ``gymnasium.make``). Run on ``import slung_env``."""

ENV_ID = "SlungPayload-v0"


def register_envs() -> None:
    """Register ``SlungPayload-v0`` with Gymnasium (idempotent). The time limit is the
    task's (``max_episode_steps=None``: no extra ``TimeLimit`` wrapper);
    ``gymnasium.make_vec(ENV_ID, num_envs=B, vectorization_mode="vector_entry_point")``
    builds the batched ``slung_env.envs.vector.SlungGymVectorEnv``."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point="slung_env.envs.gym_env:SlungGymEnv",
                 vector_entry_point="slung_env.envs.vector:SlungGymVectorEnv",
                 max_episode_steps=None)
