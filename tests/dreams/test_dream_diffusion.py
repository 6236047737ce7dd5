"""A tiny diffusion model: its loss falls, its samples are frames, and save/load/resume are exact."""

import numpy as np
import pytest
import torch

from pixelpilot.dreams.diffusion import (
    DiffusionConfig,
    DreamModel,
    dihedral,
    marker_pixels,
    resize_frames,
    to_unit,
)
from pixelpilot.dreams.parse import parse_frames
from pixelpilot.dreams.report import dream_grid_figure
from pixelpilot.worlds.navigation.layout import WorldSpec, frame_chw, generate_layout

TINY = WorldSpec(size=8, grid=4, obstacles=(1, 2), obstacle_cells=(1, 2), min_goal_distance=1)


@pytest.fixture(autouse=True)
def one_thread():
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)


def tiny_config(**kw):
    base = {"image_size": 8, "block_out_channels": [8, 16], "norm_num_groups": 4, "batch_size": 16,
            "learning_rate": 3e-3, "train_steps": 40, "sample_steps": 5, "sample_batch": 16, "seed": 0}
    base.update(kw)
    return DiffusionConfig(**base)


@pytest.fixture(scope="module")
def frames():
    out = []
    for seed in range(64):
        lay = generate_layout(seed, TINY)
        out.append(frame_chw(lay, TINY))
    return np.stack(out)


def test_tiny_fit_loss_decreases_and_samples_are_frames(frames):
    model = DreamModel(tiny_config(), world_size=8)
    losses = model.fit(frames)
    assert len(losses) == 40 and model.steps_done == 40 and all(np.isfinite(losses))
    first, last = np.mean(losses[:5]), np.mean(losses[-5:])
    # x0-prediction starts near E[x0^2] ~ 1 (a mostly black frame is -1 everywhere); a model that does
    # not learn stays there. 40 steps bring it well under half.
    assert first > 0.5
    assert last < 0.5 * first, (first, last)
    more = model.fit(frames, steps=10)
    assert model.steps_done == 50 and len(more) == 10
    assert np.mean(more) < first  # continued from the trained weights, not from scratch
    samples = model.sample(5, seed=3)
    assert samples.shape == (5, 3, 8, 8) and samples.dtype == np.uint8
    assert len(parse_frames(samples, TINY)) == 5


def test_untrained_model_does_not_pass_the_threshold(frames):
    """The margin above can fail: with a zero learning rate the loss stays flat."""
    model = DreamModel(tiny_config(learning_rate=1e-12), world_size=8)
    losses = model.fit(frames, steps=20)
    assert np.mean(losses[-5:]) > 0.7 * np.mean(losses[:5])


def test_save_load_same_samples_and_exact_resume(frames, tmp_path):
    model = DreamModel(tiny_config(), world_size=8)
    model.fit(frames, steps=10)
    model.save(tmp_path / "dream")
    model.save(tmp_path / "dream")  # overwriting an existing save works
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dream"]  # no temporary folders left
    loaded = DreamModel.load(tmp_path / "dream")
    assert loaded.steps_done == 10 and loaded.config == model.config
    np.testing.assert_array_equal(loaded.sample(4, seed=7), model.sample(4, seed=7))
    assert not np.array_equal(model.sample(4, seed=7), model.sample(4, seed=8))
    # resume: the same batches, noise and Adam moments -> the same losses and weights
    a, b = model.fit(frames, steps=5), loaded.fit(frames, steps=5)
    assert a == b
    for p, q in zip(model.unet.parameters(), loaded.unet.parameters()):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_world_size_is_resized_to_image_size():
    spec = WorldSpec(size=16, grid=4)  # 4 px per cell -> trained at 8x8 (2 px per cell)
    frames = np.stack([frame_chw(generate_layout(s, spec), spec) for s in range(16)])
    model = DreamModel(tiny_config(), world_size=16)
    model.fit(frames, steps=2)
    out = model.sample(3, seed=0)
    assert out.shape == (3, 3, 16, 16) and out.dtype == np.uint8
    assert model.sample(0).shape == (0, 3, 16, 16)
    # nearest-neighbour upsampling: every 2x2 block is one sampled pixel
    np.testing.assert_array_equal(out[:, :, ::2, ::2], out[:, :, 1::2, 1::2])
    with pytest.raises(ValueError, match=r"uint8 \[N, 3, 16, 16\]"):
        model.fit(frames[:, :, :8, :8])


