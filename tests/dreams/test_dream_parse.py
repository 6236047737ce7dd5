"""The dream-frame parser on constructed images: exact cells, exact blocked sets, each reject reason."""

import cv2
import numpy as np
import pytest

from pixelpilot.dreams.parse import (
    REASONS,
    colour_masks,
    count_reasons,
    parse_batch,
    parse_frame,
    parse_frames,
    pixel_to_cell,
)
from pixelpilot.worlds.navigation.layout import (
    AGENT_RGB,
    GOAL_RGB,
    OBSTACLE_RGB,
    WorldSpec,
    frame_chw,
    generate_layout,
    shortest_path,
)

SMALL = WorldSpec(size=24, grid=12)   # 2 px per cell, markers fill their cell
BIG = WorldSpec(size=84, grid=12)     # 7 px per cell, markers inset by 1 px
ODD = WorldSpec(size=40, grid=12)     # 3 px per cell and a 2 px black border


def blank(spec):
    return np.zeros((spec.size, spec.size, 3), np.uint8)


def paint_cell(img, spec, cell, rgb, inset=None):
    y0, x0, y1, x1 = spec.cell_box(*cell, spec.inset if inset is None else inset)
    img[y0:y1 + 1, x0:x1 + 1] = rgb


def chw(img_hwc):
    return np.ascontiguousarray(img_hwc.transpose(2, 0, 1))


