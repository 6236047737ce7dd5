"""The drone's face finder: its data and the detected face view (tasks/active_shooting/face_finder.py)."""

import math

import mujoco
import numpy as np
import pytest

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.perception.detector import DetectorConfig, train_detector
from pixelpilot.core import batch as B
from pixelpilot.perception.detector import predict
from pixelpilot.tasks.active_shooting.face_finder import (FACE, DetectedFaceView, DetectedFaceViews, box_centres,
                                                          pick_face, render_face_frames)
from pixelpilot.worlds.active_shooting.camera import crop_around
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv

KW = {"size": 48, "face_view": 24, "face_view_source": 96}


def test_box_centres_are_the_boxes_middles_scaled():
    np.testing.assert_allclose(box_centres(np.array([[0, 0, 4, 2], [10, 20, 12, 30]]), 2.0), [[4, 2], [22, 50]])
    assert box_centres(np.zeros((0, 4))).shape == (0, 2)


def test_pick_face_follows_the_previous_face_and_starts_at_the_middle():
    centres = np.array([[10.0, 10.0], [50.0, 52.0], [90.0, 40.0]])
    assert pick_face(centres, None, 50.0) == (50.0, 52.0)
    assert pick_face(centres, (85.0, 45.0), 50.0) == (90.0, 40.0)
    assert pick_face(np.zeros((0, 2)), (85.0, 45.0), 50.0) is None


def test_face_boxes_hold_the_persons_face_and_skip_faces_turned_away():
    env = ActiveShootingEnv(**KW)
    env.reset(seed=0, options={"person": "ana", "person_yaw": -math.pi / 2, "offset": (0.0, 0.0, 0.0)})
    slot = env._slot
    boxes, target = env.world.face_boxes(slot, 48)
    assert target >= 0
    u, v = env.world.face_pixel(slot)                       # at the source's 96 px
    x0, y0, x1, y1 = boxes[target] * 2
    assert x0 < u < x1 and y0 < v < y1
    side = x1 - x0    # at fp (1.5 m), 0.18 m: f * 0.18 / 1.5 with f = 48 / tan(22.5 deg)
    assert side == pytest.approx(48 / math.tan(math.radians(22.5)) * 0.18 / 1.5, rel=0.1)
    # the drone where it is, the person turned round: her face is no longer there to be found
    env.world._turn_people(slot.data, {"ana": math.pi / 2})
    mujoco.mj_forward(env.world.model, slot.data)
    assert env.world.face_boxes(slot, 48)[1] == -1
    env.close()


@pytest.fixture(scope="module")
def small_data():
    return render_face_frames({**KW, "split": "train"}, 24, seed=3, max_steps=12)


def test_face_frames_are_labelled_frames_of_the_agent(small_data):
    d = small_data
    assert d.images.shape == (24, 48, 48, 3) and d.images.dtype == np.uint8
    assert len(d.boxes) == len(d.labels) == len(d.targets) == 24
    assert all((lab == FACE).all() and len(lab) == len(b) for b, lab in zip(d.boxes, d.labels))
    assert sum(len(b) > 0 for b in d.boxes) >= 20         # the drone looks at its person
    assert set(d.people) <= set(ActiveShootingEnv(**KW).settings.train_people)


def test_the_face_view_needs_its_kwarg():
    with pytest.raises(PixelpilotError, match="face_view"):
        render_face_frames({"size": 48}, 4)
    with pytest.raises(PixelpilotError, match="face_view"):
        DetectedFaceView(ActiveShootingEnv(size=48), model=None)


@pytest.fixture(scope="module")
def model(small_data):
    """A real (tiny) Faster R-CNN overfit on a few frames."""
    cfg = DetectorConfig(arch="tiny", num_classes=2, min_size=48, max_size=48, iterations=60, batch_size=4,
                         lr=0.01, warmup=10, proposals=20, threshold=0.3)
    model, losses = train_detector(small_data.images, small_data.boxes, small_data.labels, cfg)
    assert np.isfinite(losses).all()
    return model


def test_the_detected_view_crops_where_the_detector_points(model):
    """The wrapper crops the source render around the detection it follows, keeps the observation
    space, and says how far the crop is from the face."""
    env = DetectedFaceView(ActiveShootingEnv(**KW, max_steps=6), model, threshold=0.3)
    assert env.observation_space == env.unwrapped.observation_space
    obs, _ = env.reset(seed=1)
    for a in (0, 3, 8):
        assert obs["face"].shape == (3, 24, 24)
        np.testing.assert_array_equal(obs["face"], crop_around(env.unwrapped.source_frame, env.centre, 24))
        obs, *_ = env.step(a)
    assert len(env.errors) == 4 and all(e >= 0 for e in env.errors)
    # nothing passes a threshold of 1: the crop stays in the middle of the frame, each miss counted
    blind = DetectedFaceView(ActiveShootingEnv(**KW, max_steps=6), model, threshold=1.0)
    obs, _ = blind.reset(seed=1)
    assert blind.centre == (48.0, 48.0) and blind.misses == 1
    np.testing.assert_array_equal(obs["face"], crop_around(blind.unwrapped.source_frame, (48.0, 48.0), 24))


