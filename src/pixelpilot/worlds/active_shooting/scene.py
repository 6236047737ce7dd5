"""The city block of the active-shooting world (paper 002 section 2.1, Fig. 1) as one MJCF model.

A street along x (asphalt with lane markings) between two raised pavements (paving tiles), a row of
buildings of several heights and colours behind each pavement and across both ends of the street,
trees, benches, lamp posts, a bus stop with a shelter, a few parked cars, a sky, and the people of
the episode pool standing at their homes (people.py). All shapes are MuJoCo primitives, all textures
MuJoCo's procedural ones (checker, flat with random marks, gradient); nothing is loaded from files.

The drone is a mocap body (``drone``) carrying the agent's camera (``drone_cam``, looking along the
body's +x, the gimbal fixed level), a visible quadrotor (geom group 3: frame, arms, red front rotors
as in paper Fig. 4b) that the agent's own camera does not draw, and an invisible collision sphere
(``drone_probe``, group 5). Contacts are disabled: the env measures distances to the geometry itself
(mocap bodies welded to the world get no contacts in MuJoCo anyway).

Render cost on CPUs (Mesa llvmpipe) is set by multisampling and shadows, both off here, then by
tessellation (``numslices``/``numstacks`` kept coarse); there is no plane geom (boxes only) so no
floor grid is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence

from pixelpilot.worlds.active_shooting.people import PersonSpec, person_assets, person_xml

PAVEMENT_Z = 0.12          # the pavements' top surface (kerb height); people stand on it
STREET_HALF_WIDTH = 4.0
PAVEMENT_OUTER = 11.0      # pavements run from |y| = 4 to 11; buildings start there
DRONE_GROUP = 3            # the quadrotor's geoms: drawn by overview cameras, not by the drone's own
HIDDEN_GROUP = 5           # collision probe, face sites


def _v(*xs: float) -> str:
    return " ".join(f"{x:.4f}" for x in xs)


def _box(name: str, pos, size, material: str, extra: str = "") -> str:
    return (f'<geom name="{name}" type="box" pos="{_v(*pos)}" size="{_v(*size)}" material="{material}" '
            f'{extra}/>')


_BUILDINGS = (  # (x centre, half length along x, height, facade material) per side
    ((-23.0, 6.5, 14.0, "facade_a"), (-9.5, 6.5, 9.0, "facade_b"), (3.5, 6.0, 17.0, "facade_c"),
     (16.5, 6.5, 11.0, "facade_d"), (29.0, 5.5, 8.0, "facade_b")),
    ((-26.0, 5.5, 10.0, "facade_c"), (-13.5, 6.5, 15.0, "facade_d"), (0.0, 6.5, 8.5, "facade_a"),
     (13.0, 6.0, 12.5, "facade_b"), (26.0, 6.5, 16.0, "facade_c")),
)


def _city() -> str:
    g = []
    # ground: street, markings, two pavements, a wide base far out
    g.append(_box("ground", (0, 0, -0.55), (80, 80, 0.5), "asphalt"))
    g.append(_box("street", (0, 0, -0.025), (36, STREET_HALF_WIDTH, 0.025), "asphalt"))
    for i, x in enumerate(range(-33, 34, 6)):
        g.append(_box(f"lane_mark{i}", (x, 0, 0.002), (1.5, 0.08, 0.002), "paint_white"))
    w = (PAVEMENT_OUTER - STREET_HALF_WIDTH) / 2
    for s, side in ((1, "n"), (-1, "s")):
        yc = s * (STREET_HALF_WIDTH + w)
        g.append(_box(f"pavement_{side}", (0, yc, PAVEMENT_Z / 2), (36, w, PAVEMENT_Z / 2), "tiles"))
        kz = PAVEMENT_Z / 2 + 0.005
        g.append(_box(f"kerb_{side}", (0, s * (STREET_HALF_WIDTH + 0.1), kz), (36, 0.1, kz), "kerb"))
        for j, (xc, hl, h, mat) in enumerate(_BUILDINGS[0 if s > 0 else 1]):
            yb = s * (PAVEMENT_OUTER + 7)
            g.append(_box(f"building_{side}{j}", (xc, yb, h / 2), (hl, 7, h / 2), mat))
            g.append(_box(f"roof_{side}{j}", (xc, yb, h + 0.3), (hl + 0.1, 7.1, 0.3), "roof"))
            g.append(_box(f"door_{side}{j}", (xc, s * (PAVEMENT_OUTER - 0.02), 1.2), (0.8, 0.05, 1.2),
                          "door"))
    # buildings across both ends of the street close the view
    g.append(_box("building_w", (-38, 0, 7), (2, 11, 7), "facade_d"))
    g.append(_box("building_e", (38, 0, 9), (2, 11, 9), "facade_a"))
    # trees at the kerb, between the people's spots (3 m from the nearest spot along x)
    trees = ([(x, 5.0) for x in (-21, -15, -9, -3, 3, 9, 15)]
             + [(x, -5.0) for x in (-18, -12, -6, 0, 6, 12, 18)])
    for i, (x, y) in enumerate(trees):
        r = 1.0 + 0.15 * ((i * 7) % 3)
        g.append(f'<geom name="trunk{i}" type="cylinder" pos="{_v(x, y, 1.3)}" size="0.14 1.3" '
                 'material="bark"/>')
        g.append(f'<geom name="crown{i}" type="ellipsoid" pos="{_v(x, y, 2.6 + r)}" '
                 f'size="{_v(r, r, r * 1.1)}" '
                 f'material="{"leaves_a" if i % 2 else "leaves_b"}"/>')
    # benches against the buildings, lamp posts at the kerb
    benches = [(x, 10.2) for x in (-15, -3, 9)] + [(x, -10.2) for x in (-12, 0, 12)]
    for i, (x, y) in enumerate(benches):
        s = 1 if y > 0 else -1
        z0 = PAVEMENT_Z
        g.append(_box(f"bench_seat{i}", (x, y, z0 + 0.45), (0.9, 0.22, 0.03), "wood"))
        g.append(_box(f"bench_back{i}", (x, y + s * 0.2, z0 + 0.72), (0.9, 0.03, 0.18), "wood"))
        for j, dx in enumerate((-0.75, 0.75)):
            g.append(_box(f"bench_leg{i}_{j}", (x + dx, y, z0 + 0.21), (0.04, 0.2, 0.21), "metal"))
    lamps = [(x, 4.5) for x in (-24, -0, 24)] + [(x, -4.5) for x in (-21, -9, 3)]
    for i, (x, y) in enumerate(lamps):
        s = 1 if y > 0 else -1
        g.append(f'<geom name="lamp_post{i}" type="cylinder" pos="{_v(x, y, 2.6)}" size="0.07 2.6" '
                 'material="metal"/>')
        g.append(_box(f"lamp_head{i}", (x, y - s * 0.4, 5.2), (0.15, 0.45, 0.06), "metal"))
    # bus stop at the north kerb's east end: shelter (roof, back glass, posts), bench, sign
    bx, by = 24.0, 6.4
    g.append(_box("shelter_roof", (bx, by, 2.5), (1.6, 0.8, 0.05), "metal"))
    g.append(_box("shelter_back", (bx, by + 0.75, 1.35), (1.6, 0.03, 1.1), "glass"))
    for j, dx in enumerate((-1.55, 1.55)):
        g.append(_box(f"shelter_post{j}", (bx + dx, by + 0.7, 1.3), (0.04, 0.04, 1.2), "metal"))
    g.append(_box("shelter_bench", (bx, by + 0.45, PAVEMENT_Z + 0.45), (1.2, 0.2, 0.03), "wood"))
    g.append(_box("bus_sign", (bx - 2.3, 4.6, 2.4), (0.02, 0.3, 0.3), "sign"))
    g.append(f'<geom name="bus_sign_pole" type="cylinder" pos="{_v(bx - 2.3, 4.6, 1.1)}" size="0.04 1.1" '
             f'material="metal"/>')
    # parked cars in the street
    cars = ((-8.0, 2.6, "car_red"), (10.0, -2.6, "car_blue"), (27.0, -2.6, "car_grey"))
    for i, (x, y, mat) in enumerate(cars):
        g.append(_box(f"car_body{i}", (x, y, 0.55), (2.2, 0.9, 0.35), mat))
        g.append(_box(f"car_cabin{i}", (x - 0.2, y, 1.15), (1.2, 0.8, 0.3), "glass"))
        for j, (dx, dy) in enumerate(((1.4, 0.85), (1.4, -0.85), (-1.4, 0.85), (-1.4, -0.85))):
            g.append(f'<geom name="car_wheel{i}_{j}" type="cylinder" pos="{_v(x + dx, y + dy, 0.32)}" '
                     f'size="0.32 0.1" euler="90 0 0" material="tyre"/>')
    return "".join(g)


_ASSETS = """
<texture name="sky" type="skybox" builtin="gradient" rgb1="0.45 0.62 0.85" rgb2="0.92 0.94 0.97"
         width="64" height="64"/>