@pytest.mark.parametrize("spec", [SMALL, BIG, ODD], ids=["24px", "84px", "40px-border"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_generated_frames_round_trip(spec, seed):
    layout = generate_layout(seed, spec)
    res = parse_frame(frame_chw(layout, spec), spec)
    assert res.reason == "ok"
    assert res.layout.start == layout.start and res.layout.goal == layout.goal
    np.testing.assert_array_equal(res.layout.blocked, layout.blocked)
    np.testing.assert_array_equal(res.layout.obstacle_mask, layout.obstacle_mask)
    assert res.layout.meta["shortest_path"] == shortest_path(layout.blocked, layout.start, layout.goal)
    assert res.layout.source == "dream"


def test_missing_goal_and_missing_agent():
    layout = generate_layout(7, BIG)
    frame = frame_chw(layout, BIG)
    no_goal = frame.copy()
    no_goal[1][frame[1] == 255] = 0  # erase green
    assert parse_frame(no_goal, BIG).reason == "no_goal"
    no_agent = frame.copy()
    no_agent[2][frame[2] == 255] = 0
    assert parse_frame(no_agent, BIG).reason == "no_agent"
    assert parse_frame(np.zeros_like(frame), BIG).reason == "no_agent"  # agent is checked first


def test_agent_on_obstacle_is_overlap():
    # 84 px: the agent marker is inset by 1 px, so the obstacle's red still shows round it.
    img = blank(BIG)
    paint_cell(img, BIG, (5, 5), OBSTACLE_RGB, inset=0)
    paint_cell(img, BIG, (5, 5), AGENT_RGB)
    paint_cell(img, BIG, (0, 0), GOAL_RGB)
    assert parse_frame(chw(img), BIG).reason == "overlap"
    # and on the goal's cell
    img = blank(BIG)
    paint_cell(img, BIG, (2, 3), OBSTACLE_RGB, inset=0)
    paint_cell(img, BIG, (2, 3), GOAL_RGB)
    paint_cell(img, BIG, (9, 9), AGENT_RGB)
    assert parse_frame(chw(img), BIG).reason == "overlap"


def test_agent_and_goal_in_one_cell_is_overlap():
    img = blank(BIG)
    y0, x0, y1, x1 = BIG.cell_box(4, 4, 1)
    img[y0:y1 + 1, x0:x0 + 3] = AGENT_RGB   # left half blue
    img[y0:y1 + 1, x0 + 3:x1 + 1] = GOAL_RGB  # right 2 columns green (10 px)
    assert parse_frame(chw(img), BIG, min_blob_pixels=5).reason == "overlap"


def test_walled_in_goal_is_unreachable_and_min_distance():
    img = blank(SMALL)
    for cell in [(0, 1), (1, 0), (1, 1)]:
        paint_cell(img, SMALL, cell, OBSTACLE_RGB)
    paint_cell(img, SMALL, (0, 0), GOAL_RGB)
    paint_cell(img, SMALL, (6, 6), AGENT_RGB)
    assert parse_frame(chw(img), SMALL).reason == "unreachable"
    img = blank(SMALL)
    paint_cell(img, SMALL, (3, 3), AGENT_RGB)
    paint_cell(img, SMALL, (3, 5), GOAL_RGB)
    assert parse_frame(chw(img), SMALL).reason == "ok"
    assert parse_frame(chw(img), SMALL, min_distance=2).reason == "ok"
    assert parse_frame(chw(img), SMALL, min_distance=3).reason == "too_close"


def cells_touched(mask, spec):
    """Cells holding at least one pixel of ``mask``, by brute force over pixels."""
    out = np.zeros((spec.grid, spec.grid), bool)
    for y, x in zip(*np.nonzero(mask)):
        r, c = (y - spec.offset) // spec.cell, (x - spec.offset) // spec.cell
        if 0 <= r < spec.grid and 0 <= c < spec.grid and y >= spec.offset and x >= spec.offset:
            out[r, c] = True
    return out


@pytest.mark.parametrize("shape", ["circle", "diagonal", "ring"])
def test_odd_obstacle_shapes_block_the_cells_they_touch(shape):
    img = blank(BIG)
    if shape == "circle":
        cv2.circle(img, (42, 42), 13, OBSTACLE_RGB, thickness=-1)
    elif shape == "diagonal":
        cv2.line(img, (10, 70), (70, 10), OBSTACLE_RGB, thickness=1)
    else:
        cv2.ellipse(img, (30, 50), (20, 9), 30, 0, 360, OBSTACLE_RGB, thickness=2)
    red = np.all(img == OBSTACLE_RGB, axis=-1)
    paint_cell(img, BIG, (0, 11), AGENT_RGB)
    paint_cell(img, BIG, (11, 0), GOAL_RGB)
    res = parse_frame(chw(img), BIG)
    assert res.reason == "ok"
    expected = cells_touched(red, BIG)
    assert expected.sum() >= 5  # the shape really spans several cells
    np.testing.assert_array_equal(res.layout.blocked, expected)
    np.testing.assert_array_equal(res.layout.obstacle_mask, red)


def test_block_fraction_needs_more_than_a_touch():
    img = blank(BIG)
    cv2.line(img, (0, 45), (83, 45), OBSTACLE_RGB, thickness=1)  # 1 px of row 6 (7 px cells)
    paint_cell(img, BIG, (0, 0), AGENT_RGB)
    paint_cell(img, BIG, (11, 11), GOAL_RGB)
    assert parse_frame(chw(img), BIG).reason == "unreachable"  # the line cuts the world in two
    res = parse_frame(chw(img), BIG, block_fraction=0.2)  # 7/49 = 0.14 of each cell is red
    assert res.reason == "ok" and not res.layout.blocked.any()


def test_noisy_off_colour_frame_still_parses():
    layout = generate_layout(11, BIG)
    frame = frame_chw(layout, BIG).astype(np.int16)
    rng = np.random.default_rng(0)
    # dim and tint the pure colours (255 -> 170..230, 0 -> 0..40) and add pixel noise
    off = np.where(frame == 255, rng.integers(170, 231, frame.shape), rng.integers(0, 41, frame.shape))
    off = np.clip(off + rng.normal(0, 8, frame.shape), 0, 255).astype(np.uint8)
    # blur the edges the way a diffusion sample does
    off = chw(cv2.GaussianBlur(off.transpose(1, 2, 0), (3, 3), 0.7))
    res = parse_frame(off, BIG)
    assert res.reason == "ok"
    assert res.layout.start == layout.start and res.layout.goal == layout.goal
    np.testing.assert_array_equal(res.layout.blocked, layout.blocked)


def test_dim_markers_parse():
    """An 84x84 world trained at 24x24 samples markers at about half brightness (INTER_AREA)."""
    img = blank(BIG)
    paint_cell(img, BIG, (2, 9), (10, 20, 110))
    paint_cell(img, BIG, (7, 1), (15, 105, 30))
    paint_cell(img, BIG, (5, 5), (120, 30, 20), inset=0)
    res = parse_frame(chw(img), BIG)
    assert res.reason == "ok" and res.layout.start == (2, 9) and res.layout.goal == (7, 1)
    assert res.layout.blocked.sum() == 1 and res.layout.blocked[5, 5]
    assert parse_frame(chw(img), BIG, min_value=128).reason == "no_agent"


def test_largest_blob_wins_and_specks_are_ignored():
    img = blank(BIG)
    paint_cell(img, BIG, (3, 3), AGENT_RGB)          # 5x5 = 25 px agent
    img[70, 10] = AGENT_RGB                           # stray blue pixel elsewhere
    img[60:62, 60:62] = AGENT_RGB                     # a 4 px blue speck
    paint_cell(img, BIG, (8, 2), GOAL_RGB)
    img[5, 80] = OBSTACLE_RGB                         # one red speck in cell (0, 11)
    res = parse_frame(chw(img), BIG)
    assert res.reason == "ok" and res.layout.start == (3, 3) and res.layout.goal == (8, 2)
    assert res.layout.meta["blobs"] == {"agent": 1, "goal": 1}  # the specks are under min_blob_pixels
    assert res.layout.blocked[0, 11] and res.layout.blocked.sum() == 1
    res = parse_frame(chw(img), BIG, min_obstacle_pixels=2)
    assert not res.layout.blocked.any()
    # a marker smaller than min_blob_pixels (default: half the 5x5 marker = 12 px) is noise
    img = blank(BIG)
    img[10:13, 10:13] = AGENT_RGB                     # 9 px
    paint_cell(img, BIG, (8, 2), GOAL_RGB)
    assert parse_frame(chw(img), BIG).reason == "no_agent"
    assert parse_frame(chw(img), BIG, min_blob_pixels=9).reason == "ok"


def test_colour_masks_thresholds():
    px = np.array([[255, 0, 0], [180, 60, 40], [70, 0, 0], [200, 0, 200], [120, 120, 120], [40, 220, 90],
                   [0, 0, 0], [60, 70, 255]], np.uint8)
    m = colour_masks(chw(px[None]))
    assert m["red"][0].tolist() == [True, True, False, False, False, False, False, False]
    assert m["green"][0].tolist() == [False, False, False, False, False, True, False, False]
    assert m["blue"][0].tolist() == [False, False, False, False, False, False, False, True]
    with pytest.raises(ValueError, match="uint8"):
        colour_masks(px.astype(np.float32))


def test_pixel_to_cell_clamps_the_border():
    assert pixel_to_cell(0.0, 0.0, ODD) == (0, 0)            # in the 2 px border
    assert pixel_to_cell(39.0, 39.0, ODD) == (11, 11)
    assert pixel_to_cell(2.0 + 3 * 5 + 1.5, 2.0 + 3 * 7, ODD) == (5, 7)


def test_parse_batch_counts_every_reason():
    ok = frame_chw(generate_layout(3, SMALL), SMALL)
    none = np.zeros_like(ok)
    no_goal = ok.copy()
    no_goal[1] = 0
    layouts, counts = parse_batch(np.stack([ok, none, no_goal, ok]), SMALL)
    assert set(counts) == set(REASONS)
    assert counts == {"ok": 2, "no_agent": 1, "no_goal": 1, "overlap": 0, "unreachable": 0, "too_close": 0}
    assert len(layouts) == 2 and all(lay is not None for lay in layouts)
    results = parse_frames(np.stack([ok, none]), SMALL)
    assert [r.reason for r in results] == ["ok", "no_agent"] and count_reasons(results)["ok"] == 1


def test_wrong_size_frame_is_refused():
    with pytest.raises(ValueError, match="24x24"):
        parse_frame(np.zeros((3, 84, 84), np.uint8), SMALL)
