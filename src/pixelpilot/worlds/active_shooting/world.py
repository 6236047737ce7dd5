"""The simulation behind ``pixelpilot/ActiveShooting-v0``: ``DroneWorld``, the compiled city block for
one pool of people, with the episode logic (start poses, a step's pose, errors, ends and reward terms)
on any of its ``MjData``, and its sensors: the drone camera's frame, the face view cut around the face
and the rangefinder.

Choices where paper 002 is ambiguous (eq. 2-3), each tested in tests/active_shooting/test_drone_env.py:

* **Target viewpoint fp** (eq. 2): the point ``shot_distance`` (1.5 m) in front of the face along the
  face normal (the ``face_<name>`` site's x axis, horizontal), at the face's height. The paper gives
  no distance; 1.5 m with ``fovy`` 45 deg frames head and shoulders ("frontal close-up").
* **td** (eq. 3, "the person's face direction with respect to the drone's camera") is the vector from
  the camera to the face, and **ld** the camera's optical axis (level: the gimbal is fixed). So theta
  says whether the camera points at the face; whether the shot is frontal is measured by d, since fp
  lies on the face normal. (The other reading, td = minus the face normal, would make theta nonzero
  at the paper's start poses "pointing at it", and theta2 = 0.4 rad would end most episodes at the
  first step.) With fovy 45 deg the frame's half-width is 0.39 rad, so theta2 = 0.4 rad is about
  "the face leaves the frame" sideways.
* **Start poses** ("a random position in front of the human model's face, pointing at it"): fp plus
  an offset uniform in +-0.8 m along the face normal and across it and +-0.15 m in height
  (``start_box``), yaw pointing at the face. d2 = 1.13 = 0.8 * sqrt(2) is the corner of that box.
  Starts with d >= d2 - 0.05, a collision, or an obstructed fp are redrawn (with a new heading of the
  person).
* **Collision**: the drone is a sphere of ``drone_radius`` (0.2 m, the quadrotor's span) around the
  camera; it collides when its distance to any geom (ground, buildings, props, people) is < 0
  (``mujoco.mj_geomDistance``).
* **Reward**: eq. 4's failure case is checked first (eq. 4 lists it third; with the paper's values
  the cases cannot overlap, but a collision inside the d1 ball is punished, not rewarded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pixelpilot.core.gl  # noqa: F401  (before mujoco: picks the offscreen GL backend)

# isort: split
import cv2
import mujoco
import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.worlds.active_shooting.camera import crop_around, pixel_ray, project
from pixelpilot.worlds.active_shooting.kinematics import STAY, apply_action, errors, face_in_frame
from pixelpilot.worlds.active_shooting.people import PEOPLE_BY_NAME, PersonSpec
from pixelpilot.worlds.active_shooting.scene import DRONE_GROUP, HIDDEN_GROUP, scene_xml
from pixelpilot.worlds.active_shooting.settings import ActiveShootingConfig

FACE_HALF_SIDE = 0.09   # m: half the side of a face's box, at the face site (a head is ~0.18 m wide)


@dataclass
class GroundTruth:
    """What the scripted baselines may know: the drone pose and the face pose."""

    position: np.ndarray        # camera position (m)
    yaw: float                  # camera heading (rad)
    face: np.ndarray            # face site position
    normal: np.ndarray          # face normal (unit, horizontal)
    target: np.ndarray          # target viewpoint fp
    person: str


@dataclass
class Slot:
    """One episode's state on its own MjData (the envs hold one each)."""

    data: mujoco.MjData
    rng: np.random.Generator
    person: str = ""
    scale: float = 1.0                         # the person's size this episode (person_scale_jitter)
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    face: np.ndarray = field(default_factory=lambda: np.zeros(3))
    normal: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t: int = 0
    errors: tuple[float, float] = (0.0, 0.0)   # (d, theta) of the current pose
    source: np.ndarray | None = None           # the last full-size render [3, S, S] (a view of HWC; face view on)


