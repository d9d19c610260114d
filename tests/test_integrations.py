"""The optional integrations without their extras: nothing imported eagerly, and a clear
error naming the extra when one is missing (runs with or without the extras)."""

import subprocess
import sys

import pytest

from slung_env.integrations import MissingExtraError, require


def test_import_slung_env_imports_no_optional_library():
    code = ("import sys, slung_env, slung_env.integrations, slung_env.integrations.rllib; "
            "slung_env.SlungVecEnv; "
            "bad = [m for m in ('torchrl', 'tensordict', 'ray') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_require_names_the_extra():
    with pytest.raises(MissingExtraError, match=r'pip install -e "\.\[myextra\]"'):
        require("no_such_module_xyz", "myextra", "Thing")
    assert issubclass(MissingExtraError, ImportError)


@pytest.mark.parametrize("blocked", ["torchrl", "tensordict"])
def test_torchrl_env_without_the_extra(monkeypatch, blocked):
    import slung_env.integrations.torchrl_env as m

    monkeypatch.setitem(sys.modules, blocked, None)            # import now fails
    monkeypatch.setattr(m, "_MISSING", ImportError(f"No module named {blocked!r}"))
    with pytest.raises(ImportError, match=r'pip install -e "\.\[torchrl\]"'):
        m.SlungTorchRLEnv(2, n=3)


def test_rllib_without_the_extra(monkeypatch):
    import slung_env.integrations.rllib as m

    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match=r'pip install -e "\.\[rllib\]"'):
        m.ppo_config(num_env_runners=1)
