"""Hand-made vehicles with a known zone, shared by the illumination tests."""

from __future__ import annotations

import numpy as np

from pixelpilot.worlds.illumination.dataset import VehicleImages


def zone_vehicle(n_settings: int = 20, zone=range(10, 15), captures: int = 2, size: int = 8,
                 name: str = "handmade") -> VehicleImages:
    """Settings in ``zone`` show a half-white image (luminance 0.5), the others a black one.

    With ``ZONE_QUALITY`` (q = L - 0.49) exactly the ``zone`` settings are in the zone.
    """
    images = np.zeros((n_settings, captures, 3, size, size), np.uint8)
    for i in zone:
        images[i, :, :, : size // 2, :] = 255
    # a faint per-setting, per-capture mark so that frames can be told apart in equality tests
    for i in range(n_settings):
        for k in range(captures):
            images[i, k, 0, -1, -1] = (7 * i + k) % 200
    lamps = np.stack([np.arange(n_settings) * 10, np.arange(n_settings) * 10], 1)
    return VehicleImages(name, lamps, lamps.mean(1).astype(float), images)


# q = 0 * E + 1 * L_w - 0.49 with a flat weight (sigma huge): in the zone iff luminance >= 0.49
ZONE_QUALITY = {"w1": 0.0, "w2": 1.0, "c": -0.49, "sigma": 1e9}
