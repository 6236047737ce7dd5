"""MJCF of a road world: road surface, markings, kerbs, pavements, props, traffic, pedestrians, ego.

Geom names start with the prefix that :mod:`sensors` maps to a CARLA tag (``road_``, ``line_``,
``kerb_``, ``walk_``, ``bld_``, ``tree_``, ``pole_``, ``parked_``, ``car_``, ``ped_``, ``ego_``,
``ground``). Geom groups say who sees and touches what:

- 0 ground plane: cameras and LiDAR;
- 1 static obstacles (buildings, trees, poles, parked cars): cameras, LiDAR, radar, ego contacts;
- 2 traffic and pedestrians (mocap bodies moved by :mod:`traffic`): the same;
- 3 road paint, kerbs and pavements (flat meshes): cameras only;
- 4 the ego (a body on x/y slide and yaw hinge joints, so MuJoCo reports its contacts with the world
  and with mocap bodies): hidden from its own cameras;
- 5 with ``SceneSpec.merged_props``: group 1's props again, one mesh per semantic class, which the
  segmentation render draws instead of group 1 (4 geoms instead of ~100: llvmpipe's cost is mostly
  per geom); no contacts, no rays, not in colour frames.

Contacts only happen between the ego (contype 2) and obstacles (conaffinity 2); the model is never
stepped: poses are written, then ``mj_kinematics``, ``mj_camlight`` and ``mj_collision`` run.
Rendering is set up for CPUs (Mesa llvmpipe): no shadows, no offscreen multisampling, coarse
tessellation. ``statistic extent`` is fixed so that the clip planes are in metres (znear 0.1 m,
zfar 120 m) whatever the road's length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pixelpilot.worlds.driving.roads import Road
from pixelpilot.worlds.driving.vehicle import EGO_DIMENSIONS

CAR_LENGTH, CAR_WIDTH = 4.5, 1.9
PED_RADIUS = 0.28
CAR_COLOURS = ((0.75, 0.1, 0.1), (0.1, 0.2, 0.6), (0.85, 0.85, 0.85), (0.1, 0.1, 0.1), (0.5, 0.5, 0.55),
               (0.9, 0.7, 0.1), (0.15, 0.45, 0.2))
# traffic drawn as mobile robots (the robot world, paper 003): hues no car has, so a robot and a parked car
# differ in colour as well as in shape
ROBOT_COLOURS = ((1.0, 0.45, 0.0), (0.3, 0.8, 0.9), (0.6, 0.85, 0.2), (0.8, 0.25, 0.65))
VEHICLE_LOOKS = ("car", "robot")
HIDDEN_Z = -50.0  # where inactive actors wait (below the ground)
CAMERA_HEIGHT_M = 1.6  # the ego's cameras (front, side, rig) above the ground


@dataclass(frozen=True)
class SceneSpec:
    vehicles: int = 12
    pedestrians: int = 6
    camera_size: int = 64
    fov_deg: float = 90.0
    camera_pitch_deg: float = 8.0       # downward
    lidar_height: float = 1.9
    rig_yaws_deg: tuple[float, ...] = ()  # extra ego cameras "rig0", "rig1", ... turned by these yaws (left +)
    rig_fovy_deg: float = 60.0
    offscreen: tuple[int, int] = (0, 0)   # (width, height) of the offscreen buffer at least (rig cameras)
    vehicle_look: str = "car"             # traffic drawn as cars or as mobile robots (same footprint and contacts)
    merged_props: bool = False            # the semantic camera draws the props as one mesh per class (faster)


def _fmt(a: np.ndarray) -> str:
    return " ".join(f"{v:.3f}" for v in np.asarray(a).reshape(-1))


# The road's strips (surface, lines, kerbs, pavements) are drawn with fewer rows than the centreline's
# 1 m samples: a new row where the heading has turned by MESH_TURN_DEG or every MESH_STEP_M on straights.
# The chords then stray at most R (1 - cos(turn)) from the centreline's polyline, 2 cm at the tightest
# radius (35 m), well under a pixel at 150 px; the strips had ~7,600 triangles per road, ~2,100 now
# (with the geoms' count, what llvmpipe's render cost here; BENCHMARKS "Driving").
MESH_TURN_DEG = 2.0
MESH_STEP_M = 20.0


def _samples(road: Road, s0: float, s1: float) -> np.ndarray:
    """Arc lengths of the rows of a strip from s0 to s1: both ends and the centreline samples between
    them where the heading's 2-degree bin or the 20 m bin changes."""
    inner = (road.s > s0) & (road.s < s1)
    s, h = road.s[inner], road.heading[inner]
    turn = np.floor(np.concatenate([[np.interp(s0, road.s, road.heading)], h]) / np.deg2rad(MESH_TURN_DEG))
    step = np.floor(np.concatenate([[s0], s]) / MESH_STEP_M)
    keep = (np.diff(turn) != 0) | (np.diff(step) != 0)
    return np.concatenate([[s0], s[keep], [s1]])


