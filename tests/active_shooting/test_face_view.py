"""The face view (``face_view`` kwarg): the pinhole projection, the crop, the dict observation, the
oracle crop centred on the person's face, the native batch and bad kwargs."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pixelpilot.worlds  # noqa: F401  (registers the ids)
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.worlds.active_shooting.camera import crop_around, pixel_ray, project
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv

# a MuJoCo camera looking along world +x with +z up (its -z axis is +x): columns x=(0,-1,0), y=(0,0,1), z=(-1,0,0)
LOOK_X = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def test_projection_is_a_pinhole():
    f = 100 / math.tan(math.radians(45) / 2)     # 200 px frame, fovy 45 degrees
    assert project(np.array([2.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), LOOK_X, 200, 45.0) == pytest.approx(
        (100.0, 100.0))
    # 0.1 m to the right (world -y) and 0.2 m up at 2 m depth
    u, v = project(np.array([2.0, -0.1, 1.2]), np.array([0.0, 0.0, 1.0]), LOOK_X, 200, 45.0)
    assert (u, v) == pytest.approx((100 + f * 0.1 / 2, 100 - f * 0.2 / 2))


def test_pixel_ray_is_the_inverse_of_the_projection():
    cam = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(pixel_ray((100.0, 100.0), LOOK_X, 200, 45.0), [1.0, 0.0, 0.0], atol=1e-12)
    rot = np.array([[0.6, -0.8, 0.0], [0.8, 0.6, 0.0], [0.0, 0.0, 1.0]]) @ LOOK_X    # turned about z
    for pixel in ((13.0, 170.5), (199.0, 0.0), (120.25, 64.0)):
        ray = pixel_ray(pixel, rot, 200, 45.0)
        assert np.linalg.norm(ray) == pytest.approx(1.0)
        for t in (0.5, 3.0):
            assert project(cam + t * ray, cam, rot, 200, 45.0) == pytest.approx(pixel)


def test_crop_is_the_window_around_the_centre_kept_inside_the_frame():
    frame = np.arange(3 * 10 * 12, dtype=np.int64).reshape(3, 10, 12).astype(np.uint8)
    np.testing.assert_array_equal(crop_around(frame, (6.0, 5.0), 4), frame[:, 3:7, 4:8])
    np.testing.assert_array_equal(crop_around(frame, (0.0, 0.0), 4), frame[:, 0:4, 0:4])      # corner
    np.testing.assert_array_equal(crop_around(frame, (50.0, 9.5), 4), frame[:, 6:10, 8:12])   # past the edge


@pytest.fixture(scope="module")
def fv_env():
    e = ActiveShootingEnv(size=32, face_view=24, face_view_source=64, max_steps=20)
    yield e
    e.close()


def test_check_env_and_the_dict_space(fv_env):
    check_env(ActiveShootingEnv(size=32, face_view=24, face_view_source=64, max_steps=20), skip_render_check=True)
    assert fv_env.observation_space == gym.spaces.Dict({
        "frame": gym.spaces.Box(0, 255, (3, 32, 32), np.uint8), "face": gym.spaces.Box(0, 255, (3, 24, 24), np.uint8)})
    off = ActiveShootingEnv(size=32)
    assert off.observation_space == gym.spaces.Box(0, 255, (3, 32, 32), np.uint8)   # off by default
    off.close()


def test_the_face_view_is_cut_around_the_target_persons_face(fv_env):
    """Segmentation render: the pixel the crop is centred on shows the episode's person, and the
    crop and the frame are the full render's window and its area-averaged resize."""
    import cv2

    world = fv_env.world
    seg = world.open_renderer()
    seg.enable_segmentation_rendering()
    centred = 0
    for seed in range(6):
        obs, info = fv_env.reset(seed=seed)
        for a in (0, 3, 6, 2):   # off the start pose
            obs, *_ = fv_env.step(a)
        slot = fv_env._slot
        u, v = world.face_pixel(slot)
        seg.update_scene(slot.data, camera=world.cam_id, scene_option=world.option)
        ids = seg.render()[..., 0]
        geom = ids[int(v), int(u)]
        person = world.model.body(f"person_{slot.person}").id
        assert geom >= 0 and world.model.geom_bodyid[geom] == person, (seed, u, v)
        full = world.frame(fv_env._renderer, slot)
        np.testing.assert_array_equal(obs["face"], crop_around(full, (u, v), 24))
        small = cv2.resize(full.transpose(1, 2, 0), (32, 32), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)
        np.testing.assert_array_equal(obs["frame"], small)
        centred += 12 <= u <= 52 and 12 <= v <= 52   # away from the edges the face is the crop's centre
    seg.close()
    assert centred >= 4


def test_native_batch_matches_sync_with_the_face_view():
    kwargs = {"size": 32, "max_steps": 10, "face_view": 16, "face_view_source": 48}
    native = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          **kwargs)
    sync = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="sync", **kwargs)
    a, b = native.reset(seed=3)[0], sync.reset(seed=3)[0]
    for key in ("frame", "face"):
        np.testing.assert_array_equal(a[key], b[key])
    rng = np.random.default_rng(1)
    for t in range(25):
        acts = rng.integers(0, 9, size=2)
        x, y = native.step(acts), sync.step(acts)
        for key in ("frame", "face"):
            np.testing.assert_array_equal(x[0][key], y[0][key], err_msg=f"step {t}, {key}")
        np.testing.assert_array_equal(x[1], y[1])
    assert native.render().shape == (2, 32, 32, 3)
    native.close()
    sync.close()


def test_jitter_moves_the_training_crop_a_few_pixels_around_the_face():
    env = ActiveShootingEnv(size=32, face_view=24, face_view_source=64, face_view_jitter=3)
    seen = set()
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        for a in (0, 3, 8, 8, 2):
            full, (u, v) = env.world.frame(env._renderer, env._slot), env.world.face_pixel(env._slot)
            shifts = [(du, dv) for du in range(-3, 4) for dv in range(-3, 4)
                      if np.array_equal(obs["face"], crop_around(full, (u + du, v + dv), 24))]
            assert shifts, (seed, a)            # some offset within +-3 px per axis made this crop
            seen.add(shifts[0])
            obs, *_ = env.step(a)
    assert len(seen) > 3                        # not one fixed offset
    env.close()


@pytest.mark.parametrize("kwargs", [
    {"face_view": 300},                                  # larger than its source frame
    {"face_view": 4},                                    # too small to show a face
    {"size": 96, "face_view": 32, "face_view_source": 84},   # source smaller than the frame
    {"face_view": 1.5},
    {"face_view": 64, "face_view_jitter": 60},           # more than a quarter of the source
])
def test_bad_face_view_kwargs_are_one_line(kwargs):
    with pytest.raises(PixelpilotError) as err:
        ActiveShootingEnv(**kwargs)
    msg = str(err.value)
    assert msg.startswith("ActiveShooting-v0 argument face_view") and "\n" not in msg and "use" in msg


def test_camera_off_blank_is_the_dict_and_render_still_draws():
    e = ActiveShootingEnv(size=32, face_view=16, face_view_source=48, max_steps=5)
    e.camera_on = False
    obs, _ = e.reset(seed=0)
    assert set(obs) == {"frame", "face"} and not obs["face"].any() and obs["face"].shape == (3, 16, 16)
    assert e.render().shape == (32, 32, 3) and e.render().any()
    e.close()
