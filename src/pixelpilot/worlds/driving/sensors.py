"""Sensors of the road world: a semantic camera in CARLA's palette, an RGB camera, a LiDAR with a
bird's-eye image, a short forward radar, and the proximity lines of paper 004's r_proxi.

Semantic camera: MuJoCo's segmentation render gives each pixel the id of the geom it shows; a lookup
table maps geom ids to CARLA 0.9.13 semantic tags (the CARLA version of paper 004 section II.A.e) and
the tags to CARLA's colours, so the camera frames look like CARLA's ``CityScapesPalette`` output.
Pixels that show no geom are sky.

LiDAR: ``channels`` x ``azimuth`` rays from the roof, cast with ``mujoco.mj_multiRay`` against the
ground plane, static obstacles and traffic (not the road's paint and kerb meshes, which lie flat on
the ground), with Gaussian range noise; rays that can only meet the ground are intersected with it in
numpy instead (the same ranges, faster: :class:`Lidar`). The hits are drawn into an ego-centred
bird's-eye image (forward is up, ``bev_range`` metres to each side), brightness rising with the hit's
height so that ground returns are dim rings and obstacles bright: paper 004 Fig. 1's "2D LiDAR point
cloud image".
"""

from __future__ import annotations

import os
import threading
from typing import Any

import pixelpilot.core.gl  # noqa: F401  (before mujoco: picks the offscreen GL backend)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pixelpilot.core.errors import PixelpilotError  # noqa: E402

# CARLA 0.9.13 semantic tags and their CityScapesPalette colours (carla/Sensor/SemanticSegmentation).
CARLA_CLASSES: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("unlabeled", (0, 0, 0)),
    ("building", (70, 70, 70)),
    ("fence", (100, 40, 40)),
    ("other", (55, 90, 80)),
    ("pedestrian", (220, 20, 60)),
    ("pole", (153, 153, 153)),
    ("road_line", (157, 234, 50)),
    ("road", (128, 64, 128)),
    ("sidewalk", (244, 35, 232)),
    ("vegetation", (107, 142, 35)),
    ("vehicle", (0, 0, 142)),
    ("wall", (102, 102, 156)),
    ("traffic_sign", (220, 220, 0)),
    ("sky", (70, 130, 180)),
    ("ground", (81, 0, 81)),
    ("bridge", (150, 100, 100)),
    ("rail_track", (230, 150, 140)),
    ("guard_rail", (180, 165, 180)),
    ("traffic_light", (250, 170, 30)),
    ("static", (110, 190, 160)),
    ("dynamic", (170, 120, 50)),
    ("water", (45, 60, 150)),
    ("terrain", (145, 170, 100)),
)
CLASS_NAMES: tuple[str, ...] = tuple(n for n, _ in CARLA_CLASSES)
CLASS_ID: dict[str, int] = {n: i for i, n in enumerate(CLASS_NAMES)}
PALETTE = np.array([c for _, c in CARLA_CLASSES], dtype=np.uint8)   # (23, 3)

# Geom name prefix -> semantic tag, for the scene's geoms (scene.py names every geom this way).
PREFIX_CLASS: dict[str, str] = {
    "ground": "terrain", "road": "road", "line": "road_line", "kerb": "sidewalk", "walk": "sidewalk",
    "bld": "building", "tree": "vegetation", "pole": "pole", "parked": "vehicle", "car": "vehicle",
    "ego": "vehicle", "ped": "pedestrian", "box": "static",
}
ROAD_CLASSES = (CLASS_ID["road"], CLASS_ID["road_line"])
_IS_ROAD = np.isin(np.arange(256), ROAD_CLASSES)     # tag -> road or road line


def geom_classes(model: mujoco.MjModel) -> np.ndarray:
    """(ngeom + 1,) tag of each geom id + 1 (entry 0: no geom = sky). Unknown prefixes: 'other'."""
    lut = np.full(model.ngeom + 1, CLASS_ID["other"], dtype=np.uint8)
    lut[0] = CLASS_ID["sky"]
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        prefix = name.split("_", 1)[0]
        if prefix in PREFIX_CLASS:
            lut[g + 1] = CLASS_ID[PREFIX_CLASS[prefix]]
    return lut


_GL: dict[str, Any] = {}     # "pid": the process the contexts belong to; "local": each thread's context
_GL_LOCAL = threading.local()