def prism_mesh(road: Road, s0: float, s1: float, d0: float, d1: float, z0: float, z1: float):
    """Vertices and faces of a strip along the road between offsets d0 < d1, from z0 up to z1:
    the top face and both long sides (z0 == z1: the top face only)."""
    s = _samples(road, s0, s1)
    n = len(s)
    xr, yr, _ = road.frenet_to_world(s, np.full(n, d0))
    xl, yl, _ = road.frenet_to_world(s, np.full(n, d1))
    if z1 - z0 < 1e-6:
        v = np.stack([np.stack([xr, yr, np.full(n, z1)], -1), np.stack([xl, yl, np.full(n, z1)], -1)], 1)
        k = np.arange(n - 1) * 2
        f = np.concatenate([np.stack([k, k + 2, k + 3], -1), np.stack([k, k + 3, k + 1], -1)])
        return v.reshape(-1, 3), f
    v = np.stack([np.stack([xr, yr, np.full(n, z0)], -1), np.stack([xr, yr, np.full(n, z1)], -1),
                  np.stack([xl, yl, np.full(n, z1)], -1), np.stack([xl, yl, np.full(n, z0)], -1)], 1)
    k = np.arange(n - 1) * 4
    f = np.concatenate([
        np.stack([k + 1, k + 5, k + 6], -1), np.stack([k + 1, k + 6, k + 2], -1),   # top
        np.stack([k + 0, k + 4, k + 5], -1), np.stack([k + 0, k + 5, k + 1], -1),   # right side
        np.stack([k + 3, k + 2, k + 6], -1), np.stack([k + 3, k + 6, k + 7], -1),   # left side
    ])
    return v.reshape(-1, 3), f


def quads_mesh(road: Road, s0, s1, d0, d1, z: float):
    """One flat mesh of many small quads (dashes, zebra stripes), each from its end points."""
    s0, s1, d0, d1 = (np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (s0, s1, d0, d1))
    corners = [road.frenet_to_world(s, d)[:2] for s, d in ((s0, d0), (s1, d0), (s1, d1), (s0, d1))]
    v = np.stack([np.stack([x, y, np.full(len(s0), z)], -1) for x, y in corners], 1)   # (Q, 4, 3)
    k = np.arange(len(s0)) * 4
    f = np.concatenate([np.stack([k, k + 1, k + 2], -1), np.stack([k, k + 2, k + 3], -1)])
    return v.reshape(-1, 3), f


def _intervals(road: Road, s0: float, s1: float, gaps: np.ndarray, half: float) -> list[tuple[float, float]]:
    """[s0, s1] minus [g - half, g + half] for each gap centre."""
    out, cur = [], s0
    for g in np.sort(gaps):
        a, b = g - half, g + half
        if b <= cur or a >= s1:
            continue
        if a > cur:
            out.append((cur, a))
        cur = max(cur, b)
    if cur < s1:
        out.append((cur, s1))
    return [(a, b) for a, b in out if b - a > 0.5]


