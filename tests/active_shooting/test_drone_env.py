"""ActiveShooting-v0: spaces, exact rewards of eq. 4 on hand-placed poses, the eq. 2-3 choices,
termination, the split, seeding, the native batch and kwarg errors."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pixelpilot.worlds  # noqa: F401  (registers the ids)
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.metrics import METRICS_KEY, InfoMetric
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv
from pixelpilot.worlds.active_shooting.kinematics import STAY, face_in_frame
from pixelpilot.worlds.active_shooting.people import PEOPLE, PEOPLE_BY_NAME, TEST_PEOPLE, TRAIN_PEOPLE

FORWARD, BACKWARD, LEFT, RIGHT, UP, DOWN, ROT_L, ROT_R = range(8)
# ana lives on the north pavement; heading -pi/2 faces the street (open space in front of her).
FACING_STREET = {"person": "ana", "person_yaw": -math.pi / 2}


def test_check_env_through_gym_make():
    env = gym.make("pixelpilot/ActiveShooting-v0", size=32, max_steps=20)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space == gym.spaces.Box(0, 255, (3, 32, 32), np.uint8)
    assert env.action_space == gym.spaces.Discrete(9)
    env.close()


def test_declared_metrics():
    assert ActiveShootingEnv.metadata[METRICS_KEY] == (
        InfoMetric("distance_error", "mean_distance_error", "final", higher_is_better=False),
        InfoMetric("angle_error", "mean_angle_error", "final", higher_is_better=False),
        InfoMetric("is_success", "success_rate", "any", role="success"),
        InfoMetric("collision", "collision_rate", "any", role="failure", higher_is_better=False))


def test_walking_toward_the_shot_earns_eq4_rewards(env):
    # Start 0.45 m behind fp on the face normal, pointing at the face: forward steps of 0.3 m/s x 0.3 s.
    _, info = env.reset(seed=0, options={**FACING_STREET, "offset": (0.45, 0.0, 0.0)})
    assert info["distance_error"] == pytest.approx(0.45, abs=1e-9)
    assert info["angle_error"] == pytest.approx(0.0, abs=1e-6)
    rewards, infos = [], []
    for a in (FORWARD, FORWARD, FORWARD, FORWARD, STAY, STAY):
        _, r, term, trunc, i = env.step(a)
        assert not term and not trunc
        rewards.append(r)
        infos.append(i)
    # d = 0.36, 0.27, 0.18 (1 - d); 0.09 < d1 (1 - d + r_p); then stay there (1 - d + r_p + r_s)
    np.testing.assert_allclose(rewards, [0.64, 0.73, 0.82, 10.91, 100.91, 100.91], atol=1e-9)
    assert [i["in_zone"] for i in infos] == [False, False, False, True, True, True]
    assert infos[4]["reward_stay"] == 90.0 and infos[4]["reward_proximity"] == 10.0
    for r, i in zip(rewards, infos):
        terms = ("reward_distance", "reward_proximity", "reward_stay", "reward_penalty")
        assert r == pytest.approx(sum(i[k] for k in terms))
    assert not any(i["is_success"] for i in infos)  # success is judged at the episode's end


def test_walking_away_ends_past_d2_with_minus_r_n(env):
    env.reset(seed=0, options={**FACING_STREET, "offset": (0.45, 0.0, 0.0)})
    rewards = []
    while True:
        _, r, term, trunc, info = env.step(BACKWARD)
        rewards.append(r)
        if term or trunc:
            break
    # d = 0.54 ... 1.08 (7 steps of 1 - d), then 1.17 > d2 = 1.13: -r_n, terminated
    assert term and not trunc and len(rewards) == 8
    np.testing.assert_allclose(rewards, [0.46, 0.37, 0.28, 0.19, 0.10, 0.01, -0.08, -100.0], atol=1e-9)
    assert sum(rewards) == pytest.approx(-98.67)
    assert info["distance_error"] == pytest.approx(1.17) and info["reward_penalty"] == -100.0
    assert not info["collision"] and info["face_in_frame"]


def test_success_is_holding_the_shot_at_the_step_limit():
    env = ActiveShootingEnv(size=32, max_steps=3)
    _, info = env.reset(seed=0, options={**FACING_STREET, "offset": (0.0, 0.0, 0.0)})
    assert info["distance_error"] == pytest.approx(0.0, abs=1e-9)
    out = [env.step(STAY) for _ in range(3)]
    assert [o[1] for o in out] == pytest.approx([101.0, 101.0, 101.0])
    assert [o[3] for o in out] == [False, False, True] and not any(o[2] for o in out)
    assert [o[4]["is_success"] for o in out] == [False, False, True]
    env.close()


def test_angle_error_is_between_look_direction_and_the_direction_to_the_face(env):
    # eq. 3 with td = face - camera: 0.3 m beside fp but pointing at the face -> theta = 0, d = 0.3
    _, info = env.reset(seed=0, options={**FACING_STREET, "offset": (0.0, 0.3, 0.0)})
    assert info["distance_error"] == pytest.approx(0.3, abs=1e-9)
    assert info["angle_error"] == pytest.approx(0.0, abs=1e-6)
    # same place looking along minus the face normal (parallel to the frontal axis): atan(0.3 / 1.5)
    normal = env.ground_truth().normal
    yaw = math.atan2(-normal[1], -normal[0])
    _, info = env.reset(seed=0, options={**FACING_STREET, "offset": (0.0, 0.3, 0.0), "yaw": yaw})
    assert info["angle_error"] == pytest.approx(math.atan(0.3 / 1.5), abs=1e-6)
    # fp is shot_distance in front of the face along the face normal, at face height
    gt = env.ground_truth()
    np.testing.assert_allclose(gt.target, gt.face + 1.5 * gt.normal, atol=1e-12)
    np.testing.assert_allclose(gt.normal, [0.0, -1.0, 0.0], atol=1e-9)  # person_yaw -pi/2 faces -y


def test_rotating_away_loses_the_face_after_eight_3_degree_turns(env):
    env.reset(seed=0, options={**FACING_STREET, "offset": (0.0, 0.0, 0.0)})
    angles = []
    for _ in range(8):
        _, r, term, _, info = env.step(ROT_L)
        angles.append(info["angle_error"])
    np.testing.assert_allclose(angles, np.radians(3.0) * np.arange(1, 9), atol=1e-9)
    assert term and r == -100.0 and angles[-1] > 0.4  # 24 deg > theta2 = 0.4 rad (22.9 deg)


def test_face_in_frame_edges():
    pos = np.zeros(3)
    half = math.radians(45.0) / 2
    assert face_in_frame(pos, 0.0, np.array([1.0, math.tan(half) - 1e-3, 0.0]), 45.0)
    assert not face_in_frame(pos, 0.0, np.array([1.0, math.tan(half) + 1e-3, 0.0]), 45.0)
    assert not face_in_frame(pos, 0.0, np.array([1.0, 0.0, math.tan(half) + 1e-3]), 45.0)
    assert not face_in_frame(pos, math.pi, np.array([1.0, 0.0, 0.0]), 45.0)  # behind the camera


def test_flying_into_the_face_is_a_collision():
    env = ActiveShootingEnv(size=32, shot_distance=0.5, start_box=(0.0, 0.0, 0.0))
    env.reset(seed=0, options={**FACING_STREET, "offset": (0.0, 0.0, 0.0)})
    out = [env.step(FORWARD) for _ in range(4)]
    # face at 0.41, 0.32, 0.23 m: clear of the 0.2 m sphere (nose 1.5 cm); at 0.14 m it hits the head
    assert [o[4]["collision"] for o in out] == [False, False, False, True]
    assert [o[2] for o in out] == [False, False, False, True]
    assert out[3][1] == -100.0 and out[3][4]["distance_error"] == pytest.approx(0.36)
    env.close()


def test_the_face_shows_where_the_person_looks(env):
    """From fp the frame centre is the (fair) face; from behind the head it is the (brown) hair."""
    front, _ = env.reset(seed=0, options={**FACING_STREET, "offset": (0.0, 0.0, 0.0)})
    back, _ = env.reset(seed=0, options={**FACING_STREET, "offset": (-3.2, 0.0, 0.0)})
    c = env.settings.size // 2
    f = front[:, c - 1:c + 1, c - 1:c + 1].reshape(3, -1).mean(axis=1)
    b = back[:, c - 1:c + 1, c - 1:c + 1].reshape(3, -1).mean(axis=1)
    assert f.mean() > b.mean() + 60, (f, b)
    assert f[0] > f[1] > f[2] and b[0] > b[2]  # skin and brown hair are both red > blue


def test_start_poses_are_in_front_of_the_face_and_clear(env):
    ds = []
    for k in range(150):
        _, info = env.reset(seed=k)
        gt = env.ground_truth()
        ds.append(info["distance_error"])
        assert info["distance_error"] < 1.13 - 0.05 + 1e-9 and info["angle_error"] < 0.4
        assert info["face_in_frame"] and not info["collision"]
        assert (gt.position - gt.face) @ gt.normal > 0.6   # in front of the face
        assert env.world.min_distance(env._slot.data, gt.position, 0.3) >= 0.05
    # start offsets uniform in +-0.8 m x +-0.8 m (x +-0.15 m): mean distance ~0.62 (paper's stay: 0.60)
    assert 0.55 < np.mean(ds) < 0.69


def test_split_is_disjoint_and_fixed():
    assert len(TRAIN_PEOPLE) == 10 and len(TEST_PEOPLE) == 4
    assert not set(TRAIN_PEOPLE) & set(TEST_PEOPLE)
    assert set(TRAIN_PEOPLE) | set(TEST_PEOPLE) == set(PEOPLE_BY_NAME) and len(PEOPLE) == 14
    looks = {(p.height, p.build, p.skin, p.hair, p.hair_style, p.top, p.bottom) for p in PEOPLE}
    assert len(looks) == 14  # 14 distinct people
    assert len({p.home for p in PEOPLE}) == 14


def test_test_split_draws_only_test_people():
    env = ActiveShootingEnv(size=32, split="test")
    assert set(env.world.person_mocap) == set(TEST_PEOPLE)  # train people are not even in the scene
    seen = {env.reset(seed=k)[1]["person"] for k in range(40)}
    assert seen == set(TEST_PEOPLE)
    env.close()
    env = ActiveShootingEnv(size=32, people=["kofi", "ben"])
    assert {env.reset(seed=k)[1]["person"] for k in range(20)} == {"kofi", "ben"}
    env.close()


def test_same_seed_same_frames_and_people_turn_between_episodes():
    a, b = ActiveShootingEnv(size=32), ActiveShootingEnv(size=32)
    rng = np.random.default_rng(3)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    np.testing.assert_array_equal(oa, ob)
    for t in range(25):
        act = int(rng.integers(9))
        xa, xb = a.step(act), b.step(act)
        np.testing.assert_array_equal(xa[0], xb[0], err_msg=f"step {t}")
        assert xa[1:4] == xb[1:4]
        if xa[2] or xa[3]:
            a.reset()
            b.reset()
    assert not np.array_equal(a.reset(seed=8)[0], b.reset(seed=9)[0])
    normals = {tuple(np.round(a.reset(seed=k, options={"person": "ana"}) and a.ground_truth().normal, 6))
               for k in range(5)}
    assert len(normals) == 5  # a new heading every episode
    a.close()
    b.close()


@pytest.mark.parametrize("jitter", [0.0, 0.1])
def test_native_batch_matches_sync_vector_env(jitter):
    # with person_scale_jitter the batch's envs share one model that each holds its own person's size
    kwargs = {"size": 32, "max_steps": 15, "person_scale_jitter": jitter}
    native = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="vector_entry_point",
                          **kwargs)
    sync = gym.make_vec("pixelpilot/ActiveShooting-v0", num_envs=2, vectorization_mode="sync", **kwargs)
    np.testing.assert_array_equal(native.reset(seed=11)[0], sync.reset(seed=11)[0])
    rng = np.random.default_rng(0)
    ends = 0
    for t in range(40):
        acts = rng.integers(0, 9, size=2)
        x, y = native.step(acts), sync.step(acts)
        for i in range(4):
            np.testing.assert_array_equal(x[i], y[i], err_msg=f"step {t}, output {i}")
        for key in ("distance_error", "is_success", "collision", "person"):
            assert list(x[4][key]) == list(y[4][key]), (t, key)
        ends += int((x[2] | x[3]).sum())
    assert ends >= 2  # autoreset was exercised
    assert native.metadata[METRICS_KEY] == ActiveShootingEnv.metadata[METRICS_KEY]
    native.close()
    sync.close()


@pytest.mark.parametrize("kwargs, key", [
    ({"people": ["zed"]}, "people"),
    ({"size": 0}, "size"),
    ({"split": "val"}, "split"),
    ({"sise": 84}, "sise"),
    ({"train_people": ["ana"], "test_people": ["ana"]}, "train_people"),
    ({"start_box": [1.3, 0.8, 0.1]}, "start_box"),
    ({"person_scale_jitter": 0.5}, "person_scale_jitter"),
    ({"person_scale_jitter": -0.1}, "person_scale_jitter"),
])
def test_bad_kwargs_name_the_kwarg_and_the_fix(kwargs, key):
    with pytest.raises(PixelpilotError) as err:
        gym.make("pixelpilot/ActiveShooting-v0", **kwargs)
    msg = str(err.value)
    assert msg.startswith("ActiveShooting-v0 ") and "\n" not in msg
    assert f"argument {key}=" in msg or f"no argument '{key}'" in msg
    assert any(w in msg for w in ("use", "choose", "did you mean", "give", "keep", "must"))


def test_outside_views_draw_the_quadrotor_and_the_drone_camera_never_does(env):
    # (its camera sits inside the frame with the arms outside its field of view, and group 3 is hidden)
    obs, _ = env.reset(seed=0, options={"person": "ben", "person_yaw": math.pi / 2 - 0.3})
    m = env.world.model
    mats = [m.material(n).id for n in ("drone_body", "rotor_front", "rotor_back")]
    side = env.render_overview(96, 128)
    saved = m.mat_rgba[mats].copy()
    m.mat_rgba[mats, 3] = 0.0          # make the quadrotor invisible
    try:
        np.testing.assert_array_equal(env.world.frame(env._renderer, env._slot), obs)
        assert not np.array_equal(env.render_overview(96, 128), side)
    finally:
        m.mat_rgba[mats] = saved


def test_shaping_is_potential_based_and_off_by_default():
    # the same first step forward as above (d 0.45 -> 0.36, theta 0), with phi = -10 d and gamma 0.95:
    # F = 0.95 * (-3.6) - (-4.5) = 1.08 on top of eq. 4's 0.64; reward_task keeps eq. 4's reward
    env = ActiveShootingEnv(size=32, shaping=10.0, shaping_angle=2.0)
    env.reset(seed=0, options={**FACING_STREET, "offset": (0.45, 0.0, 0.0)})
    _, r, _, _, info = env.step(FORWARD)
    assert info["reward_shaping"] == pytest.approx(1.08, abs=1e-6)
    assert info["reward_task"] == pytest.approx(0.64, abs=1e-9) and r == pytest.approx(1.72, abs=1e-6)
    # a rotation changes theta only: F = 0.95 * (-10 d - 2 theta') + 10 d, theta' = 3 deg
    _, r, _, _, info = env.step(ROT_L)
    th = math.radians(3.0)
    assert info["angle_error"] == pytest.approx(th, abs=1e-6)
    assert info["reward_shaping"] == pytest.approx(0.95 * (-3.6 - 2 * th) + 3.6, abs=1e-6)
    assert r == pytest.approx(info["reward_task"] + info["reward_shaping"])
    env.close()
    plain = ActiveShootingEnv(size=32)
    plain.reset(seed=0, options={**FACING_STREET, "offset": (0.45, 0.0, 0.0)})
    _, r, _, _, info = plain.step(FORWARD)
    assert info["reward_shaping"] == 0.0 and r == info["reward_task"] == pytest.approx(0.64, abs=1e-9)
    plain.close()
    with pytest.raises(PixelpilotError, match="ActiveShooting-v0 argument shaping=-1.0 is invalid; use a number >= 0"):
        ActiveShootingEnv(size=32, shaping=-1.0)


def test_the_camera_off_plays_the_same_episode_and_still_renders_on_demand():
    """camera_on=False (for ground-truth policies) skips the frames, not the world: same rewards,
    ends and infos, a blank observation, and render() draws the pose the camera-on env showed."""
    on, off = ActiveShootingEnv(size=32), ActiveShootingEnv(size=32)
    off.camera_on = False
    actions = np.random.default_rng(3).integers(0, 9, size=40)
    (obs_on, info_on), (obs_off, info_off) = on.reset(seed=11), off.reset(seed=11)
    assert not obs_off.any() and obs_off.shape == obs_on.shape and info_off == info_on
    assert np.array_equal(off.render(), obs_on.transpose(1, 2, 0))
    for a in actions:
        r_on, r_off = on.step(int(a)), off.step(int(a))
        assert r_on[1:] == r_off[1:] and not r_off[0].any()
        assert np.array_equal(off.render(), r_on[0].transpose(1, 2, 0))
        if r_on[2] or r_on[3]:
            break
    on.close()
    off.close()


def test_the_declared_mirror_swaps_left_and_right_and_the_errors_agree(env):
    from pixelpilot.core.symmetry import declared_action_table

    table = declared_action_table(env, "agent.symmetry_augment")
    assert table.transforms.tolist() == [0, 4]                           # the identity and the mirror only
    mirror = table.perm[1]
    assert [mirror[a] for a in (LEFT, RIGHT, ROT_L, ROT_R)] == [RIGHT, LEFT, ROT_R, ROT_L]
    assert [mirror[a] for a in (FORWARD, BACKWARD, UP, DOWN, STAY)] == [FORWARD, BACKWARD, UP, DOWN, STAY]
    # from a start pose and its mirror image across the face's normal plane, each action and its
    # mirrored action leave the same errors, and the face appears mirrored in the frame
    rng = np.random.default_rng(3)
    size = env.unwrapped.settings.render_size
    for trial in range(3):
        along, across, up = rng.uniform(-0.4, 0.4, 3) * (1.0, 1.0, 0.3)
        actions = rng.integers(0, 9, 12)
        paths = []
        for sign, acts in ((1.0, actions), (-1.0, mirror[actions])):
            _, info = env.reset(seed=trial, options={**FACING_STREET, "offset": (along, sign * across, up)})
            path = [(info["distance_error"], info["angle_error"], *env.unwrapped.world.face_pixel(env.unwrapped._slot))]
            for a in acts:
                _, _, term, _, info = env.step(int(a))
                path.append((info["distance_error"], info["angle_error"],
                             *env.unwrapped.world.face_pixel(env.unwrapped._slot)))
                if term:
                    break
            paths.append(np.array(path))
        plain, mirrored = paths
        assert plain.shape == mirrored.shape
        np.testing.assert_allclose(mirrored[:, :2], plain[:, :2], atol=1e-9)            # d, theta
        np.testing.assert_allclose(mirrored[:, 2], size - plain[:, 2], atol=1e-6)         # column mirrored
        np.testing.assert_allclose(mirrored[:, 3], plain[:, 3], atol=1e-6)                # row kept


def test_person_scale_draws_the_person_larger_about_the_feet_and_restores_the_model():
    env = ActiveShootingEnv(size=48, face_view=32, face_view_source=96)
    m = env.world.model
    nominal = m.geom_size.copy(), m.geom_pos.copy()
    opts = {**FACING_STREET, "offset": (0.0, 0.0, 0.0)}
    obs1, _ = env.reset(seed=0, options=opts)
    face1 = env.ground_truth().face
    obs2, _ = env.reset(seed=0, options={**opts, "person_scale": 1.1})
    face2 = env.ground_truth().face
    home_z = env.world.model.body("person_ana").pos[2]
    # the face site 10 % higher above the feet, and 10 % further in front of the body's axis
    assert face2[2] - home_z == pytest.approx(1.1 * (face1[2] - home_z), rel=1e-6)
    head = m.geom("ana_head").id
    assert m.geom_size[head] == pytest.approx(1.1 * nominal[0][head])
    slot_of_head = int(np.flatnonzero(env.world.obstacles == head)[0])   # the collision prefilter's bound too
    assert env.world.rbound[slot_of_head] == pytest.approx(1.1 * env.world._nominal[2][head])
    assert m.geom_rbound[head] == pytest.approx(1.1 * env.world._nominal[2][head])
    # fp is again 1.5 m in front of the (larger) face: the head fills more of the face view there
    skin = np.array(PEOPLE_BY_NAME["ana"].skin) * 255
    def skin_px(face):
        return int((np.abs(face.astype(float).transpose(1, 2, 0) - skin).max(axis=2) < 60).sum())
    assert skin_px(obs2["face"]) > 1.1 * skin_px(obs1["face"])
    boxes, i = env.world.face_boxes(env._slot, 96)
    wide2 = float(boxes[i, 2] - boxes[i, 0])
    # back at 1.0, the model is as compiled and the frame is the first one again
    obs3, _ = env.reset(seed=0, options=opts)
    boxes, i = env.world.face_boxes(env._slot, 96)
    assert wide2 == pytest.approx(1.1 * float(boxes[i, 2] - boxes[i, 0]), rel=1e-3)  # the box grows with the head
    np.testing.assert_array_equal(m.geom_size, nominal[0])
    np.testing.assert_array_equal(m.geom_pos, nominal[1])
    np.testing.assert_array_equal(obs3["face"], obs1["face"])
    env.close()


def test_person_scale_jitter_draws_sizes_per_episode_and_is_off_by_default():
    env = ActiveShootingEnv(size=32, person_scale_jitter=0.1)
    scales = [env.reset(seed=k) and env._slot.scale for k in range(30)]
    assert all(0.9 <= k <= 1.1 for k in scales) and np.std(scales) > 0.03
    env.close()
    env = ActiveShootingEnv(size=32)
    assert {env.reset(seed=k) and env._slot.scale for k in range(5)} == {1.0}
    env.close()