def _shared_gl_context():
    """One offscreen GL context per thread, shared by every model's render context made in that thread:
    creating a context costs ~100 ms on llvmpipe, a model's MjrContext in an existing one ~5 ms, so a new
    road per reset stays cheap. Per thread, because EGL makes a context current in one thread only (a
    second thread gets EGL_BAD_ACCESS, even after the first has ended), and Ray Tune runs each trial of
    a reused worker process in a new thread. A forked child (AsyncVectorEnv) makes its own, unless the
    parent already had one: EGL hangs in a child forked after it was initialised, so that is refused
    with the fix."""
    if _GL.get("pid") != os.getpid():
        if "pid" in _GL:
            raise PixelpilotError(
                "a road world was rendered in this process's parent before it forked, and EGL cannot start "
                "again in a forked child; use AsyncVectorEnv(..., context='spawn') or make the envs only "
                "in the workers")
        _GL["pid"] = os.getpid()
    ctx = getattr(_GL_LOCAL, "ctx", None)
    if ctx is None:
        from mujoco import gl_context
        if gl_context.GLContext is None:
            raise RuntimeError("MuJoCo has no offscreen GL backend (MUJOCO_GL)")
        ctx = _GL_LOCAL.ctx = gl_context.GLContext(64, 64)
    ctx.make_current()
    return ctx


class Camera:
    """Semantic (CARLA palette) or RGB frames of one named camera of a model, for any MjData of it.

    ``hide_groups`` are geom groups left out of the picture (the ego's own body); ``segment_hide_groups``
    those left out of the segmentation render (default: the same)."""

    def __init__(self, model: mujoco.MjModel, size: int, camera: str, hide_groups=(4, 5), height: int | None = None,
                 segment_hide_groups=None):
        # size x size pixels, or size (width) x height
        self.model, self.size = model, int(size)
        self.width, self.height = self.size, int(height) if height is not None else self.size
        if self.width > model.vis.global_.offwidth or self.height > model.vis.global_.offheight:
            raise ValueError(f"camera {self.width}x{self.height} exceeds the model's offscreen buffer")
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.camera.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.camera.fixedcamid < 0:
            raise ValueError(f"the model has no camera {camera!r}")
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 1
        for g in hide_groups:
            self.option.geomgroup[g] = 0
        self.segment_option = mujoco.MjvOption()
        self.segment_option.geomgroup[:] = 1
        for g in hide_groups if segment_hide_groups is None else segment_hide_groups:
            self.segment_option.geomgroup[g] = 0
        self.lut = geom_classes(model)
        _shared_gl_context()
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50.value)
        self.scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom))
        self.rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._tags: np.ndarray | None = None

    def _render(self, data: mujoco.MjData, segment: bool) -> np.ndarray:
        _shared_gl_context()
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self.context)
        mujoco.mjv_updateScene(self.model, data, self.segment_option if segment else self.option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self.scene)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        self.scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment
        mujoco.mjr_render(self.rect, self.scene, self.context)
        mujoco.mjr_readPixels(self._rgb, None, self.rect, self.context)
        return self._rgb[::-1]                      # OpenGL rows run bottom-up

    def segment_ids(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W) int64 per pixel from MuJoCo's segmentation render: 0 background, else scene geom + 1
        (``self.scene.geoms`` says which object each is)."""
        img = self._render(data, segment=True).astype(np.int64)
        return img[..., 0] + (img[..., 1] << 8) + (img[..., 2] << 16)

    def scene_tags(self) -> np.ndarray:
        """(ngeom + 2,) semantic tag of each segmentation value of the last render (0: sky; scene geom i:
        i + 1; the last entry, sky, for out-of-range values). The scene holds the same geoms in the same
        order at every segmentation render of one camera (its model, option and categories are fixed), so the table is
        built once per scene size (geoms that are not model geoms, e.g. decor, show as 'other')."""
        n = self.scene.ngeom
        if self._tags is None or len(self._tags) != n + 2:
            tags = np.full(n + 2, CLASS_ID["sky"], dtype=np.uint8)
            geoms = self.scene.geoms
            for i in range(n):
                g = geoms[i]
                if g.segid >= 0:
                    tags[g.segid + 1] = (self.lut[g.objid + 1] if g.objtype == int(mujoco.mjtObj.mjOBJ_GEOM)
                                         else CLASS_ID["other"])
            self._tags = tags
        return self._tags

    def classes(self, data: mujoco.MjData) -> np.ndarray:
        """(S, S) uint8 semantic tag per pixel, from MuJoCo's segmentation render."""
        img = self._render(data, segment=True)
        tags = self.scene_tags()
        n = self.scene.ngeom
        if n + 1 < 256:             # ids fit the red channel (green and blue are 0): no int64 image
            return tags[img[..., 0]]
        segid = img.astype(np.int64)
        return tags[np.minimum(segid[..., 0] + (segid[..., 1] << 8) + (segid[..., 2] << 16), n + 1)]

    def rgb(self, data: mujoco.MjData) -> np.ndarray:
        """(S, S, 3) uint8 colour frame."""
        return self._render(data, segment=False).copy()

    def close(self) -> None:
        if self.context is not None:
            _shared_gl_context()
            self.context.free()
            self.context = None