def _mesh_geom(assets: list, geoms: list, name: str, verts: np.ndarray, faces: np.ndarray, material: str,
               group: int = 3) -> None:
    if len(faces) == 0:
        return
    assets.append(f'<mesh name="m_{name}" vertex="{_fmt(verts)}" face="{" ".join(map(str, faces.reshape(-1)))}" '
                  'inertia="shell"/>')
    geoms.append(f'<geom name="{name}" type="mesh" mesh="m_{name}" material="{material}" group="{group}" '
                 'contype="0" conaffinity="0"/>')


def _box(name, pos, yaw, size, rgba, group, solid=True) -> str:
    col = 'contype="0" conaffinity="2"' if solid else 'contype="0" conaffinity="0"'
    return (f'<geom name="{name}" type="box" pos="{_fmt(pos)}" euler="0 0 {np.rad2deg(yaw):.2f}" '
            f'size="{_fmt(size)}" rgba="{_fmt(rgba)} 1" group="{group}" {col}/>')


def _outward(verts: np.ndarray, faces: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Faces of convex pieces wound counter-clockwise seen from outside (MuJoCo culls back faces): each
    face turned where its normal points towards ``centres`` (one centre per face: its piece's)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    inward = (np.cross(b - a, c - a) * ((a + b + c) / 3 - centres)).sum(1) < 0
    out = faces.copy()
    out[inward] = faces[inward][:, [0, 2, 1]]
    return out


def _pieces(unit_verts: np.ndarray, unit_faces: np.ndarray, centres, scales, yaws) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of many copies of a unit shape (centred at the origin), each scaled, turned about z and
    moved: (P, 3) centres, (P, 3) scales, (P,) yaws."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    scales = np.asarray(scales, dtype=np.float64).reshape(-1, 3)
    yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
    c, sn = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    v = unit_verts[None] * scales[:, None]                                   # (P, V, 3)
    v = np.stack([c * v[..., 0] - sn * v[..., 1], sn * v[..., 0] + c * v[..., 1], v[..., 2]], -1) + centres[:, None]
    nv = len(unit_verts)
    faces = (unit_faces[None] + nv * np.arange(len(centres))[:, None, None]).reshape(-1, 3)
    verts = v.reshape(-1, 3)
    return verts, _outward(verts, faces, np.repeat(centres, len(unit_faces), axis=0))


def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[(k >> i) & 1 for i in range(3)] for k in range(8)], dtype=np.float64) * 2 - 1
    f = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    return v, f


def _unit_cylinder(slices: int = 8) -> tuple[np.ndarray, np.ndarray]:
    a = np.arange(slices) * (2 * np.pi / slices)
    ring = np.stack([np.cos(a), np.sin(a)], -1)
    v = np.concatenate([np.c_[ring, -np.ones(slices)], np.c_[ring, np.ones(slices)], [[0, 0, -1], [0, 0, 1]]])
    i, j = np.arange(slices), (np.arange(slices) + 1) % slices
    n = slices
    f = np.concatenate([np.stack([i, j, n + j], -1), np.stack([i, n + j, n + i], -1),
                        np.stack([np.full(n, 2 * n), j, i], -1), np.stack([np.full(n, 2 * n + 1), n + i, n + j], -1)])
    return v, f


def _unit_sphere(slices: int = 8, stacks: int = 4) -> tuple[np.ndarray, np.ndarray]:
    lat = -np.pi / 2 + np.pi * np.arange(1, stacks) / stacks                   # the rings between the poles
    a = np.arange(slices) * (2 * np.pi / slices)
    rings = np.stack([np.cos(lat)[:, None] * np.cos(a), np.cos(lat)[:, None] * np.sin(a),
                      np.broadcast_to(np.sin(lat)[:, None], (stacks - 1, slices))], -1).reshape(-1, 3)
    v = np.concatenate([rings, [[0, 0, -1], [0, 0, 1]]])
    south, north = len(rings), len(rings) + 1
    i, j = np.arange(slices), (np.arange(slices) + 1) % slices
    f = [np.stack([np.full(slices, south), j, i], -1),
         np.stack([np.full(slices, north), (stacks - 2) * slices + i, (stacks - 2) * slices + j], -1)]
    for r in range(stacks - 2):
        lo, hi = r * slices, (r + 1) * slices
        f += [np.stack([lo + i, lo + j, hi + j], -1), np.stack([lo + i, hi + j, hi + i], -1)]
    return v, np.concatenate(f)


