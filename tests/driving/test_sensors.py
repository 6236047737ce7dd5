"""LiDAR ranges and bird's-eye pixels, the CARLA palette, the semantic camera's classes."""

import pixelpilot.core.gl  # noqa: F401

import mujoco
import numpy as np
import pytest

from pixelpilot.worlds.driving.roads import RoadSpec, generate_road
from pixelpilot.worlds.driving.scene import SceneSpec
from pixelpilot.worlds.driving.sensors import (CLASS_ID, CLASS_NAMES, PALETTE, PREFIX_CLASS, Lidar, bev_image,
                                            geom_classes, line_pixels, lines_blocked, ray_directions, semantic_chw,
                                            semantic_rgb)
from pixelpilot.worlds.driving.world import RoadWorld, WorldSpec

BOX_XML = """<mujoco><worldbody>
  <geom name="box_target" type="box" size="0.5 0.5 0.5" pos="10 0 1"/>
  <body name="sensor" pos="0 0 1"><geom type="sphere" size="0.2"/></body>
</worldbody></mujoco>"""


def test_lidar_range_to_a_box_at_a_known_distance():
    m = mujoco.MjModel.from_xml_string(BOX_XML)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    sensor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "sensor")
    lidar = Lidar(m, ray_directions(1, 4, 0.0, 0.0), 30.0, geomgroup=(1, 1, 1, 1, 1, 1), exclude_body=sensor)
    dist, geoms = lidar.scan(d, np.array([0.0, 0.0, 1.0]), yaw=0.0)
    assert dist[0] == pytest.approx(9.5, abs=1e-9)        # the box's near face is at x = 10 - 0.5
    assert (dist[1:] == -1).all()                         # left, back, right: nothing within range
    # turned by 90 degrees the box is on the sensor's right (azimuth 270 degrees)
    dist, _ = lidar.scan(d, np.array([0.0, 0.0, 1.0]), yaw=np.pi / 2)
    assert dist[3] == pytest.approx(9.5, abs=1e-9) and (dist[:3] == -1).all()
    # beyond the range: no return
    far = Lidar(m, ray_directions(1, 4, 0.0, 0.0), 9.0, geomgroup=(1,) * 6, exclude_body=sensor)
    assert (far.scan(d, np.array([0.0, 0.0, 1.0]), 0.0)[0] == -1).all()


def test_bev_puts_a_point_where_it_is():
    img = bev_image(np.array([[9.5, 0.0], [-5.0, 10.0]]), np.array([1.0, 0.0]), size=50, half_extent=25.0)
    # 1 px per metre: 9.5 m ahead -> row floor(25 - 9.5) = 15, centre column 25; brightness 60 + 195 / 2.5
    assert img[15, 25] == int(60 + 195 * 1.0 / 2.5)
    assert img[30, 15] == 60                              # 5 m behind, 10 m to the left, on the ground
    assert (img > 0).sum() == 2


def test_palette_maps_every_class_to_carla_colours():
    expected = {"road": (128, 64, 128), "road_line": (157, 234, 50), "sidewalk": (244, 35, 232),
                "vehicle": (0, 0, 142), "pedestrian": (220, 20, 60), "building": (70, 70, 70),
                "vegetation": (107, 142, 35), "pole": (153, 153, 153), "sky": (70, 130, 180),
                "terrain": (145, 170, 100), "static": (110, 190, 160)}
    for name, rgb in expected.items():
        assert tuple(PALETTE[CLASS_ID[name]]) == rgb, name
    assert len({tuple(c) for c in PALETTE}) == len(CLASS_NAMES)   # every class its own colour
    assert set(PREFIX_CLASS.values()) <= set(CLASS_NAMES)


@pytest.fixture(scope="module")
def world():
    road = generate_road(3, RoadSpec(curves=False, junctions=False))
    w = RoadWorld(road, WorldSpec(scene=SceneSpec(vehicles=1, pedestrians=0, camera_size=48)))
    yield w
    w.close()


def test_every_scene_geom_has_a_class(world):
    lut = geom_classes(world.model)
    assert lut[0] == CLASS_ID["sky"]
    assert (lut[1:] != CLASS_ID["other"]).all()


