"""Fixtures shared by the reliability tests (the modules import their helpers from helpers.py)."""

from __future__ import annotations

import pytest

from helpers import tiny_config
from pixelpilot.training.loop import train


@pytest.fixture(scope="session")
def trained_tiny(tmp_path_factory):
    """A finished tiny CartPole run (helpers.tiny_config), trained once for the session; copy it to edit."""
    run = tmp_path_factory.mktemp("trained") / "run"
    train(tiny_config(), run, quiet=True)
    return run