class _Meshes:
    """Meshes gathered by geom name and emitted as one mesh geom each: the road's strips as 5 geoms
    instead of ~30 (llvmpipe's render cost is mostly per geom), one material per geom as before; the
    merged props likewise."""

    def __init__(self, group: int = 3):
        self.group = group
        self.parts: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray]]] = {}

    def add(self, prefix: str, material: str, verts: np.ndarray, faces: np.ndarray, name: str | None = None) -> None:
        """Add to geom ``name`` (default ``prefix_material``; the prefix gives its semantic tag)."""
        if len(faces):
            self.parts.setdefault((name or f"{prefix}_{material}", material), []).append((verts, faces))

    def emit(self, assets: list, g: list) -> None:
        for (name, material), parts in self.parts.items():
            offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
            verts = np.concatenate([v for v, _ in parts])
            faces = np.concatenate([f + o for (_, f), o in zip(parts, offsets)])
            _mesh_geom(assets, g, name, verts, faces, material, group=self.group)


def _markings(road: Road, strips: _Meshes) -> None:
    """Solid centre line (two-way roads), dashed lines between lanes of one direction, solid lines
    between the outer lanes and the parking strips, zebra crossings."""
    sp, L = road.spec, road.length
    w, nf, nb = sp.lane_width, sp.lanes_forward, sp.lanes_backward
    solid = [(-nf * w, 0.12), (nb * w, 0.12)]
    if nb > 0 and nf > 0:
        solid += [(-0.12, 0.1), (0.12, 0.1)]
    for i, (dc, lw) in enumerate(solid):
        strips.add("line", "white" if abs(dc) > 0.5 else "yellow",
                   *prism_mesh(road, 0.0, L, dc - lw / 2, dc + lw / 2, 0.03, 0.03))
    dash0 = np.arange(0.0, L - 3.0, 9.0)
    keep = ~road.in_gap(dash0 + 1.5, 2.0)
    dash_d = [-(i + 1) * w for i in range(nf - 1)] + [(j + 1) * w for j in range(nb - 1)]
    if dash_d and keep.any():
        s0 = np.tile(dash0[keep], len(dash_d))
        dd = np.repeat(dash_d, keep.sum())
        strips.add("line", "white", *quads_mesh(road, s0, s0 + 3.0, dd - 0.06, dd + 0.06, 0.03))
    if len(road.crosswalks):
        stripes = np.arange(sp.edge_right + 0.5, sp.edge_left - 0.5, 1.0)
        cs = np.repeat(road.crosswalks, len(stripes))
        dz = np.tile(stripes, len(road.crosswalks))
        strips.add("line", "white", *quads_mesh(road, cs - 1.5, cs + 1.5, dz, dz + 0.5, 0.03))


