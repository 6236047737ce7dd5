"""Trained tiny runs shared by the attack tests: each trains once per test session."""

import pytest
from probe_runs import probe_config

from pixelpilot.training.loop import train


@pytest.fixture(scope="session")
def image_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "image"
    train(probe_config(1), run, quiet=True)
    return run


@pytest.fixture(scope="session")
def dict_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "dict"
    train(probe_config(2), run, quiet=True)
    return run