def test_84_world_shrinks_to_the_24_world_frame():
    """Pixel-centre shrinking (the default) turns an 84x84 frame (7 px cells, 5x5 markers) into exactly
    the 24x24 frame (2 px cells, 2x2 markers) of the same layout; area averaging dims the markers."""
    big, small = WorldSpec(size=84, grid=12), WorldSpec(size=24, grid=12)
    f84 = np.stack([frame_chw(generate_layout(s, big), big) for s in range(4)])
    f24 = np.stack([frame_chw(generate_layout(s, small), small) for s in range(4)])
    model = DreamModel(DiffusionConfig(image_size=24), world_size=84)
    torch.testing.assert_close(model._prepare(f84), to_unit(f24), rtol=0, atol=0)
    area = DreamModel(DiffusionConfig(image_size=24, downscale="area"), world_size=84)._prepare(f84)
    assert float(area.max(dim=1).values.max()) == 1.0  # obstacles stay full red
    marker = f24[:, 2] == 255  # agent cells in the 24x24 frame
    assert float(area[:, 2][torch.from_numpy(marker)].max()) < 0.2  # blue ~ 130 of 255, not 255


def test_resize_frames_area_and_identity():
    x = np.zeros((1, 3, 4, 4), np.uint8)
    x[0, 0, :2, :2] = 200
    assert resize_frames(x, 4, 0) is x
    np.testing.assert_array_equal(resize_frames(x, 2, 3)[0, 0], [[200, 0], [0, 0]])  # cv2.INTER_AREA = 3


def test_dihedral_covers_the_eight_symmetries():
    x = torch.arange(9.0).reshape(1, 1, 3, 3).repeat(8, 1, 1, 1)
    y = dihedral(x, torch.arange(8))
    assert len({tuple(t.flatten().tolist()) for t in y}) == 8
    assert torch.equal(y[0], x[0]) and torch.equal(y[1, 0], torch.rot90(x[0, 0], 1))


def test_marker_pixels_picks_goal_and_agent():
    img = np.zeros((3, 2, 2), np.uint8)
    img[:, 0, 0] = (255, 0, 0)
    img[:, 0, 1] = (0, 255, 0)
    img[:, 1, 0] = (0, 0, 255)
    x = torch.from_numpy(img[None]).float() / 127.5 - 1
    assert marker_pixels(x)[0, 0].tolist() == [[0.0, 1.0], [1.0, 0.0]]


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="extra"):
        DiffusionConfig(image_sise=24)
    with pytest.raises(ValueError, match="divisible by 4"):
        DiffusionConfig(image_size=22, block_out_channels=[16, 32, 64])
    with pytest.raises(ValueError, match="norm_num_groups"):
        DiffusionConfig(block_out_channels=[12, 24])


def test_dream_grid_figure(frames, tmp_path):
    import matplotlib.image

    results = parse_frames(frames[:6], TINY)
    broken = frames[6:8].copy()
    broken[:, 2] = 0  # no agent
    results += parse_frames(broken, TINY)
    path = dream_grid_figure(frames[:4], np.concatenate([frames[:6], broken]), results, tmp_path / "grid.png",
                             columns=4)
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[1] > img.shape[0]  # two panels side by side
    wide = matplotlib.image.imread(dream_grid_figure(frames[:4], np.concatenate([frames[:6], broken]), results,
                                                     tmp_path / "grid3.png", columns=4, spec=TINY))
    assert wide.shape[1] > 1.3 * img.shape[1]  # a third panel: the parsed layouts
    with pytest.raises(ValueError, match="parse results"):
        dream_grid_figure(frames[:2], frames[:3], results[:2], tmp_path / "bad.png")