def test_the_detected_view_aims_the_rangefinder_where_it_crops(model):
    """With face_range the detected view's range is read along the ray through the centre it found,
    not through the face's true place."""
    env = DetectedFaceView(ActiveShootingEnv(**KW, face_range=True, max_steps=6), model, threshold=0.3)
    base = env.unwrapped
    obs, _ = env.reset(seed=1)
    differs = 0
    for a in (0, 3, 8, 2):
        assert obs["range"][0] == pytest.approx(base.world.range_at(base._slot, env.centre), abs=1e-6)
        differs += env.centre != base.world.face_pixel(base._slot)
        obs, *_ = env.step(a)
    assert differs >= 1      # a detector's centre is not the true one
    env.close()


def test_the_batched_views_are_the_frame_by_frame_ones(model):
    """One detector pass over several envs' frames (the rollout callback) crops each env where the
    detector, run on that frame alone, points; the envs' own observations are left as they were;
    an env with its camera off keeps its view."""
    envs = [ActiveShootingEnv(**KW, max_steps=6) for _ in range(3)]
    finder = DetectedFaceViews(envs, model, threshold=0.3)
    obs = [e.reset(seed=10 + i)[0] for i, e in enumerate(envs)]
    for i in range(3):
        finder.on_reset(i, i, obs[i], {})
    for _ in range(3):
        batch = B.stack(obs)
        before, previous = batch["face"].copy(), list(finder.centres)
        seen = finder.transform([0, 1, 2], batch)
        np.testing.assert_array_equal(batch["face"], before)
        for j, e in enumerate(envs):
            b, sc, _ = predict(model, obs[j]["frame"].transpose(1, 2, 0)[None])
            alone = pick_face(box_centres(b[0][sc[0] >= 0.3], 2.0), previous[j], 48.0) or previous[j] or (48.0, 48.0)
            np.testing.assert_allclose(finder.centres[j], alone, atol=1e-3)
            np.testing.assert_array_equal(seen["face"][j], crop_around(e.source_frame, finder.centres[j], 24))
        obs = [e.step(a)[0] for e, a in zip(envs, (0, 3, 8), strict=True)]
    assert len(finder.errors) == 9
    envs[1].camera_on = False
    batch = B.stack(obs)
    seen = finder.transform([0, 1, 2], batch)
    np.testing.assert_array_equal(seen["face"][1], batch["face"][1])
    assert len(finder.errors) == 11
    for e in envs:
        e.close()


def test_a_refiner_moves_each_find_to_where_it_reads_the_face(model):
    """With a refiner the view's centre is the crop's middle plus the offset the refiner reads on the
    crop around the detector's find; the detector's own centre is still recorded."""
    from pixelpilot.tasks.active_shooting.face_refiner import RefinerConfig, build_refiner, crop_offset, refine

    refiner = build_refiner(RefinerConfig(side=24, max_offset=4.0)).eval()
    envs = [ActiveShootingEnv(**KW, max_steps=6) for _ in range(2)]
    moved = 0
    for seed in range(20, 30, 2):
        plain, refined = DetectedFaceViews(envs, model, 0.01), DetectedFaceViews(envs, model, 0.01, refiner)
        obs = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
        batch = B.stack(obs)
        plain.transform([0, 1], batch)
        seen = refined.transform([0, 1], batch)
        assert refined.detector_errors == plain.errors and refined.misses == plain.misses
        for j, e in enumerate(envs):
            found = plain.centres[j]
            (c0, r0), _ = crop_offset(found, found, 24, 96, 96)
            off = refine(refiner, crop_around(e.source_frame, found, 24)[None])[0]
            hit = bool((predict(model, obs[j]["frame"].transpose(1, 2, 0)[None])[1][0] >= 0.01).any())
            expected = (c0 + 12 + off[0], r0 + 12 + off[1]) if hit else found   # a miss holds its centre
            moved += hit
            np.testing.assert_allclose(refined.centres[j], expected, atol=1e-6)
            np.testing.assert_array_equal(seen["face"][j], crop_around(e.source_frame, refined.centres[j], 24))
    assert moved >= 3
    for e in envs:
        e.close()
