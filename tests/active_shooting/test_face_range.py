"""The rangefinder aimed at the face view (``face_range`` kwarg): its reading against MuJoCo's own
depth render, its cap, the dict space, the native batch, the mirror and bad kwargs."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pixelpilot.worlds  # noqa: F401  (registers the ids)
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.symmetry import declared_action_table
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv

KW = {"size": 32, "face_view": 24, "face_view_source": 64, "face_range": True}


def _depth_range(env, pixel):
    """Metres along the camera's ray through ``pixel`` from MuJoCo's depth render (z-depth at that
    pixel divided by the cosine between the ray and the camera's axis): an independent reading."""
    world, slot = env.world, env._slot
    r = world.open_renderer()
    r.enable_depth_rendering()
    r.update_scene(slot.data, camera=world.cam_id, scene_option=world.option)
    depth = r.render()
    r.close()
    s = world.s
    col, row = int(pixel[0]), int(pixel[1])
    f = (s.render_size / 2) / math.tan(math.radians(s.fovy) / 2)
    x, y = (col + 0.5 - s.render_size / 2) / f, (s.render_size / 2 - row - 0.5) / f
    return float(depth[row, col]) * math.sqrt(1 + x * x + y * y)


def test_the_range_is_how_far_the_face_is():
    env = ActiveShootingEnv(**KW, max_steps=30)
    checked = 0
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        for a in (0, 0, 3, 8, 1):
            slot = env._slot
            u, v = env.world.face_pixel(slot)
            cam = slot.data.cam_xpos[env.world.cam_id]
            assert obs["range"].shape == (1,) and obs["range"].dtype == np.float32
            # the oracle view's ray goes through the face site, on the face: the range is its distance
            assert obs["range"][0] == pytest.approx(np.linalg.norm(slot.face - cam), abs=0.01), (seed, a)
            if 2 <= u < 62 and 2 <= v < 62:   # the depth render at the face's pixel (1 px off at most)
                assert obs["range"][0] == pytest.approx(_depth_range(env, (u, v)), abs=0.05), (seed, a)
                checked += 1
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
    assert checked >= 10
    env.close()


def test_the_range_stops_at_its_maximum():
    env = ActiveShootingEnv(**KW, face_range_max=0.5)
    obs, _ = env.reset(seed=0)
    assert obs["range"][0] == pytest.approx(0.5)          # the start is ~1.5 m from the face
    assert env.observation_space["range"] == gym.spaces.Box(0.0, 0.5, (1,), np.float32)
    env.close()


def test_check_env_space_and_the_blank():
    check_env(ActiveShootingEnv(**KW, max_steps=10), skip_render_check=True)
    env = ActiveShootingEnv(**KW, max_steps=10)
    assert set(env.observation_space.spaces) == {"frame", "face", "range"}
    env.camera_on = False
    obs, _ = env.reset(seed=0)
    assert obs["range"].dtype == np.float32 and obs["range"][0] == 0.0
    env.close()
    off = ActiveShootingEnv(size=32, face_view=24, face_view_source=64)
    assert "range" not in off.observation_space.spaces    # off by default
    off.close()


def test_native_batch_matches_sync_with_the_range():
    kwargs = {**KW, "max_steps": 10}
    native = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          **kwargs)
    sync = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="sync", **kwargs)
    a, b = native.reset(seed=5)[0], sync.reset(seed=5)[0]
    np.testing.assert_array_equal(a["range"], b["range"])
    rng = np.random.default_rng(2)
    for t in range(20):
        acts = rng.integers(0, 9, size=2)
        x, y = native.step(acts), sync.step(acts)
        for key in ("frame", "face", "range"):
            np.testing.assert_array_equal(x[0][key], y[0][key], err_msg=f"step {t}, {key}")
    native.close()
    sync.close()


def test_the_mirror_leaves_the_range_as_it_is():
    """The world declares the range unchanged by its mirror: from a start pose and its mirror image
    across the face's normal plane, mirrored actions read the same ranges."""
    env = ActiveShootingEnv(**KW, max_steps=30)
    table = declared_action_table(env, "agent.symmetry_augment", "pixelpilot/ActiveShooting-v0")
    assert table.transforms.tolist() == [0, 4] and table.still == frozenset({"range"})
    mirror = table.perm[1]
    actions = np.random.default_rng(4).integers(0, 9, 10)
    readings = []
    for sign, acts in ((1.0, actions), (-1.0, mirror[actions])):
        obs, _ = env.reset(seed=1, options={"person": "ana", "person_yaw": -math.pi / 2,
                                            "offset": (0.2, sign * 0.3, 0.05)})
        seen = [obs["range"][0]]
        for a in acts:
            obs, _, term, _, _ = env.step(int(a))
            seen.append(obs["range"][0])
            if term:
                break
        readings.append(seen)
    assert len(readings[0]) == len(readings[1]) > 3
    np.testing.assert_allclose(readings[1], readings[0], atol=2e-3)
    env.close()


@pytest.mark.parametrize("kwargs, key", [
    ({"face_range": True}, "face_range"),                                   # no face view to aim with
    ({"face_view": 24, "face_view_source": 64, "face_range": "yes"}, "face_range"),
    ({**KW, "face_range_max": 0.0}, "face_range_max"),
    ({**KW, "face_range_max": True}, "face_range_max"),
])
def test_bad_range_kwargs_are_one_line(kwargs, key):
    with pytest.raises(PixelpilotError) as err:
        ActiveShootingEnv(**kwargs)
    msg = str(err.value)
    assert msg.startswith(f"ActiveShooting-v0 argument {key}=") and "\n" not in msg and "use" in msg