def test_semantic_camera_sees_road_and_a_car_ahead(world):
    rng = np.random.default_rng(0)
    world.reset(rng, initial_speed=0.0, lane=0)
    world.traffic.s[:] = world.road.start_s + 20.0       # a car 20 m ahead in the ego's lane
    world.traffic.d[:] = world.road.spec.lane_d[0]
    world.traffic.lane[:] = 0
    world._write_poses()
    classes, frame, bev = world.sense(rng)
    s = classes.shape[0]
    assert classes[-1, s // 2] == CLASS_ID["road"]       # the road under the bonnet
    assert classes[0, s // 2] == CLASS_ID["sky"]
    assert CLASS_ID["vehicle"] in classes[s // 3: 2 * s // 3, s // 3: 2 * s // 3]
    assert (frame == PALETTE[classes]).all()
    # the LiDAR sees the car: bright points at its rear, 20 m - 2.25 m ahead
    row = int((world.spec.sensors.bev_range - 17.75) * s / (2 * world.spec.sensors.bev_range))
    assert bev[row - 2: row + 2, s // 2 - 3: s // 2 + 3].max() > 100
    # the proximity line straight ahead (half the image height) does not reach the car at 20 m...
    lines = line_pixels(s, [0.0], 0.5)
    assert not lines_blocked(classes, lines)[0]
    world.traffic.s[:] = world.road.start_s + 6.0        # ... but a car 6 m ahead blocks it
    world._write_poses()
    assert lines_blocked(world.camera.classes(world.data), lines)[0]


PLANE_XML = """<mujoco>
  <asset><mesh name="wedge" vertex="0 0 0  2 0 0  0 3 0  0 0 2.5  2 3 2.5"/></asset>
  <worldbody>
  <geom name="ground" type="plane" size="40 30 1" pos="5 -3 0" group="{group}"/>
  <geom name="box_target" type="box" size="0.5 0.5 0.5" pos="10 0 1"/>
  <geom name="wedge_target" type="mesh" mesh="wedge" pos="-6 -8 0" euler="10 0 30"/>
</worldbody></mujoco>"""


@pytest.mark.parametrize("group", [0, 3])
def test_culled_lidar_ground_hits_agree_with_mj_multiray(group):
    """Rays that can only meet the ground are intersected with the plane in numpy: the same ranges as
    MuJoCo's (within 1e-9 m), the plane's finite size respected, and no hit where the plane's group is off;
    rays towards a box and a tilted mesh are cast and hit them."""
    m = mujoco.MjModel.from_xml_string(PLANE_XML.format(group=group))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    dirs = ray_directions(12, 90, -60.0, 5.0)
    full = Lidar(m, dirs, 100.0, geomgroup=(1, 1, 1, 0, 0, 0))
    culled = Lidar(m, dirs, 100.0, geomgroup=(1, 1, 1, 0, 0, 0), cull=True)
    origin = np.array([1.0, 2.0, 1.9])
    for yaw in (0.0, 0.7, -2.5):
        a, ga = full.scan(d, origin, yaw)
        b, gb = culled.scan(d, origin, yaw)
        np.testing.assert_array_equal(ga, gb)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
        assert culled.cast_share < 0.15                   # only the rays towards the box and the wedge are cast
        assert culled._box_offset                         # the mesh's bounding box is off its frame's origin
    ground = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ground")
    if group == 0:
        assert (ga == ground).sum() > 100 and (a[ga == ground] > 0).all()
        assert ((ga == -1) & (dirs[:, 2] < -0.5)).sum() == 0   # steep rays all land inside the plane
    else:
        assert (ga != ground).all()
    for name in ("box_target", "wedge_target"):
        assert (ga == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)).any()


def test_culled_lidar_matches_mj_multiray_in_traffic():
    """The road world's culled LiDAR returns what casting every ray with mj_multiRay returns (geoms and
    ranges) along random drives, also with the sensor turned to random yaws, and the same noise draws."""
    road = generate_road(5, RoadSpec())
    w = RoadWorld(road, WorldSpec(scene=SceneSpec(camera_size=16)))
    rng = np.random.default_rng(1)
    try:
        full = Lidar(w.model, w.lidar.dirs, w.lidar.max_range, geomgroup=(1, 1, 1, 0, 0, 0),
                     exclude_body=w.ego_body, noise_std=0.02)
        assert w.lidar.cull and not full.cull
        shares, solid_hits = [], 0
        for episode in range(2):
            w.reset(rng, initial_speed=8.0)
            for k in range(40):
                w.frame(0.6, 0.0, float(rng.uniform(-0.3, 0.3)), rng)
                origin = w.data.site_xpos[w.lidar_site]
                for yaw in (w.ego.yaw, float(rng.uniform(-np.pi, np.pi))):
                    a, ga = full.scan(w.data, origin, yaw, np.random.default_rng(k))
                    b, gb = w.lidar.scan(w.data, origin, yaw, np.random.default_rng(k))
                    np.testing.assert_array_equal(ga, gb)
                    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
                    shares.append(w.lidar.cast_share)
                    solid_hits += int((ga > 0).sum())     # geom 0 is the ground
        assert solid_hits > 1000                          # the drives did pass obstacles
        assert np.mean(shares) < 0.8
    finally:
        w.close()


def test_bev_keeps_the_highest_hit_of_a_pixel_whatever_the_order():
    pts = np.array([[9.5, 0.0], [9.6, -0.3], [9.4, -0.6]])         # one pixel at 1 px per metre
    for order in ([0, 1, 2], [2, 1, 0], [1, 0, 2]):
        img = bev_image(pts[order], np.array([0.5, 2.0, 1.0])[order], size=50, half_extent=25.0)
        assert img[15, 25] == int(60 + 195 * 2.0 / 2.5) and (img > 0).sum() == 1


def test_cached_scene_tags_and_channels_first_frames_match_the_per_geom_lookup(world):
    """classes() reads the tag table built once per camera: after the world moves it still equals the
    table rebuilt from the scene's geoms, and semantic_chw is semantic_rgb channels first."""
    rng = np.random.default_rng(2)
    world.reset(rng, initial_speed=5.0, lane=0)
    for _ in range(15):
        world.frame(0.6, 0.0, 0.1, rng)
    classes = world.camera.classes(world.data)
    cached = world.camera.scene_tags().copy()
    world.camera._tags = None                             # rebuild from the scene's geoms
    np.testing.assert_array_equal(world.camera.scene_tags(), cached)
    img = world.camera._render(world.data, segment=True).astype(np.int64)
    segid = img[..., 0] + (img[..., 1] << 8) + (img[..., 2] << 16)
    np.testing.assert_array_equal(classes, cached[np.minimum(segid, len(cached) - 1)])
    assert len(np.unique(classes)) >= 3
    out = np.zeros((3,) + classes.shape, np.uint8)
    np.testing.assert_array_equal(semantic_chw(classes, out=out), semantic_rgb(classes).transpose(2, 0, 1))
    assert out.any()


def _geom_name(model, g) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or "" if g >= 0 else ""


def test_merged_props_show_the_same_classes_and_stay_out_of_rays_and_contacts():
    """With ``merged_props`` the segmentation draws the props as one mesh per class (group 5) instead of
    ~100 primitives: along a drive the classes agree with the primitives' render on all but a few edge
    pixels (the meshes face outwards: MuJoCo culls back faces, so a wrong winding would show as holes),
    the props are as visible as before, and the meshes are neither cast against nor touched."""
    road = generate_road(4, RoadSpec())
    worlds = [RoadWorld(road, WorldSpec(scene=SceneSpec(camera_size=64, merged_props=merged)))
              for merged in (False, True)]
    plain, merged = worlds
    try:
        m = merged.model
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
        extra = [g for g, n in enumerate(names) if n.endswith("_merged")]
        assert sorted(names[g] for g in extra) == ["bld_merged", "parked_merged", "pole_merged", "tree_merged"]
        assert (m.geom_group[extra] == 5).all() and (m.geom_contype[extra] == 0).all()
        assert (m.geom_conaffinity[extra] == 0).all()
        assert merged.camera.segment_option.geomgroup[1] == 0 and merged.camera.option.geomgroup[5] == 0
        rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
        plain.reset(rng_a, initial_speed=8.0, lane=0)
        merged.reset(rng_b, initial_speed=8.0, lane=0)
        differ, props_seen = [], 0
        prop_tags = [CLASS_ID[c] for c in ("building", "vegetation", "pole", "vehicle")]
        for k in range(60):
            plain.frame(0.6, 0.0, 0.05, rng_a)
            merged.frame(0.6, 0.0, 0.05, rng_b)
            a, b = plain.camera.classes(plain.data), merged.camera.classes(merged.data)
            differ.append(np.mean(a != b))
            props_seen += int(np.isin(b, prop_tags).sum())
            if k % 20 == 0:
                origin = merged.data.site_xpos[merged.lidar_site]
                ra, ga = plain.lidar.scan(plain.data, origin, plain.ego.yaw)
                rb, gb = merged.lidar.scan(merged.data, origin, merged.ego.yaw)
                np.testing.assert_array_equal(ra, rb)            # geom ids differ: the meshes come before the actors
                assert [_geom_name(plain.model, g) for g in ga] == [_geom_name(merged.model, g) for g in gb]
                assert not np.isin(gb, extra).any()
        assert max(differ) < 0.005 and np.mean(differ) < 0.001
        assert props_seen > 60 * 64 * 64 * 0.05            # the drive passed props on screen
    finally:
        for w in worlds:
            w.close()


def test_a_world_renders_in_a_new_thread_after_another_thread_rendered():
    """Ray Tune runs each trial of a reused worker in a new thread: the GL context a finished thread made
    current must not stop the next thread's world from rendering (it failed with EGL_BAD_ACCESS)."""
    import threading

    import gymnasium as gym

    import pixelpilot.envs  # noqa: F401  (registers the worlds)

    frames, errors = [], []

    def render():
        try:
            env = gym.make("pixelpilot/Driving-v0")
            obs, _ = env.reset(seed=0)
            frames.append(obs["camera"])
            env.close()
        except Exception as exc:  # noqa: BLE001  (a thread's exception is lost unless kept)
            errors.append(exc)

    for _ in range(2):
        t = threading.Thread(target=render)
        t.start()
        t.join()
    assert not errors, errors[0]
    assert len(frames) == 2 and np.array_equal(frames[0], frames[1])
