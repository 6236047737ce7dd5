"""One road world without gymnasium: a compiled scene, the ego, traffic, pedestrians and the sensors.

:class:`RoadWorld` advances one simulation frame at a time (``frame``), senses (``sense``) and
exposes the ground truth that baselines and tests read (``ego``, ``ego_frenet``, ``traffic``,
``pedestrians``, ``road``). The env (:mod:`env`) stacks its frames into observations and rewards.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import pixelpilot.core.gl  # noqa: F401  (before mujoco: picks the offscreen GL backend)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pixelpilot.core.errors import PixelpilotError  # noqa: E402
from pixelpilot.worlds.driving.roads import Road  # noqa: E402
from pixelpilot.worlds.driving.scene import CAR_LENGTH, CAR_WIDTH, HIDDEN_Z, PED_RADIUS, SceneSpec, scene_xml  # noqa: E402
from pixelpilot.worlds.driving.sensors import (CLASS_NAMES, Camera, Lidar, bev_image, ray_directions,  # noqa: E402
                                           semantic_chw, semantic_rgb)
from pixelpilot.worlds.driving.traffic import (IDMParams, LaneRing, MOBILParams, Others,  # noqa: E402
                                              Pedestrians, Traffic)
from pixelpilot.worlds.driving.vehicle import (EGO_DIMENSIONS, BicycleParams, EgoState, bicycle_step,  # noqa: E402
                                           path_curvature)


@dataclass(frozen=True)
class SensorSpec:
    camera: str = "semantic"          # semantic (paper 004) or rgb
    lidar_channels: int = 16
    lidar_azimuth: int = 360          # rays per revolution
    lidar_lower_deg: float = -20.0
    lidar_upper_deg: float = 10.0
    lidar_range: float = 32.0         # m
    lidar_noise: float = 0.02         # m, range noise std
    bev_range: float = 25.0           # m from the ego to the BEV image's edges
    radar_distance: float = 3.0       # m, paper 004 r_radar
    radar_cone_deg: float = 30.0      # full horizontal width of the radar cone (7 rays)
    lidar_thread: bool = True         # cast the LiDAR on a worker thread while the camera renders
    aeb_range: float = 40.0           # m, the emergency-braking radar's reach (only cast when the env asks)
    aeb_fan_deg: float = 60.0         # its full horizontal width (61 rays from the front bumper, 0.6 m up)
    aeb_corridor: float = 0.4         # m beyond the ego's half width that its predicted path must keep clear


@dataclass(frozen=True)
class WorldSpec:
    scene: SceneSpec = field(default_factory=SceneSpec)
    sensors: SensorSpec = field(default_factory=SensorSpec)
    bicycle: BicycleParams = field(default_factory=BicycleParams)
    idm: IDMParams = field(default_factory=IDMParams)
    mobil: MOBILParams = field(default_factory=MOBILParams)
    fps: float = 20.0
    ego_desired_kmh: float = 34.0     # what traffic assumes the ego wants (MOBIL's prediction of it)
    traffic_speed_kmh: tuple[float, float] = (25.0, 40.0)


@dataclass
class FrameEvents:
    collision: bool
    collided_with: str
    radar: float            # distance to the nearest obstacle in the radar cone (inf if none)


class RoadWorld:
    def __init__(self, road: Road, spec: WorldSpec):
        self.road, self.spec = road, spec
        sc = spec.scene
        self.model = mujoco.MjModel.from_xml_string(scene_xml(road, sc))
        self.data = mujoco.MjData(self.model)
        m = self.model
        name2id = lambda kind, name: mujoco.mj_name2id(m, kind, name)  # noqa: E731
        self.ego_body = name2id(mujoco.mjtObj.mjOBJ_BODY, "ego")
        self.ego_qpos = np.array([m.jnt_qposadr[name2id(mujoco.mjtObj.mjOBJ_JOINT, j)]
                                  for j in ("ego_x", "ego_y", "ego_yaw")])
        self.car_mocap = np.array([m.body_mocapid[name2id(mujoco.mjtObj.mjOBJ_BODY, f"car{i}")]
                                   for i in range(sc.vehicles)], dtype=np.int64)
        self.ped_mocap = np.array([m.body_mocapid[name2id(mujoco.mjtObj.mjOBJ_BODY, f"ped{i}")]
                                   for i in range(sc.pedestrians)], dtype=np.int64)
        self.lidar_site = name2id(mujoco.mjtObj.mjOBJ_SITE, "lidar")
        self.radar_site = name2id(mujoco.mjtObj.mjOBJ_SITE, "radar")
        self.ego_geoms = np.flatnonzero(m.geom_bodyid == self.ego_body)
        try:
            # with merged props the segmentation draws group 5's meshes for group 1's primitives
            self.camera = Camera(m, sc.camera_size, "front",
                                 segment_hide_groups=(1, 4) if sc.merged_props else (4, 5))
        except PixelpilotError:
            raise
        except Exception as exc:  # no EGL/OSMesa: say which packages give one
            raise PixelpilotError(
                f"MuJoCo could not open an offscreen renderer ({exc}); install Mesa EGL "
                "(apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or set MUJOCO_GL=osmesa") from None
        se = spec.sensors
        self.lidar = Lidar(m, ray_directions(se.lidar_channels, se.lidar_azimuth, se.lidar_lower_deg,
                                             se.lidar_upper_deg),
                           se.lidar_range, geomgroup=(1, 1, 1, 0, 0, 0), exclude_body=self.ego_body,
                           noise_std=se.lidar_noise, cull=True)
        half = np.deg2rad(se.radar_cone_deg) / 2
        az = np.linspace(-half, half, 7)
        radar_dirs = np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], -1)
        self.radar = Lidar(m, radar_dirs, max(se.radar_distance * 4, 10.0), geomgroup=(0, 1, 1, 0, 0, 0),
                           exclude_body=self.ego_body)
        half = np.deg2rad(se.aeb_fan_deg) / 2
        az = np.linspace(-half, half, 61)
        self.aeb_radar = Lidar(m, np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], -1), se.aeb_range,
                               geomgroup=(0, 1, 1, 0, 0, 0), exclude_body=self.ego_body)
        rs = road.spec
        lanes = LaneRing(rs.lane_d, rs.lane_dir, rs.lane_width, road.length)
        self.traffic = Traffic(sc.vehicles, lanes, spec.idm, spec.mobil, CAR_LENGTH, CAR_WIDTH,
                               spec.traffic_speed_kmh)
        wait_d = (rs.edge_right - rs.kerb_width - 1.0, rs.edge_left + rs.kerb_width + 1.0)   # 1 m onto each pavement
        self.pedestrians = Pedestrians(sc.pedestrians, road.crosswalks, wait_d, road.length, PED_RADIUS)
        self.dt = 1.0 / spec.fps
        self.ego = EgoState()
        self.ego_frenet = (road.start_s, 0.0, 0.0)   # s, d, road heading at s
        self._chase: Camera | None = None
        self._snaps: list[mujoco.MjData] = []          # copies of the MjData for scans on the worker thread
        self._scans: list[Any] = [None, None]          # the last scan of each
        self._snap_next = 0
        self.frames = 0

    # ---------------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, initial_speed: float = 0.0, lane: int | None = None) -> None:
        rs = self.road.spec
        lane = int(rng.integers(rs.lanes_forward)) if lane is None else int(lane)
        s0 = self.road.start_s
        x, y, h = self.road.frenet_to_world(s0, rs.lane_d[lane])
        self.ego = EgoState(x=float(x), y=float(y), yaw=float(h), v=float(initial_speed))
        self.ego_frenet = (s0, float(rs.lane_d[lane]), float(h))
        self.start_lane = lane
        self.traffic.reset(rng, keep_clear_s=s0)
        self.pedestrians.reset(rng)
        self.frames = 0
        self._write_poses()

    def _others(self) -> Others:
        s, d, h = self.ego_frenet
        length, width, _ = EGO_DIMENSIONS
        p = self.pedestrians
        n = p.n if p.active else 0
        v_along = self.ego.v * np.cos(self.ego.yaw - h)
        return Others(
            s=np.concatenate([[s], p.s[:n]]), d=np.concatenate([[d], p.d[:n]]),
            v_along=np.concatenate([[v_along], np.zeros(n)]),
            half_len=np.concatenate([[length / 2], np.full(n, p.radius)]),
            half_width=np.concatenate([[width / 2], np.full(n, p.radius)]),
            is_vehicle=np.concatenate([[True], np.zeros(n, dtype=bool)]),
            v0=np.concatenate([[self.spec.ego_desired_kmh / 3.6], np.ones(n)]))

    def _write_poses(self) -> None:
        d, m = self.data, self.model
        d.qpos[self.ego_qpos] = (self.ego.x, self.ego.y, self.ego.yaw)
        t = self.traffic
        if t.n:
            x, y, h = self.road.frenet_to_world(t.s, t.d)
            yaw = h + t.yaw_offset()
            d.mocap_pos[self.car_mocap] = np.stack([x, y, np.zeros(t.n)], -1)
            d.mocap_quat[self.car_mocap] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
        p = self.pedestrians
        if p.n:
            if p.active:
                x, y, h = self.road.frenet_to_world(p.s, p.d)
                yaw = h + p.yaw_offset()
                d.mocap_pos[self.ped_mocap] = np.stack([x, y, np.zeros(p.n)], -1)
                d.mocap_quat[self.ped_mocap] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
            else:
                d.mocap_pos[self.ped_mocap] = (0.0, 0.0, HIDDEN_Z)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)

    def frame(self, throttle: float, brake: float, steer: float, rng: np.random.Generator) -> FrameEvents:
        """Advance one simulation frame: the ego, then traffic and pedestrians; contacts and radar."""
        self.ego = bicycle_step(self.ego, throttle, brake, steer, self.dt, self.spec.bicycle)
        self.ego_frenet = self.road.world_to_frenet(self.ego.x, self.ego.y)
        self.traffic.step(self.dt, self._others())
        t = self.traffic
        veh_s = np.concatenate([t.s, [self.ego_frenet[0]]])
        veh_dir = np.concatenate([t.direction, [1]])
        veh_v = np.concatenate([t.v, [self.ego.v]])
        length, width, _ = EGO_DIMENSIONS
        s, d, _ = self.ego_frenet
        self.pedestrians.step(self.dt, veh_s, veh_dir, veh_v, rng,
                              block=([s], [d], [length / 2], [width / 2]))
        self._write_poses()
        mujoco.mj_collision(self.model, self.data)
        self.frames += 1
        return FrameEvents(*self._contacts(), radar=self.radar_distance())

    def _contacts(self) -> tuple[bool, str]:
        d = self.data
        if d.ncon == 0:
            return False, ""
        g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
        other = np.where(np.isin(g1, self.ego_geoms), g2, g1)
        return True, CLASS_NAMES[int(self.camera.lut[int(other[0]) + 1])]

    def radar_distance(self) -> float:
        dist, _ = self.radar.scan(self.data, self.data.site_xpos[self.radar_site], self.ego.yaw)
        hit = dist[dist >= 0]
        return float(hit.min()) if len(hit) else float("inf")

    def path_gap(self) -> float:
        """What an emergency-braking radar reads: the free distance (m) from the front bumper to the nearest
        obstacle (static, traffic or pedestrian) on the ego's predicted path, inf if none within
        ``SensorSpec.aeb_range``. A fan of rays from the bumper (``aeb_fan_deg``); a hit counts if it lies
        within the ego's half width + ``aeb_corridor`` of the arc the current wheel angle drives
        (:func:`on_path`). Like a car's own radar it sees the world, not the agent's (attackable) state."""
        dist, _ = self.aeb_radar.scan(self.data, self.data.site_xpos[self.radar_site], self.ego.yaw)
        hit = dist >= 0
        if not hit.any():
            return float("inf")
        pts = self.aeb_radar.dirs[hit, :2] * dist[hit, None]          # ego frame: x ahead, y left
        curvature = path_curvature(self.ego.delta, self.spec.bicycle)
        ahead = on_path(pts, curvature, EGO_DIMENSIONS[1] / 2 + self.spec.sensors.aeb_corridor)
        return float(pts[ahead, 0].min()) if ahead.any() else float("inf")

    # ---------------------------------------------------------------------------------------
    def sense(self, rng: np.random.Generator | None = None, frame_out: np.ndarray | None = None,
              defer: bool = False) -> tuple[np.ndarray, np.ndarray, Any]:
        """(camera classes (S, S), camera frame (S, S, 3), LiDAR BEV (S, S)) of the current frame; with
        ``frame_out`` (uint8 (3, S, S)) the frame is written there channels first and returned so.

        With ``SensorSpec.lidar_thread`` the scan runs on a worker thread beside the render (mj_multiRay,
        most of it, and the render both let go of the GIL), on a copy of the MjData; ``defer=True``
        then returns the BEV as a ``Future``, so that the world can step on to its next frame while the
        scan finishes. The scans run one at a time in order, and only they draw from ``rng``: the frames
        are those of sensing in turn (tests/driving/test_env.py)."""
        if not self.spec.sensors.lidar_thread:
            classes = self.camera.classes(self.data)
            frame = self._frame(classes, frame_out)
            return classes, frame, self.lidar_bev(rng)
        snap = self._snapshot()
        origin = self.data.site_xpos[self.lidar_site].copy()
        scan = _sensor_worker().submit(self._scan_bev, snap, origin, self.ego.yaw, rng)
        self._scans[self._snap_next ^ 1] = scan
        try:
            classes = self.camera.classes(self.data)
            frame = self._frame(classes, frame_out)
        except BaseException:
            scan.result()
            raise
        return classes, frame, scan if defer else scan.result()

    def _snapshot(self) -> mujoco.MjData:
        """A spare MjData (two, used in turn), a copy of the current one (``mj_copyData``, ~12 us here; the
        geom poses alone are not enough for mj_multiRay); the scan that last used it is waited for first."""
        if not self._snaps:
            self._snaps = [mujoco.MjData(self.model), mujoco.MjData(self.model)]
        i = self._snap_next
        if self._scans[i] is not None:
            self._scans[i].result()
        snap = self._snaps[i]
        mujoco.mj_copyData(snap, self.model, self.data)
        self._snap_next = i ^ 1
        return snap

    def _frame(self, classes: np.ndarray, frame_out: np.ndarray | None) -> np.ndarray:
        if self.spec.sensors.camera == "rgb":
            frame = self.camera.rgb(self.data)
            if frame_out is not None:
                frame_out[...] = frame.transpose(2, 0, 1)
                frame = frame_out
            return frame
        return semantic_rgb(classes) if frame_out is None else semantic_chw(classes, out=frame_out)

    def lidar_bev(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """The LiDAR BEV of the current frame, scanned on this thread (after any scan still running on the
        worker: they share the Lidar's buffers)."""
        self._wait_scans()
        return self._scan_bev(self.data, self.data.site_xpos[self.lidar_site], self.ego.yaw, rng)

    def _scan_bev(self, data: mujoco.MjData, origin: np.ndarray, yaw: float,
                  rng: np.random.Generator | None) -> np.ndarray:
        dist, _ = self.lidar.scan(data, origin, yaw, rng)
        hit = dist >= 0
        pts = self.lidar.dirs[hit] * dist[hit, None]
        heights = self.spec.scene.lidar_height + pts[:, 2]
        return bev_image(pts[:, :2], heights, self.spec.scene.camera_size, self.spec.sensors.bev_range)

    def chase_frame(self, size: int = 256) -> np.ndarray:
        """RGB frame from behind and above the ego (for people, not the agent)."""
        if self._chase is None:
            self._chase = Camera(self.model, size, "chase", hide_groups=(5,))
        return self._chase.rgb(self.data)

    def _wait_scans(self) -> None:
        for scan in self._scans:
            if scan is not None:
                scan.exception()             # waits; an error is raised where its result is read

    def close(self) -> None:
        self._wait_scans()                   # a scan reads this world's model
        self.camera.close()
        if self._chase is not None:
            self._chase.close()


def on_path(points: np.ndarray, curvature: float, half_width: float) -> np.ndarray:
    """(n,) True for the points (n, 2), in a car's frame (x ahead, y left, from its front), that lie ahead of
    it within ``half_width`` of the circular arc of ``curvature`` (1/m, positive turning left) it drives
    from there: the arc's lateral offset at x is ~ curvature x^2 / 2 (small angles)."""
    x, y = points[:, 0], points[:, 1]
    return (x > 0) & (np.abs(y - 0.5 * curvature * x * x) <= half_width)


def stopping_distance(v: float | np.ndarray, decel: float, reaction_s: float, margin: float):
    """Distance (m) a car at ``v`` m/s needs to stop: it rolls on for ``reaction_s``, then brakes at
    ``decel`` m/s^2, and keeps ``margin`` m to spare."""
    v = np.asarray(v, dtype=np.float64)
    return margin + v * reaction_s + v * v / (2.0 * decel)


_WORKER: dict[str, Any] = {}


def _sensor_worker() -> ThreadPoolExecutor:
    """One worker thread per process for the LiDAR scans; a forked child (whose copy of the executor has
    no thread) makes its own."""
    if _WORKER.get("pid") != os.getpid():
        _WORKER["pool"] = ThreadPoolExecutor(1, thread_name_prefix="pixelpilot-lidar")
        _WORKER["pid"] = os.getpid()
    return _WORKER["pool"]


class WorldCache:
    """Compiled worlds by road seed, the least recently used closed beyond ``limit`` (a new road's scene
    costs ~60 ms to build; its renderer contexts are freed when it is dropped)."""

    def __init__(self, limit: int):
        self.limit = int(limit)
        self._worlds: OrderedDict[int, Any] = OrderedDict()

    def get(self, seed: int, build: Callable[[int], Any]) -> Any:
        if seed in self._worlds:
            self._worlds.move_to_end(seed)
            return self._worlds[seed]
        world = self._worlds[seed] = build(seed)
        while len(self._worlds) > self.limit:
            _, old = self._worlds.popitem(last=False)
            old.close()
        return world

    def __len__(self) -> int:
        return len(self._worlds)

    def close(self) -> None:
        for w in self._worlds.values():
            w.close()
        self._worlds.clear()


__all__ = ["FrameEvents", "RoadWorld", "SensorSpec", "WorldCache", "WorldSpec", "on_path", "stopping_distance"]