class DroneWorld:
    """The compiled city for one pool of people, and the episode logic on any of its MjData."""

    def __init__(self, s: ActiveShootingConfig):
        self.s = s
        self.people: tuple[PersonSpec, ...] = tuple(PEOPLE_BY_NAME[n] for n in s.pool)
        self.model = mujoco.MjModel.from_xml_string(scene_xml(self.people, s.render_size, s.fovy, s.drone_radius))
        m = self.model
        self.cam_id = m.camera("drone_cam").id
        self.drone_mocap = int(m.body("drone").mocapid[0])
        self.probe = m.geom("drone_probe").id
        self.person_mocap = {p.name: int(m.body(f"person_{p.name}").mocapid[0]) for p in self.people}
        self.face_site = {p.name: m.site(f"face_{p.name}").id for p in self.people}
        drone_body = m.body("drone").id
        self.obstacles = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] != drone_body],
                                  dtype=np.int64)
        self.rbound = m.geom_rbound[self.obstacles].copy()
        # person_scale_jitter: each person's geoms and face site, and their sizes as compiled, so that an
        # episode's person can be drawn at another size on the shared model (see _use)
        self._person_geoms = {p.name: np.flatnonzero(m.geom_bodyid == m.body(f"person_{p.name}").id)
                              for p in self.people}
        self._nominal = (m.geom_pos.copy(), m.geom_size.copy(), m.geom_rbound.copy(), m.site_pos.copy())
        where = {int(g): i for i, g in enumerate(self.obstacles)}
        self._person_obstacles = {n: np.array([where[int(x)] for x in g], dtype=np.int64)
                                  for n, g in self._person_geoms.items()}   # the same geoms in self.rbound
        self._scaled: tuple[str, float] = ("", 1.0)   # which person the model holds scaled, and by what
        self.option = mujoco.MjvOption()
        self.option.geomgroup[DRONE_GROUP] = 0     # the drone's camera does not see the drone
        self.option.geomgroup[HIDDEN_GROUP] = 0
        self.option.sitegroup[:] = 0
        self.drone_body = drone_body
        self._ray_groups = np.asarray(self.option.geomgroup, dtype=np.uint8).copy()  # what the camera sees

    # ---- the episode's person at its size -------------------------------------------------
    def _use(self, slot: Slot) -> None:
        """Make the shared model hold ``slot``'s person at ``slot.scale`` (every other person as
        compiled): the person's geoms and face site, positions and sizes, scaled about the feet (the
        body's origin), as a person that much taller and broader would stand. Called before anything
        reads geom sizes or computes poses for the slot (mj_forward, distances, the camera), since the
        envs of a batch share one model; a no-op while the model already holds that scale."""
        want = (slot.person, slot.scale) if slot.scale != 1.0 else ("", 1.0)
        if want == self._scaled:
            return
        m, (pos0, size0, rb0, site0) = self.model, self._nominal
        for name, k in (self._scaled, want):
            if not name:
                continue
            g, site = self._person_geoms[name], self.face_site[name]
            f = k if (name, k) == want else 1.0
            m.geom_pos[g], m.geom_size[g], m.geom_rbound[g] = pos0[g] * f, size0[g] * f, rb0[g] * f
            m.site_pos[site] = site0[site] * f
            self.rbound[self._person_obstacles[name]] = rb0[g] * f
        self._scaled = want

    # ---- poses ----------------------------------------------------------------------------
    def _set_drone(self, data: mujoco.MjData, pos: np.ndarray, yaw: float) -> None:
        data.mocap_pos[self.drone_mocap] = pos
        data.mocap_quat[self.drone_mocap] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        mujoco.mj_forward(self.model, data)  # mocap -> body and camera poses (the render reads them)

    def _turn_people(self, data: mujoco.MjData, yaws: dict[str, float]) -> None:
        for name, yaw in yaws.items():
            data.mocap_quat[self.person_mocap[name]] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))

    def min_distance(self, data: mujoco.MjData, pos: np.ndarray, limit: float = 1.0) -> float:
        """Distance from the drone's collision sphere (placed at ``pos``) to the nearest geom, up to
        ``limit``; < 0 means overlap. Requires the drone body already at ``pos`` (mj_forward)."""
        diff = data.geom_xpos[self.obstacles] - pos
        reach = self.rbound + (self.s.drone_radius + limit)
        near = np.einsum("ij,ij->i", diff, diff) < reach * reach
        best = limit
        for g in self.obstacles[near]:
            best = min(best, mujoco.mj_geomDistance(self.model, data, self.probe, int(g), limit, None))
        return best

    # ---- episodes -------------------------------------------------------------------------
    def reset(self, slot: Slot, options: dict | None = None) -> dict:
        s, rng, data, options = self.s, slot.rng, slot.data, options or {}
        person = options.get("person")
        if person is not None and person not in self.person_mocap:
            raise PixelpilotError(f"reset option 'person'={person!r} is not in this env's pool "
                                  f"{list(self.person_mocap)}; pick one of those or None")
        for _attempt in range(200):
            name = person or self.people[int(rng.integers(len(self.people)))].name
            if s.turn_people:
                yaws = {p.name: float(rng.uniform(-math.pi, math.pi)) for p in self.people}
            else:  # everyone faces the street: north pavement (y > 0) looks south, south looks north
                yaws = {p.name: (-math.pi / 2 if p.home[1] > 0 else math.pi / 2) for p in self.people}
            if "person_yaw" in options:
                yaws[name] = float(options["person_yaw"])
            j = s.person_scale_jitter
            slot.person = name
            slot.scale = float(options.get("person_scale", 1.0 + rng.uniform(-j, j) if j else 1.0))
            self._use(slot)
            offset = np.array(options["offset"], dtype=np.float64) if "offset" in options else \
                rng.uniform(-1.0, 1.0, size=3) * np.array(s.start_box)
            self._turn_people(data, yaws)
            mujoco.mj_forward(self.model, data)
            site = self.face_site[name]
            face = data.site_xpos[site].copy()
            normal = data.site_xmat[site].reshape(3, 3)[:, 0].copy()
            normal[2] = 0.0
            normal /= np.linalg.norm(normal)
            across = np.array([-normal[1], normal[0], 0.0])
            target = face + s.shot_distance * normal
            pos = target + offset[0] * normal + offset[1] * across + np.array([0.0, 0.0, offset[2]])
            v = face - pos
            yaw = float(options.get("yaw", math.atan2(v[1], v[0])))
            if "offset" in options:
                break
            if np.linalg.norm(pos - target) >= s.d2 - 0.05:
                continue
            self._set_drone(data, target, yaw)
            if self.min_distance(data, target, 0.3) < 0.1:   # the shot itself must be free
                continue
            self._set_drone(data, pos, yaw)
            if self.min_distance(data, pos, 0.3) < 0.05:
                continue
            break
        else:  # pragma: no cover - the homes are laid out to be clear
            raise RuntimeError("no collision-free start pose found in 200 tries")
        slot.person, slot.face, slot.normal, slot.target = name, face, normal, target
        slot.pos, slot.yaw, slot.t = pos, math.atan2(math.sin(yaw), math.cos(yaw)), 0
        self._set_drone(data, slot.pos, slot.yaw)
        d, theta = slot.errors = errors(slot.pos, slot.yaw, face, target)
        return self._info(slot, False, False, False, (0.0, 0.0, 0.0, 0.0))

    def step(self, slot: Slot, action: int) -> tuple[float, bool, bool, dict]:
        s = self.s
        self._use(slot)
        before = slot.errors
        slot.pos, slot.yaw = apply_action(slot.pos, slot.yaw, int(action), s)
        slot.t += 1
        self._set_drone(slot.data, slot.pos, slot.yaw)
        d, theta = slot.errors = errors(slot.pos, slot.yaw, slot.face, slot.target)
        collision = self.min_distance(slot.data, slot.pos, 0.05) < 0.0
        visible = face_in_frame(slot.pos, slot.yaw, slot.face, s.fovy)
        failed = collision or not visible or d > s.d2 or theta > s.theta2
        in_zone = (not failed) and d < s.d1 and theta < s.theta1
        if failed:
            terms = (0.0, 0.0, 0.0, -s.r_n)
        elif in_zone:
            terms = (1.0 - d, s.r_p, s.r_s if int(action) == STAY else 0.0, 0.0)
        else:
            terms = (1.0 - d, 0.0, 0.0, 0.0)
        truncated = (not failed) and slot.t >= s.max_steps
        shaped = bool(s.shaping or s.shaping_angle)
        shaping = s.shaping_gamma * s.potential(d, theta) - s.potential(*before) if shaped else 0.0
        info = self._info(slot, in_zone, in_zone and truncated, collision, terms, visible, shaping)
        return float(sum(terms)) + shaping, failed, truncated, info

    def _info(self, slot: Slot, in_zone: bool, success: bool, collision: bool,
              terms: tuple[float, float, float, float], visible: bool = True, shaping: float = 0.0) -> dict:
        d, theta = slot.errors   # the pose's (d, theta), set before every call
        return {"distance_error": d, "angle_error": theta, "in_zone": bool(in_zone),
                "is_success": bool(success), "collision": bool(collision), "face_in_frame": bool(visible),
                "person": slot.person,
                "reward_distance": terms[0], "reward_proximity": terms[1], "reward_stay": terms[2],
                "reward_penalty": terms[3], "reward_shaping": shaping, "reward_task": float(sum(terms))}

    def ground_truth(self, slot: Slot) -> GroundTruth:
        return GroundTruth(slot.pos.copy(), slot.yaw, slot.face.copy(), slot.normal.copy(),
                           slot.target.copy(), slot.person)

    # ---- pixels ---------------------------------------------------------------------------
    def open_renderer(self, height: int | None = None, width: int | None = None) -> mujoco.Renderer:
        h, w = height or self.s.render_size, width or self.s.render_size
        vis = self.model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, w), max(vis.offheight, h)
        try:
            return mujoco.Renderer(self.model, height=h, width=w)
        except Exception as exc:  # no EGL/OSMesa: say which packages give one
            raise PixelpilotError(
                f"MuJoCo could not open an offscreen renderer ({exc}); install Mesa EGL "
                "(apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or set MUJOCO_GL=osmesa") from None

    def frame(self, renderer: mujoco.Renderer, slot: Slot) -> np.ndarray:
        """The drone camera's frame, uint8 [3, H, W]."""
        self._use(slot)
        renderer.update_scene(slot.data, camera=self.cam_id, scene_option=self.option)
        return np.ascontiguousarray(renderer.render().transpose(2, 0, 1))

    def face_pixel(self, slot: Slot) -> tuple[float, float]:
        """Where the face site is in the camera's render (column, row): the ground truth a face
        detector is scored against, and the centre of the oracle face view."""
        d = slot.data
        return project(slot.face, d.cam_xpos[self.cam_id], d.cam_xmat[self.cam_id], self.s.render_size, self.s.fovy)

    def range_at(self, slot: Slot, pixel: tuple[float, float]) -> float:
        """A rangefinder's reading along the camera's ray through ``pixel`` (column, row) of the
        render: metres from the camera to the first surface the camera sees (the drone's own body and
        hidden geoms excluded, MuJoCo's mj_ray), ``face_range_max`` where nothing is nearer. A laser or
        time-of-flight point sensor aimed where the face view looks (not in paper 002)."""
        self._use(slot)
        d, s = slot.data, self.s
        ray = pixel_ray(pixel, d.cam_xmat[self.cam_id], s.render_size, s.fovy)
        hit = mujoco.mj_ray(self.model, d, d.cam_xpos[self.cam_id], ray, self._ray_groups, True, self.drone_body, None)
        return float(s.face_range_max) if hit < 0 else min(float(hit), float(s.face_range_max))

    def face_boxes(self, slot: Slot, size: int) -> tuple[np.ndarray, int]:
        """Boxes [x0, y0, x1, y1] (n, 4, float32) in a ``size`` px frame of the drone camera around
        every face of the pool that is turned toward the camera (the face normal within 90 degrees of
        the direction to the camera) and whose centre is in the frame: a square of ``FACE_HALF_SIDE``
        m half-side at the face site, projected (occlusion is not checked). The ground truth a face
        detector learns from; and the index of the episode's person among them (-1: not there)."""
        self._use(slot)
        d = slot.data
        cam_pos, cam_mat = d.cam_xpos[self.cam_id], d.cam_xmat[self.cam_id]
        f = (size / 2) / math.tan(math.radians(self.s.fovy) / 2)
        boxes, target = [], -1
        for name, site in self.face_site.items():
            face = d.site_xpos[site]
            if float(d.site_xmat[site].reshape(3, 3)[:, 0] @ (cam_pos - face)) <= 0.0:
                continue                                   # turned away: the back of the head
            depth = float(-(cam_mat.reshape(3, 3)[:, 2] @ (face - cam_pos)))
            if depth <= 0.05:
                continue
            u, v = project(face, cam_pos, cam_mat, size, self.s.fovy)
            if not (0.0 <= u < size and 0.0 <= v < size):
                continue
            h = f * FACE_HALF_SIDE * (slot.scale if name == slot.person else 1.0) / depth
            if name == slot.person:
                target = len(boxes)
            boxes.append((u - h, v - h, u + h, v + h))
        out = np.array(boxes, np.float32).reshape(-1, 4)
        return np.clip(out, 0.0, float(size)), target

    def observe(self, renderer: mujoco.Renderer, slot: Slot) -> np.ndarray | dict[str, np.ndarray]:
        """The observation: the frame [3, size, size], or with ``face_view`` a dict of the frame (the
        render at ``face_view_source`` resized to ``size`` by area averaging) and ``face``, the crop of
        the full-size render around the face's true place (what a perfect face detector would hand
        over: the upper bound of a detector-then-crop perception, as paper 003 puts its detector first),
        its centre moved by a uniform integer offset of up to ``face_view_jitter`` px per axis (drawn
        from the episode's generator): a DQN trained on exact crops changed its action on 2 px shifts
        (docs/experiments/active-shooting.md), so training crops are jittered as a detector's would be."""
        s = self.s
        if not s.face_view:
            return self.frame(renderer, slot)
        self._use(slot)
        renderer.update_scene(slot.data, camera=self.cam_id, scene_option=self.option)
        hwc = renderer.render()                  # resized and cropped as HWC: only the small arrays are copied
        slot.source = src = hwc.transpose(2, 0, 1)
        small = hwc if s.size == s.render_size else cv2.resize(hwc, (s.size, s.size), interpolation=cv2.INTER_AREA)
        u, v = self.face_pixel(slot)
        if s.face_view_jitter:   # training only: a detector's centre is a few pixels off (the face finder)
            du, dv = slot.rng.integers(-s.face_view_jitter, s.face_view_jitter + 1, size=2)
            u, v = u + float(du), v + float(dv)
        obs = {"frame": np.ascontiguousarray(small.transpose(2, 0, 1)), "face": crop_around(src, (u, v), s.face_view)}
        if s.face_range:
            obs["range"] = np.array([self.range_at(slot, (u, v))], np.float32)
        return obs

    def overview(self, renderer: mujoco.Renderer, slot: Slot, distance: float = 4.0,
                 azimuth: float | None = None, elevation: float = -30.0) -> np.ndarray:
        """An outside view (HWC) of the person and the drone (paper Fig. 4b), drone drawn."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = (slot.face + slot.pos) / 2
        cam.distance = distance
        side = math.degrees(math.atan2(slot.normal[1], slot.normal[0])) + 60.0
        cam.azimuth = side if azimuth is None else azimuth
        cam.elevation = elevation
        opt = mujoco.MjvOption()
        opt.geomgroup[DRONE_GROUP] = 1     # MuJoCo draws groups 0-2 only by default
        self._use(slot)
        renderer.update_scene(slot.data, camera=cam, scene_option=opt)
        return renderer.render().copy()


__all__ = ["FACE_HALF_SIDE", "DroneWorld", "GroundTruth", "Slot"]