def _pavements(road: Road, strips: _Meshes) -> None:
    """Kerbs and pavements broken by side streets; side streets with their own pavements, 40 m long."""
    sp, L = road.spec, road.length
    half = sp.side_street_width / 2
    for side, edge in ((-1, sp.edge_right), (1, sp.edge_left)):
        a, b = abs(edge), abs(edge) + sp.kerb_width
        c = b + sp.sidewalk_width
        for k, (s0, s1) in enumerate(_intervals(road, 0.0, L, road.junctions, half)):
            lo, hi = sorted((side * a, side * b))
            strips.add("kerb", "kerb", *prism_mesh(road, s0, s1, lo, hi, 0.0, sp.kerb_height))
            lo, hi = sorted((side * b, side * c))
            strips.add("walk", "pavement", *prism_mesh(road, s0, s1, lo, hi, 0.0, sp.kerb_height - 0.01))
    for j, sj in enumerate(road.junctions):
        for side, edge in ((-1, sp.edge_right), (1, sp.edge_left)):
            x, y, h = road.frenet_to_world(sj, side * (abs(edge) + 20.0))
            strips.add("road", "asphalt", *_pieces(*_unit_box(), (x, y, 0.01), (half, 20.0 + 0.5, 0.01), h))
            for off in (-1, 1):
                x, y, _ = road.frenet_to_world(sj + off * (half + sp.sidewalk_width / 2),
                                               side * (abs(edge) + sp.kerb_width + 20.0 + sp.sidewalk_width / 2))
                strips.add("walk", "pavement", *_pieces(*_unit_box(), (x, y, sp.kerb_height / 2),
                                                         (sp.sidewalk_width / 2, 20.0, sp.kerb_height / 2), h))


def _merged_props(road: Road, assets: list, g: list) -> None:
    """The props once more, as one mesh per semantic class (group 5, no contacts, no rays): what the
    semantic camera draws instead of group 1's ~100 primitives. Tessellated as MuJoCo draws the
    primitives here (8 slices, 4 stacks); llvmpipe's cost is mostly per geom (~6 us each, measured)."""
    pr = road.props
    box, cyl, sph = _unit_box(), _unit_cylinder(), _unit_sphere()
    meshes = _Meshes(group=5)

    def add(prefix: str, shape, centres, scales, yaws) -> None:
        meshes.add(prefix, "pavement", *_pieces(*shape, centres, scales, yaws), name=f"{prefix}_merged")

    if len(pr.buildings):
        s, _, d, length, depth, height, _ = pr.buildings.T
        x, y, h = road.frenet_to_world(s, d)
        add("bld", box, np.stack([x, y, height / 2], -1), np.stack([length / 2, depth / 2, height / 2], -1), h)
    if len(pr.trees):
        s, d, scale = pr.trees.T
        x, y, _ = road.frenet_to_world(s, d)
        add("tree", cyl, np.stack([x, y, 1.4 * scale], -1), np.stack([0.18 * scale, 0.18 * scale, 1.4 * scale], -1),
            np.zeros_like(s))
        add("tree", sph, np.stack([x, y, 3.8 * scale], -1), np.stack([1.6 * scale, 1.6 * scale, 1.4 * scale], -1),
            np.zeros_like(s))
    if len(pr.poles):
        s, d = pr.poles.T
        x, y, _ = road.frenet_to_world(s, d)
        k = len(s)
        add("pole", cyl, np.stack([x, y, np.full(k, 3.5)], -1), np.tile([0.1, 0.1, 3.5], (k, 1)), np.zeros(k))
    if len(pr.parked):
        s, d, _ = pr.parked.T
        x, y, h = road.frenet_to_world(s, d)
        k = len(s)
        add("parked", box, np.stack([x, y, np.full(k, 0.65)], -1),
            np.tile([CAR_LENGTH / 2, CAR_WIDTH / 2, 0.4], (k, 1)), h)
        add("parked", box, np.stack([x - 0.3 * np.cos(h), y - 0.3 * np.sin(h), np.full(k, 1.3)], -1),
            np.tile([1.2, CAR_WIDTH / 2 - 0.1, 0.3], (k, 1)), h)
    meshes.emit(assets, g)


