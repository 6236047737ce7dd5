"""The face refiner behind the detector (pixelpilot.tasks.active_shooting.face_refiner)."""

import numpy as np
import pytest

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.tasks.active_shooting.face_refiner import (RefinerConfig, crop_offset, load_refiner, refine,
                                                           refiner_finished, render_refiner_crops, train_refiner)
from pixelpilot.worlds.active_shooting.camera import crop_around
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv

KW = {"size": 48, "face_view": 24, "face_view_source": 96}


def test_crop_offset_is_the_true_centre_from_the_middle_of_the_crop_crop_around_cuts():
    frame = np.arange(3 * 96 * 96, dtype=np.int64).reshape(3, 96, 96)
    for centre in ((40.3, 50.7), (3.0, 90.0), (95.0, 1.0)):      # inside, and pushed back at the edges
        (c0, r0), off = crop_offset((41.0, 52.0), centre, 24, 96, 96)
        np.testing.assert_array_equal(crop_around(frame, centre, 24), frame[:, r0:r0 + 24, c0:c0 + 24])
        assert off == pytest.approx((41.0 - (c0 + 12), 52.0 - (r0 + 12)))
    assert crop_offset((41.0, 52.0), (40.3, 50.7), 24, 96, 96) == ((28, 39), pytest.approx((1.0, 1.0)))


def test_crops_are_labelled_with_their_offset_from_the_face():
    cfg = RefinerConfig(side=24, max_offset=4.0, frames=6, crops_per_frame=2, seed=1)
    x, y = render_refiner_crops({**KW, "split": "train"}, cfg)
    assert x.shape == (12, 3, 24, 24) and x.dtype == np.uint8 and y.shape == (12, 2)
    assert np.abs(y).max() <= 4.0 + 0.5 + 1e-6          # the shift, plus crop_around's rounding
    assert len({tuple(r) for r in y.round(3)}) == 12     # every crop moved its own way


def test_the_refiner_learns_where_the_face_is_and_round_trips(tmp_path):
    cfg = RefinerConfig(side=24, max_offset=4.0, frames=16, crops_per_frame=4, steps=300, batch_size=32,
                        width=8, lr=3e-3)
    x, y = render_refiner_crops({**KW, "split": "train"}, cfg)
    model, losses = train_refiner(x, y, cfg, folder=tmp_path / "r")
    before = np.hypot(*y.T).mean()
    after = np.hypot(*(y - refine(model, x)).T).mean()
    assert after < 0.5 * before                          # on its own crops: the offset is readable
    loaded, cfg2, _ = load_refiner(tmp_path / "r")
    assert cfg2 == cfg and refiner_finished(tmp_path / "r", cfg)
    np.testing.assert_allclose(refine(loaded, x[:4]), refine(model, x[:4]), atol=1e-5)
    assert refine(model, x[:0]).shape == (0, 2)


@pytest.mark.parametrize("kw, message", [({"max_offset": 12.0, "side": 24}, "max_offset"),
                                         ({"steps": 0}, "steps"), ({"lr": 0.0}, "lr")])
def test_bad_refiner_settings_are_one_line(kw, message):
    with pytest.raises(PixelpilotError, match=message):
        RefinerConfig(**kw).validate()


def test_a_damaged_refiner_folder_is_one_line(tmp_path):
    (tmp_path / "refiner.json").write_text('{"config": {"side": "x"}}')
    (tmp_path / "refiner.safetensors").write_bytes(b"no")
    with pytest.raises(PixelpilotError, match="face refiner"):
        load_refiner(tmp_path)
    assert not refiner_finished(tmp_path, RefinerConfig())


def test_damaged_refiner_weights_are_one_line(tmp_path):
    import json
    from dataclasses import asdict

    (tmp_path / "refiner.json").write_text(json.dumps({"config": asdict(RefinerConfig())}))
    (tmp_path / "refiner.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(PixelpilotError, match="does not load"):
        load_refiner(tmp_path)