<texture name="asphalt" type="2d" builtin="flat" mark="random" random="0.12" rgb1="0.22 0.22 0.23"
         markrgb="0.42 0.42 0.40" width="64" height="64"/>
<texture name="tiles" type="2d" builtin="checker" mark="edge" rgb1="0.66 0.64 0.60" rgb2="0.58 0.56 0.53"
         markrgb="0.40 0.40 0.38" width="64" height="64"/>
<texture name="win_a" type="2d" builtin="checker" rgb1="0.78 0.70 0.58" rgb2="0.20 0.26 0.34"
         width="32" height="32"/>
<texture name="win_b" type="2d" builtin="checker" mark="edge" rgb1="0.62 0.33 0.26" rgb2="0.16 0.20 0.28"
         markrgb="0.85 0.85 0.80" width="32" height="32"/>
<texture name="win_c" type="2d" builtin="checker" rgb1="0.85 0.85 0.82" rgb2="0.30 0.42 0.52"
         width="32" height="32"/>
<texture name="win_d" type="2d" builtin="checker" mark="edge" rgb1="0.45 0.50 0.55" rgb2="0.12 0.14 0.18"
         markrgb="0.70 0.72 0.75" width="32" height="32"/>
<texture name="leaves" type="2d" builtin="flat" mark="random" random="0.3" rgb1="0.18 0.42 0.16"
         markrgb="0.35 0.60 0.22" width="32" height="32"/>