def _prop_geoms(road: Road, g: list) -> None:
    """Buildings, trees, street lights and parked cars (group 1: seen by every sensor, solid for the ego)."""
    pr = road.props
    for i, (s, side, d, length, depth, height, tint) in enumerate(pr.buildings):
        x, y, h = road.frenet_to_world(s, d)
        shade = 0.35 + 0.4 * tint
        g.append(_box(f"bld_{i}", (x, y, height / 2), h, (length / 2, depth / 2, height / 2),
                      (shade, shade * 0.95, shade * 0.9), 1))
    for i, (s, d, scale) in enumerate(pr.trees):
        x, y, _ = road.frenet_to_world(s, d)
        g.append(f'<geom name="tree_trunk{i}" type="cylinder" pos="{x:.3f} {y:.3f} {1.4 * scale:.3f}" '
                 f'size="{0.18 * scale:.3f} {1.4 * scale:.3f}" rgba="0.35 0.25 0.15 1" group="1" '
                 'contype="0" conaffinity="2"/>')
        g.append(f'<geom name="tree_crown{i}" type="ellipsoid" pos="{x:.3f} {y:.3f} {3.8 * scale:.3f}" '
                 f'size="{1.6 * scale:.3f} {1.6 * scale:.3f} {1.4 * scale:.3f}" rgba="0.2 0.45 0.15 1" group="1" '
                 'contype="0" conaffinity="2"/>')
    for i, (s, d) in enumerate(pr.poles):
        x, y, h = road.frenet_to_world(s, d)
        g.append(f'<geom name="pole_{i}" type="cylinder" pos="{x:.3f} {y:.3f} 3.5" size="0.1 3.5" '
                 'rgba="0.45 0.45 0.48 1" group="1" contype="0" conaffinity="2"/>')
    for i, (s, d, tint) in enumerate(pr.parked):
        x, y, h = road.frenet_to_world(s, d)
        rgb = CAR_COLOURS[int(tint * len(CAR_COLOURS)) % len(CAR_COLOURS)]
        g.append(_box(f"parked_body{i}", (x, y, 0.65), h, (CAR_LENGTH / 2, CAR_WIDTH / 2, 0.4), rgb, 1))
        g.append(_box(f"parked_cabin{i}", (x - 0.3 * np.cos(h), y - 0.3 * np.sin(h), 1.3), h,
                      (1.2, CAR_WIDTH / 2 - 0.1, 0.3), (0.1, 0.12, 0.15), 1))


def road_geoms(road: Road, merged_props: bool = False) -> tuple[list[str], list[str]]:
    """Assets and static geoms of the road, its markings, pavements and props (with ``merged_props``, the
    props also as one group-5 mesh per class, for the semantic camera)."""
    assets: list[str] = []
    g: list[str] = []
    sp = road.spec
    strips = _Meshes()
    strips.add("road", "asphalt", *prism_mesh(road, 0.0, road.length, sp.edge_right, sp.edge_left, 0.02, 0.02))
    _markings(road, strips)
    _pavements(road, strips)
    strips.emit(assets, g)
    _prop_geoms(road, g)
    if merged_props:
        _merged_props(road, assets, g)
    return assets, g


def _robot_body(i: int) -> str:
    """A mobile robot on the car's footprint (its contact box is the same): a low deck on four wheels,
    a mast with a sensor head, in one of ``ROBOT_COLOURS``; every geom is named ``car_<part><i>``, so
    the detector's labels see one object. Only the deck collides."""
    rgb = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
    visual = 'group="2" contype="0" conaffinity="0"'
    parts = [f'<geom name="car_body{i}" type="box" pos="0 0 0.6" size="{CAR_LENGTH / 2} {CAR_WIDTH / 2} 0.3" '
             f'rgba="{_fmt(rgb)} 1" group="2" contype="0" conaffinity="2"/>',
             f'<geom name="car_mast{i}" type="cylinder" pos="0.9 0 1.25" size="0.07 0.35" rgba="0.8 0.8 0.8 1" {visual}/>',
             f'<geom name="car_head{i}" type="cylinder" pos="0.9 0 1.68" size="0.32 0.1" rgba="0.08 0.08 0.1 1" {visual}/>']
    for name, x, y in (("wheelfl", 1.4, 1), ("wheelfr", 1.4, -1), ("wheelrl", -1.4, 1), ("wheelrr", -1.4, -1)):
        parts.append(f'<geom name="car_{name}{i}" type="cylinder" pos="{x} {y * (CAR_WIDTH / 2 + 0.05):.3f} 0.3" '
                     f'zaxis="0 1 0" size="0.3 0.1" rgba="0.1 0.1 0.1 1" {visual}/>')
    return f'<body name="car{i}" mocap="true" pos="0 0 {HIDDEN_Z}">' + "".join(parts) + "</body>"


