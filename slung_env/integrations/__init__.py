"""Optional integrations with other RL libraries, each behind an extra:

* ``slung_env.integrations.torchrl_env``: ``SlungTorchRLEnv``, a native batched TorchRL
  ``EnvBase`` over the task (``pip install -e ".[torchrl]"``);
* ``slung_env.integrations.rllib``: shared-policy PPO on Ray RLlib
  (``pip install -e ".[rllib]"``).

Importing this package (or ``slung_env``) imports neither library; a missing one is
reported when it is needed, by ``require``, naming the extra to install.
"""

from __future__ import annotations

import importlib


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message names the extra."""


def require(modules, extra: str, what: str):
    """Import ``modules`` (a name or a sequence of names) and return the first one, or
    raise ``MissingExtraError`` naming ``pip install -e ".[<extra>]"``."""
    names = [modules] if isinstance(modules, str) else list(modules)
    mods = []
    for name in names:
        try:
            mods.append(importlib.import_module(name))
        except ImportError as exc:
            raise MissingExtraError(
                f"{what} needs the optional dependency {name!r} ({exc}); install the "
                f"'{extra}' extra: pip install -e \".[{extra}]\"") from exc
    return mods[0]


__all__ = ["MissingExtraError", "require"]
