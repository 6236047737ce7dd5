import pytest

from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv

SMALL = {"size": 32}


@pytest.fixture(scope="module")
def env():
    """A small train-split env shared by a module's tests (compiling the city takes ~0.3 s)."""
    e = ActiveShootingEnv(**SMALL)
    yield e
    e.close()
