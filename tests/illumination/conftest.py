"""Shared fixture: a tiny rendered studio dataset (hand-made vehicles are in illum_handmade.py)."""

from __future__ import annotations

import pytest

import pixelpilot.core.gl  # noqa: F401  (before mujoco: the offscreen GL backend)


TINY_LEVELS = (0, 80, 160, 254)


@pytest.fixture(scope="session")
def tiny_studio(tmp_path_factory):
    """Two vehicles, 4 levels per lamp (16 settings) x 3 captures at 16x16: renders in a second or two."""
    from pixelpilot.worlds.illumination.studio import StudioConfig, render_dataset

    cache = tmp_path_factory.mktemp("illum-cache")
    cfg = StudioConfig(width=16, height=16, levels=TINY_LEVELS)
    manifests, _ = render_dataset(["white_sedan", "black_suv"], cfg, cache, quiet=True)
    return cache, cfg, manifests
