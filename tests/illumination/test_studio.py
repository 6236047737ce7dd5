from dataclasses import replace

import numpy as np

from pixelpilot.worlds.illumination.dataset import load_vehicles, read_manifest
from pixelpilot.worlds.illumination.quality import mean_lightness
from pixelpilot.worlds.illumination.studio import VEHICLES, StudioConfig, lamp_output, render_vehicle

from conftest import TINY_LEVELS


def test_rendered_manifest_is_a_full_grid(tiny_studio):
    _, _, manifests = tiny_studio
    rows = read_manifest(manifests[0])
    assert len(rows) == len(TINY_LEVELS) ** 2 * 3
    assert {r.vehicle for r in rows} == {"white_sedan"}


def test_more_light_gives_a_brighter_image_and_captures_differ(tiny_studio):
    _, _, manifests = tiny_studio
    for v in load_vehicles(manifests):
        lowest, highest = v.images[0, 0], v.images[-1, 0]
        assert tuple(v.lamps[0]) == (0, 0) and tuple(v.lamps[-1]) == (254, 254)
        assert mean_lightness(highest) > mean_lightness(lowest) + 50
        assert not np.array_equal(v.images[-1, 0], v.images[-1, 1])  # noise and flicker


def test_cache_is_reused_and_keyed_by_scene(tiny_studio):
    cache, cfg, manifests = tiny_studio
    before = manifests[0].stat().st_mtime_ns
    assert render_vehicle("white_sedan", cfg, cache) == manifests[0]
    assert manifests[0].stat().st_mtime_ns == before
    assert not any(p.name.startswith(".tmp") for p in cache.iterdir())
    other = replace(cfg, noise_std=3.0)
    assert other.key(VEHICLES["white_sedan"]) != cfg.key(VEHICLES["white_sedan"])
    assert cfg.key(VEHICLES["white_sedan"]) != cfg.key(VEHICLES["black_suv"])


def test_dali_curves():
    np.testing.assert_allclose(lamp_output(np.array([0, 127, 254])), [0, 0.5, 1.0])
    log = lamp_output(np.array([0, 1, 254]), "logarithmic")
    np.testing.assert_allclose(log, [0.0, 0.001, 1.0], rtol=1e-6)


def test_at_least_six_distinct_vehicles():
    assert len(VEHICLES) >= 6
    assert len({v.paint for v in VEHICLES.values()}) == len(VEHICLES)
    assert StudioConfig().levels == (0, 80, 90, 100, 110, 120, 130, 140, 150, 160, 170, 180, 190, 200, 210,
                                     220, 230, 240, 250, 254)