<texture name="bark" type="2d" builtin="flat" mark="random" random="0.3" rgb1="0.30 0.20 0.12"
         markrgb="0.18 0.12 0.08" width="16" height="16"/>
<material name="asphalt" texture="asphalt" texrepeat="8 8" texuniform="true" specular="0.05"/>
<material name="tiles" texture="tiles" texrepeat="1 1" texuniform="true" specular="0.05"/>
<material name="facade_a" texture="win_a" texrepeat="0.6 0.6" texuniform="true" specular="0.1"/>
<material name="facade_b" texture="win_b" texrepeat="0.5 0.5" texuniform="true" specular="0.1"/>
<material name="facade_c" texture="win_c" texrepeat="0.7 0.7" texuniform="true" specular="0.2"/>
<material name="facade_d" texture="win_d" texrepeat="0.5 0.5" texuniform="true" specular="0.2"/>
<material name="leaves_a" texture="leaves" texrepeat="2 2" specular="0.05"/>
<material name="leaves_b" texture="leaves" texrepeat="2 2" rgba="0.8 1 0.7 1" specular="0.05"/>
<material name="bark" texture="bark" specular="0"/>
<material name="paint_white" rgba="0.92 0.92 0.88 1"/>
<material name="kerb" rgba="0.75 0.74 0.72 1"/>
<material name="roof" rgba="0.30 0.28 0.27 1"/>
<material name="door" rgba="0.25 0.15 0.10 1"/>
<material name="wood" rgba="0.55 0.36 0.18 1" specular="0.1"/>
<material name="metal" rgba="0.25 0.27 0.30 1" specular="0.6" shininess="0.6"/>
<material name="glass" rgba="0.35 0.50 0.60 1" specular="0.9" shininess="0.9"/>
<material name="sign" rgba="0.10 0.35 0.75 1" emission="0.2"/>
<material name="car_red" rgba="0.70 0.08 0.06 1" specular="0.7" shininess="0.8"/>
<material name="car_blue" rgba="0.10 0.20 0.60 1" specular="0.7" shininess="0.8"/>
<material name="car_grey" rgba="0.60 0.62 0.64 1" specular="0.7" shininess="0.8"/>
<material name="tyre" rgba="0.04 0.04 0.04 1"/>
<material name="drone_body" rgba="0.12 0.12 0.14 1" specular="0.5"/>
<material name="rotor_front" rgba="0.85 0.10 0.08 1"/>
<material name="rotor_back" rgba="0.15 0.15 0.15 1"/>
"""


def _drone(radius: float, fovy: float) -> str:
    """The quadrotor (group 3), its camera at the front and the collision probe (group 5)."""
    g = [(f'<geom name="drone_frame" type="box" size="0.07 0.05 0.025" material="drone_body" '
          f'group="{DRONE_GROUP}"/>')]
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        x, y = 0.12 * sx, 0.12 * sy
        g.append(f'<geom name="drone_arm{i}" type="capsule" fromto="0 0 0 {_v(x, y, 0)}" size="0.012" '
                 f'material="drone_body" group="{DRONE_GROUP}"/>')
        g.append(f'<geom name="drone_rotor{i}" type="cylinder" pos="{_v(x, y, 0.03)}" size="0.065 0.004" '
                 f'material="{"rotor_front" if sx > 0 else "rotor_back"}" group="{DRONE_GROUP}"/>')
    g.append(f'<geom name="drone_probe" type="sphere" size="{radius:.4f}" rgba="0 0 0 0" '
             f'group="{HIDDEN_GROUP}"/>')
    # MuJoCo cameras look along their -z with +y up: xyaxes (0 -1 0) (0 0 1) looks along body +x.
    g.append(f'<camera name="drone_cam" pos="0.08 0 0" xyaxes="0 -1 0 0 0 1" fovy="{fovy:.3f}"/>')
    return '<body name="drone" mocap="true" pos="0 0 1.5">' + "".join(g) + "</body>"


def scene_xml(people: Sequence[PersonSpec], size: int, fovy: float, drone_radius: float) -> str:
    """MJCF of the city with ``people`` at their homes and the drone; offscreen buffer >= ``size``."""
    buf = max(int(size), 64)
    return f"""