def semantic_rgb(classes: np.ndarray) -> np.ndarray:
    """(..., 3) CARLA palette colours of a tag image."""
    return PALETTE[classes]


_PALETTE_CHW = np.ascontiguousarray(PALETTE.T)   # (3, 23)


def semantic_chw(classes: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """(3, H, W) CARLA palette colours of an (H, W) tag image, channels first (``semantic_rgb`` transposed),
    written into ``out`` where given."""
    return np.take(_PALETTE_CHW, classes, axis=1, out=out, mode="clip")   # "clip": no buffered copy


def ray_directions(channels: int, azimuth: int, lower_deg: float, upper_deg: float) -> np.ndarray:
    """(channels * azimuth, 3) unit rays in the sensor frame (x forward, y left, z up), channel-major."""
    elev = np.deg2rad(np.linspace(lower_deg, upper_deg, channels)) if channels > 1 else np.zeros(1)
    az = np.arange(azimuth) * (2 * np.pi / azimuth)
    ce, se = np.cos(elev)[:, None], np.sin(elev)[:, None]
    d = np.stack([ce * np.cos(az), ce * np.sin(az), np.broadcast_to(se, (channels, azimuth))], -1)
    return np.ascontiguousarray(d.reshape(-1, 3))


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi] (a few turns at most; cheaper than a floating-point remainder)."""
    return a - (2 * np.pi) * np.rint(a / (2 * np.pi))


class Lidar:
    """Rays cast from a point with a yaw; returns ranges (-1 where nothing within ``max_range``).

    ``geomgroup``: the geom groups the rays can hit; ``exclude_body``: the sensor's own body.

    ``cull=True`` gives the same ranges and geoms as casting every ray with ``mj_multiRay``, faster
    when most rays can only meet the ground: each scan first bounds, in azimuth and elevation from the
    sensor, every solid geom within range (from the corners of its bounding box), casts with MuJoCo only
    the rays inside some geom's bounds, and intersects the others with the scene's planes (the ground)
    in numpy, as MuJoCo's ``ray_plane`` does. A ray outside every solid's bounds cannot hit a solid, so
    MuJoCo would have found the same plane hit (or none); tests/driving/test_sensors.py checks it."""

    def __init__(self, model: mujoco.MjModel, directions: np.ndarray, max_range: float,
                 geomgroup=(1, 1, 1, 0, 0, 0), exclude_body: int = -1, noise_std: float = 0.0, cull: bool = False):
        self.model = model
        self.dirs = np.ascontiguousarray(directions, dtype=np.float64)
        self.n = len(self.dirs)
        self.max_range = float(max_range)
        self.geomgroup = np.array(geomgroup, dtype=np.uint8)
        self.exclude_body = int(exclude_body)
        self.noise_std = float(noise_std)
        self._vec = np.zeros((self.n, 3))
        self._geom = np.zeros(self.n, dtype=np.int32)
        self._dist = np.zeros(self.n)
        self.cull = bool(cull) and self._prepare_cull()
        self.cast_share = 1.0            # share of the last scan's rays cast with mj_multiRay

    def _prepare_cull(self) -> bool:
        """Geoms the rays can hit (MuJoCo's ray_eliminate with flg_static=1; the installed MuJoCo, 4.0,
        leaves planes of unselected groups out too) split into planes and solids; the rays' elevations and
        azimuths factored into unique values. False where a heightfield can be hit."""
        m = self.model
        g = np.arange(m.ngeom)
        matid = m.geom_matid
        alpha = m.geom_rgba[:, 3].copy()
        alpha[matid >= 0] = m.mat_rgba[matid[matid >= 0], 3]
        group = np.clip(m.geom_group, 0, len(self.geomgroup) - 1)
        flat = (m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE) | (m.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD)
        ok = (m.geom_bodyid != self.exclude_body) & (alpha != 0) & (self.geomgroup[group] != 0)
        if (ok & (m.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD)).any():
            return False
        self._planes = g[ok & flat]
        self._solids = g[ok & ~flat]
        aabb = m.geom_aabb[self._solids]
        signs = np.array([[(k >> i) & 1 for i in range(3)] for k in range(8)], dtype=np.float64) * 2 - 1
        self._corners = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]        # (G, 8, 3) geom frame
        self._box_centre, self._box_half = aabb[:, :3], aabb[:, 3:]
        self._box_radius = np.linalg.norm(aabb[:, 3:], axis=1)
        self._box_offset = bool(np.any(aabb[:, :3]))
        self._reach_sq = (self.max_range + self._box_radius) ** 2   # a box nearer than this can be hit
        d = self.dirs
        el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
        az = np.arctan2(d[:, 1], d[:, 0])
        # rounded to 1e-10 rad (under the bounds' 1e-9 margin): one value per channel and per azimuth step,
        # not one per floating-point variant of it (37 x 503 at 16 x 360 rays unrounded)
        self._el, self._el_idx = np.unique(np.round(el, 10), return_inverse=True)
        self._az, self._az_idx = np.unique(np.round(az, 10), return_inverse=True)
        return True

    def _candidates(self, data: mujoco.MjData, origin: np.ndarray, yaw: float) -> np.ndarray:
        """(n,) True for the rays whose direction lies inside the angular bounds of a solid within range."""
        ids = self._solids
        mat = data.geom_xmat[ids].reshape(-1, 3, 3)
        offset = data.geom_xpos[ids] - origin                # geom frames from the sensor
        centre = offset + np.einsum("gij,gj->gi", mat, self._box_centre) if self._box_offset else offset
        near = (centre * centre).sum(1) <= self._reach_sq
        if not near.any():
            return np.zeros(self.n, dtype=bool)
        mat, offset, centre = mat[near], offset[near], centre[near]
        rel = self._corners[near] @ mat.transpose(0, 2, 1) + offset[:, None]                   # (G, 8, 3) corners
        z_lo, z_hi = rel[..., 2].min(1), rel[..., 2].max(1)
        rho_hi = np.hypot(rel[..., 0], rel[..., 1]).max(1)
        # nearest horizontal distance to the box: exact for upright geoms (their box is a rectangle seen
        # from above), else from the bounding sphere
        local = (-offset[:, None] @ mat)[:, 0] - self._box_centre[near]                         # sensor in box frame
        gap = np.maximum(np.abs(local[:, :2]) - self._box_half[near][:, :2], 0.0)
        upright = np.abs(mat[:, 2, 2]) == 1.0               # turned about z only (exactly, as from a yaw)
        rho_lo = np.where(upright, np.hypot(gap[:, 0], gap[:, 1]),
                          np.maximum(np.hypot(centre[:, 0], centre[:, 1]) - self._box_radius[near], 0.0))
        # elevation rises with height and, above the sensor, falls with distance (below it, rises)
        el_hi = np.arctan2(z_hi, np.where(z_hi >= 0, rho_lo, rho_hi))
        el_lo = np.arctan2(z_lo, np.where(z_lo >= 0, rho_hi, rho_lo))
        # azimuths: the box's corners seen from above, relative to its centre's direction (the sensor is
        # outside the box's shadow, so they span less than pi); every azimuth where it is above the sensor
        phi = np.arctan2(centre[:, 1], centre[:, 0])
        dev = _wrap(np.arctan2(rel[..., 1], rel[..., 0]) - phi[:, None])
        eps = 1e-9
        start = phi + dev.min(1) - eps - yaw                  # sensor-frame azimuth where the bounds begin
        width = np.where(rho_lo <= 0, 7.0, dev.max(1) - dev.min(1) + 2 * eps)   # 7 > 2 pi: all around
        el_in = (self._el[None] >= el_lo[:, None] - eps) & (self._el[None] <= el_hi[:, None] + eps)   # (G, E)
        turn = self._az[None] - start[:, None]
        turn -= (2 * np.pi) * np.floor(turn / (2 * np.pi))    # into [0, 2 pi)
        az_in = turn <= width[:, None]                                                            # (G, A)
        hit = el_in.T.astype(np.float32) @ az_in.astype(np.float32) > 0                           # (E, A)
        return hit[self._el_idx, self._az_idx]

    def _planes_hit(self, data: mujoco.MjData, origin: np.ndarray, v: np.ndarray, dist: np.ndarray,
                    geom: np.ndarray) -> None:
        """Nearest hits of rays ``v`` on the planes, in place (MuJoCo's ray_plane, geoms in id order)."""
        for p in self._planes:
            mat = data.geom_xmat[p].reshape(3, 3)
            lpnt = mat.T @ (origin - data.geom_xpos[p])
            lvec = v @ mat                                           # mat' * vec for each ray
            size = self.model.geom_size[p]
            with np.errstate(divide="ignore", invalid="ignore"):
                x = -lpnt[2] / lvec[:, 2]
                ok = (lvec[:, 2] <= -mujoco.mjMINVAL) & (x >= 0)
                if size[0] > 0:
                    ok &= np.abs(lpnt[0] + x * lvec[:, 0]) <= size[0]
                if size[1] > 0:
                    ok &= np.abs(lpnt[1] + x * lvec[:, 1]) <= size[1]
            better = ok & ((x < dist) | (dist < 0))
            dist[better], geom[better] = x[better], p

    def scan(self, data: mujoco.MjData, origin: np.ndarray, yaw: float,
             rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(ranges (n,), geom ids (n,)) for the sensor at ``origin`` turned by ``yaw`` about z."""
        c, s = np.cos(yaw), np.sin(yaw)
        d = self.dirs
        v = self._vec
        v[:, 0] = c * d[:, 0] - s * d[:, 1]
        v[:, 1] = s * d[:, 0] + c * d[:, 1]
        v[:, 2] = d[:, 2]
        origin = np.asarray(origin, dtype=np.float64)
        if self.cull:
            dist, geom = np.full(self.n, -1.0), np.full(self.n, -1, dtype=np.int32)
            self._planes_hit(data, origin, v, dist, geom)
            cast = np.flatnonzero(self._candidates(data, origin, yaw))
            self.cast_share = len(cast) / max(self.n, 1)
            if len(cast):
                k = len(cast)
                mujoco.mj_multiRay(self.model, data, origin, np.ascontiguousarray(v[cast]).reshape(-1),
                                   self.geomgroup, 1, self.exclude_body, self._geom[:k], self._dist[:k], None, k,
                                   self.max_range)
                dist[cast], geom[cast] = self._dist[:k], self._geom[:k]
        else:
            mujoco.mj_multiRay(self.model, data, origin, v.reshape(-1), self.geomgroup,
                               1, self.exclude_body, self._geom, self._dist, None, self.n, self.max_range)
            dist, geom = self._dist.copy(), self._geom.copy()
        miss = (dist < 0) | (dist > self.max_range)
        if self.noise_std > 0 and rng is not None:
            dist = dist + rng.normal(0.0, self.noise_std, self.n)
        dist[miss] = -1.0
        return dist, geom


def bev_image(points: np.ndarray, heights: np.ndarray, size: int, half_extent: float,
              max_height: float = 2.5) -> np.ndarray:
    """(size, size) uint8 bird's-eye image of sensor-frame points (x forward, y left): ego at the centre,
    forward up; brightness 60 at ground height rising to 255 at ``max_height`` (higher hits win)."""
    img = np.zeros(size * size, dtype=np.uint8)
    if len(points) == 0:
        return img.reshape(size, size)
    scale = size / (2.0 * half_extent)
    row = np.floor((half_extent - points[:, 0]) * scale).astype(np.int64)
    col = np.floor((half_extent - points[:, 1]) * scale).astype(np.int64)
    ok = (row >= 0) & (row < size) & (col >= 0) & (col < size)
    val = np.clip(60.0 + 195.0 * heights[ok] / max_height, 60.0, 255.0).astype(np.uint8)
    np.maximum.at(img, row[ok] * size + col[ok], val)    # brighter (higher) points win
    return img.reshape(size, size)


def line_pixels(size: int, angles_deg, length: float) -> list[np.ndarray]:
    """Flat pixel indices of straight lines from the image's bottom centre, ``angles_deg`` from the
    vertical (negative = left), ``length`` as a share of the image height."""
    out = []
    n = max(2, int(np.ceil(length * size)))
    t = np.linspace(0.0, length * size, n)
    for a in np.deg2rad(np.asarray(angles_deg, dtype=np.float64)):
        r = np.clip(np.round(size - 1 - t * np.cos(a)), 0, size - 1).astype(np.int64)
        c = np.clip(np.round((size - 1) / 2 + t * np.sin(a)), 0, size - 1).astype(np.int64)
        out.append(np.unique(r * size + c))
    return out


def lines_blocked(classes: np.ndarray, lines: list[np.ndarray], min_pixels: int = 1) -> np.ndarray:
    """(L,) True where a proximity line crosses at least ``min_pixels`` non-road pixels."""
    flat = classes.reshape(-1)
    return np.array([np.count_nonzero(~_IS_ROAD[flat[ln]]) >= min_pixels for ln in lines])


__all__ = ["CARLA_CLASSES", "CLASS_ID", "CLASS_NAMES", "PALETTE", "PREFIX_CLASS", "Camera", "Lidar",
           "bev_image", "geom_classes", "line_pixels", "lines_blocked", "ray_directions", "semantic_chw",
           "semantic_rgb"]
