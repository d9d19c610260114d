"""The env adapters over the one batched task core: PettingZoo (``parallel_env``),
Gymnasium (``gym_env``, ``registration``), batched vector envs for Stable-Baselines3 and
Gymnasium (``vector``) and their spaces (``spaces``). Thin: they turn a ``Task``'s buffers
into an API's return values."""