<mujoco model="active_shooting_city">
  <option><flag contact="disable" gravity="disable"/></option>
  <!-- znear/zfar are in units of the extent: 0.04 m (the drone gets close to faces) to 120 m -->
  <statistic extent="40" center="0 0 2"/>
  <visual>
    <global offwidth="{buf}" offheight="{buf}"/>
    <quality shadowsize="0" offsamples="0" numslices="8" numstacks="4" numquads="1"/>
    <headlight active="1" ambient="0.25 0.25 0.25" diffuse="0.15 0.15 0.15" specular="0 0 0"/>
    <map znear="0.001" zfar="3" haze="0.3"/>
    <rgba haze="0.85 0.88 0.92 1"/>
  </visual>
  <asset>{_ASSETS}{"".join(person_assets(p) for p in people)}</asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 30" dir="-0.35 -0.25 -1" diffuse="0.65 0.63 0.58"
           specular="0.15 0.15 0.15" ambient="0.15 0.15 0.16" castshadow="false"/>
    <light name="fill" directional="true" pos="0 0 30" dir="0.4 0.5 -0.6" diffuse="0.2 0.21 0.24"
           specular="0 0 0" castshadow="false"/>
    {_city()}
    {"".join(person_xml(p, PAVEMENT_Z) for p in people)}
    {_drone(drone_radius, fovy)}
  </worldbody>
</mujoco>
"""


__all__ = ["DRONE_GROUP", "HIDDEN_GROUP", "PAVEMENT_Z", "scene_xml"]