def actor_bodies(n_vehicles: int, n_peds: int, look: str = "car") -> list[str]:
    out = []
    for i in range(n_vehicles):
        if look == "robot":
            out.append(_robot_body(i))
            continue
        rgb = CAR_COLOURS[i % len(CAR_COLOURS)]
        out.append(f'<body name="car{i}" mocap="true" pos="0 0 {HIDDEN_Z}">'
                   f'<geom name="car_body{i}" type="box" pos="0 0 0.65" size="{CAR_LENGTH / 2} {CAR_WIDTH / 2} 0.4" '
                   f'rgba="{_fmt(rgb)} 1" group="2" contype="0" conaffinity="2"/>'
                   f'<geom name="car_cabin{i}" type="box" pos="-0.3 0 1.3" size="1.2 {CAR_WIDTH / 2 - 0.1} 0.3" '
                   'rgba="0.1 0.12 0.15 1" group="2" contype="0" conaffinity="2"/></body>')
    for i in range(n_peds):
        out.append(f'<body name="ped{i}" mocap="true" pos="0 0 {HIDDEN_Z}">'
                   f'<geom name="ped_body{i}" type="capsule" pos="0 0 0.85" size="{PED_RADIUS} 0.55" '
                   'rgba="0.2 0.3 0.6 1" group="2" contype="0" conaffinity="2"/>'
                   f'<geom name="ped_head{i}" type="sphere" pos="0 0 1.62" size="0.14" rgba="0.85 0.65 0.5 1" '
                   'group="2" contype="0" conaffinity="2"/></body>')
    return out


def _side_cameras(x: float, pitch: float, fov: float) -> str:
    """Front cameras turned 45 degrees left and right (for worlds with several vision sensors)."""
    out = []
    for name, yaw in (("front_left", np.pi / 4), ("front_right", -np.pi / 4)):
        c, s = np.cos(yaw), np.sin(yaw)
        # x axis of the image: the camera's right = (sin yaw, -cos yaw, 0); y axis: up, tilted by the pitch
        out.append(f'<camera name="{name}" pos="{x:.3f} 0 {CAMERA_HEIGHT_M}" xyaxes="{s:.4f} {-c:.4f} 0 '
                   f'{np.sin(pitch) * c:.4f} {np.sin(pitch) * s:.4f} {np.cos(pitch):.4f}" fovy="{fov}"/>')
    return "".join(out)


def _rig_cameras(x: float, pitch: float, spec: SceneSpec) -> str:
    """A ring of cameras ``rig0``, ``rig1``, ... at ``rig_yaws_deg`` (worlds with many vision sensors)."""
    out = []
    for i, yaw in enumerate(np.deg2rad(np.asarray(spec.rig_yaws_deg, dtype=np.float64))):
        c, s = np.cos(yaw), np.sin(yaw)
        out.append(f'<camera name="rig{i}" pos="{x:.3f} 0 {CAMERA_HEIGHT_M}" xyaxes="{s:.4f} {-c:.4f} 0 '
                   f'{np.sin(pitch) * c:.4f} {np.sin(pitch) * s:.4f} {np.cos(pitch):.4f}" '
                   f'fovy="{spec.rig_fovy_deg}"/>')
    return "".join(out)


