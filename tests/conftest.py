import os

import pytest

from slung_env.tasks import register_task

register_task("hover_random_target", "tests.tasks.random_target:RandomTargetHover")


@pytest.fixture(autouse=True, scope="session")
def _sb3_logs_in_a_session_folder(tmp_path_factory):
    """Stable-Baselines3 writes the logs of a ``learn()`` without a log folder to a new
    ``SB3-<time>`` folder in the system's temp directory; the suite's go to its own."""
    if "SB3_LOGDIR" not in os.environ:
        os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3_logs"))
    yield