def ego_body(spec: SceneSpec) -> str:
    length, width, _ = EGO_DIMENSIONS
    cam_x = 0.2 * length
    pitch = spec.camera_pitch_deg
    # camera looks along +x (MuJoCo cameras look along their -z): xyaxes = (0,-1,0) and (sin p, 0, cos p)
    p = np.deg2rad(pitch)
    return (f'<body name="ego" pos="0 0 0">'
            '<joint name="ego_x" type="slide" axis="1 0 0"/><joint name="ego_y" type="slide" axis="0 1 0"/>'
            '<joint name="ego_yaw" type="hinge" axis="0 0 1"/>'
            f'<geom name="ego_body" type="box" pos="0 0 0.7" size="{length / 2} {width / 2} 0.4" '
            'rgba="0.9 0.9 0.95 1" group="4" contype="2" conaffinity="0" mass="1500"/>'
            f'<geom name="ego_cabin" type="box" pos="-0.3 0 1.35" size="1.2 {width / 2 - 0.1} 0.3" '
            'rgba="0.1 0.12 0.15 1" group="4" contype="2" conaffinity="0" mass="100"/>'
            f'<camera name="front" pos="{cam_x:.3f} 0 {CAMERA_HEIGHT_M}" xyaxes="0 -1 0 {np.sin(p):.4f} 0 {np.cos(p):.4f}" '
            f'fovy="{spec.fov_deg}"/>'
            '<camera name="chase" pos="-9 0 4.5" xyaxes="0 -1 0 0.35 0 0.94" fovy="70"/>'
            + _side_cameras(cam_x, p, spec.fov_deg)
            + _rig_cameras(cam_x, p, spec)
            + f'<site name="lidar" pos="0 0 {spec.lidar_height}"/>'
            f'<site name="radar" pos="{length / 2 + 0.05:.3f} 0 0.6"/>'
            '</body>')


def scene_xml(road: Road, spec: SceneSpec) -> str:
    assets, geoms = road_geoms(road, spec.merged_props)
    size = max(int(spec.camera_size), 256)  # the chase camera renders 256 px
    width, height = max(size, int(spec.offscreen[0])), max(size, int(spec.offscreen[1]))
    cx, cy = road.xy.mean(0)
    ground = float(np.abs(road.xy - (cx, cy)).max()) + 150.0
    return f"""<mujoco model="road_world">
  <compiler angle="degree"/>
  <statistic extent="100" center="0 0 0"/>
  <option timestep="0.05"/>
  <visual>
    <global offwidth="{width}" offheight="{height}"/>
    <quality shadowsize="0" offsamples="0" numslices="8" numstacks="4" numquads="1"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <map znear="0.001" zfar="1.2"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.85 0.9 0.95" width="32" height="32"/>
    <material name="asphalt" rgba="0.22 0.22 0.24 1" specular="0"/>
    <material name="white" rgba="0.95 0.95 0.95 1" specular="0"/>
    <material name="yellow" rgba="0.95 0.8 0.1 1" specular="0"/>
    <material name="kerb" rgba="0.7 0.7 0.68 1" specular="0"/>
    <material name="pavement" rgba="0.6 0.6 0.58 1" specular="0"/>
    <material name="grass" rgba="0.35 0.5 0.25 1" specular="0"/>
    {''.join(assets)}
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 100" dir="0.3 0.2 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <!-- a finite plane with one grid square: an infinite plane is drawn as 1 m quads out to zfar (slow on CPUs) -->
    <geom name="ground" type="plane" size="{ground:.1f} {ground:.1f} {ground:.1f}" pos="{cx:.2f} {cy:.2f} 0" material="grass"
          group="0" contype="0" conaffinity="0"/>
    {''.join(geoms)}
    {''.join(actor_bodies(spec.vehicles, spec.pedestrians, spec.vehicle_look))}
    {ego_body(spec)}
  </worldbody>
</mujoco>
"""


__all__ = ["CAR_LENGTH", "CAR_WIDTH", "HIDDEN_Z", "PED_RADIUS", "ROBOT_COLOURS", "SceneSpec", "VEHICLE_LOOKS", "actor_bodies", "prism_mesh",
           "quads_mesh", "road_geoms", "scene_xml"]
