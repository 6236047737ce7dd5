"""The 14 people of the active-shooting world (paper 002 section 2.1, Fig. 2), built from primitives.

Each :class:`PersonSpec` fixes a person's height, build, skin tone, hair (colour and style) and
clothes; :func:`person_xml` turns it into an MJCF body of about 20 geoms that faces its body +x axis:
legs, shoes, torso, arms, hands, neck, an ellipsoid head with eyes (white + pupil), a nose and a mouth
on the front, and hair that covers the back and top of the head, so a frame shows where the person
looks. The ``face_<name>`` site sits on the front of the head at eye height; its x axis is the face
normal (the person's forward direction): it is the ground truth of the reward.

The paper uses ten people (a-j) for training and four (k-n) for testing; :data:`TRAIN_PEOPLE` and
:data:`TEST_PEOPLE` are the same split by name. Lengths in metres, colours RGB in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

HairStyle = Literal["short", "long", "bun", "cap", "bald"]


@dataclass(frozen=True)
class PersonSpec:
    name: str
    height: float                          # standing height, feet to crown
    build: float                           # girth factor: torso, arm and leg widths scale with it
    skin: tuple[float, float, float]
    hair: tuple[float, float, float]
    hair_style: HairStyle
    top: tuple[float, float, float]        # shirt / jacket
    bottom: tuple[float, float, float]     # trousers / skirt
    shoes: tuple[float, float, float] = (0.08, 0.07, 0.06)
    sleeves: bool = True                   # long sleeves (top colour) or bare arms (skin)
    home: tuple[float, float] = (0.0, 0.0)  # where the person stands in the city (x, y), set below

    @property
    def head_radii(self) -> tuple[float, float, float]:
        """Ellipsoid half-axes of the head: depth (x), width (y), height (z)."""
        k = self.height / 1.75
        return 0.100 * k, 0.080 * k, 0.115 * k

    @property
    def head_z(self) -> float:
        return self.height - self.head_radii[2]

    @property
    def eye_z(self) -> float:
        return self.head_z + 0.012 * self.height / 1.75

    @property
    def face_offset(self) -> tuple[float, float, float]:
        """The face site in the person's frame: the front of the head at eye height."""
        hx, _, hz = self.head_radii
        x = hx * math.sqrt(max(0.0, 1.0 - ((self.eye_z - self.head_z) / hz) ** 2))
        return x, 0.0, self.eye_z


# Skin tones (light to dark), hair colours and clothes, varied as Fig. 2's people are.
_SKIN = {"light": (0.96, 0.80, 0.69), "fair": (0.92, 0.74, 0.60), "olive": (0.78, 0.60, 0.44),
         "tan": (0.70, 0.52, 0.38), "brown": (0.55, 0.38, 0.26), "dark": (0.36, 0.24, 0.16)}
_HAIR = {"black": (0.05, 0.04, 0.04), "brown": (0.30, 0.18, 0.09), "blond": (0.85, 0.70, 0.40),
         "red": (0.60, 0.22, 0.08), "grey": (0.62, 0.62, 0.62), "auburn": (0.42, 0.16, 0.10)}

_P = PersonSpec  # short name for the table
PEOPLE: tuple[PersonSpec, ...] = (
    # train (paper Fig. 2 a-j)
    _P("ana", 1.66, 0.90, _SKIN["fair"], _HAIR["brown"], "long", (0.80, 0.15, 0.20), (0.15, 0.20, 0.40)),
    _P("ben", 1.84, 1.10, _SKIN["light"], _HAIR["blond"], "short", (0.20, 0.45, 0.75), (0.25, 0.25, 0.28)),
    _P("chidi", 1.79, 1.15, _SKIN["dark"], _HAIR["black"], "short", (0.95, 0.85, 0.20), (0.10, 0.10, 0.12),
               sleeves=False),
    _P("dana", 1.60, 0.95, _SKIN["tan"], _HAIR["black"], "bun", (0.30, 0.65, 0.35), (0.70, 0.60, 0.45)),
    _P("emil", 1.90, 0.95, _SKIN["fair"], _HAIR["red"], "short", (0.35, 0.35, 0.38), (0.20, 0.30, 0.55)),
    _P("fatima", 1.63, 1.00, _SKIN["brown"], _HAIR["black"], "cap", (0.55, 0.20, 0.55), (0.12, 0.12, 0.14)),
    _P("goran", 1.76, 1.25, _SKIN["olive"], _HAIR["grey"], "bald", (0.90, 0.90, 0.88), (0.30, 0.22, 0.15)),
    _P("hana", 1.57, 0.85, _SKIN["light"], _HAIR["black"], "long", (0.95, 0.60, 0.70), (0.85, 0.85, 0.80),
               sleeves=False),
    _P("ivan", 1.81, 1.05, _SKIN["tan"], _HAIR["brown"], "short", (0.15, 0.15, 0.18), (0.45, 0.40, 0.30)),
    _P("jade", 1.70, 0.90, _SKIN["dark"], _HAIR["auburn"], "bun", (0.95, 0.50, 0.10), (0.20, 0.20, 0.45)),
    # test (paper Fig. 2 k-n): unseen in training
    _P("kofi", 1.86, 1.10, _SKIN["brown"], _HAIR["black"], "short", (0.10, 0.50, 0.50), (0.30, 0.30, 0.30)),
    _P("lena", 1.68, 0.90, _SKIN["fair"], _HAIR["blond"], "long", (0.40, 0.25, 0.60), (0.10, 0.10, 0.10)),
    _P("mateo", 1.73, 1.20, _SKIN["olive"], _HAIR["black"], "cap", (0.85, 0.30, 0.15), (0.35, 0.45, 0.60),
               sleeves=False),
    _P("nora", 1.62, 1.00, _SKIN["light"], _HAIR["grey"], "bun", (0.20, 0.35, 0.20), (0.55, 0.35, 0.25)),
)

# Fourteen spots on the two pavements, 6 m apart along the street (scene.py keeps them clear), so
# the drone's whole working volume (the start box and d2 around the target viewpoint) stays free.
HOMES: tuple[tuple[float, float], ...] = tuple(
    [(x, 7.5) for x in (-18.0, -12.0, -6.0, 0.0, 6.0, 12.0, 18.0)]
    + [(x, -7.5) for x in (-15.0, -9.0, -3.0, 3.0, 9.0, 15.0, 21.0)])
PEOPLE = tuple(PersonSpec(**{**p.__dict__, "home": h}) for p, h in zip(PEOPLE, HOMES))
PEOPLE_BY_NAME: dict[str, PersonSpec] = {p.name: p for p in PEOPLE}
TRAIN_PEOPLE: tuple[str, ...] = tuple(p.name for p in PEOPLE[:10])
TEST_PEOPLE: tuple[str, ...] = tuple(p.name for p in PEOPLE[10:])


def _rgba(rgb, a: float = 1.0) -> str:
    return " ".join(f"{x:.3f}" for x in (*rgb, a))


def _v(*xs: float) -> str:
    return " ".join(f"{x:.4f}" for x in xs)


def person_assets(p: PersonSpec) -> str:
    n = p.name
    lip = tuple(0.75 * c for c in (p.skin[0], p.skin[1] * 0.6, p.skin[2] * 0.6))
    return (f'<material name="{n}_skin" rgba="{_rgba(p.skin)}" specular="0.15" shininess="0.2"/>'
            f'<material name="{n}_nose" rgba="{_rgba(tuple(0.9 * c for c in p.skin))}" specular="0.2"/>'
            f'<material name="{n}_lip" rgba="{_rgba(lip)}"/>'
            f'<material name="{n}_hair" rgba="{_rgba(p.hair)}" specular="0.3" shininess="0.5"/>'
            f'<material name="{n}_top" rgba="{_rgba(p.top)}" specular="0.05"/>'
            f'<material name="{n}_bottom" rgba="{_rgba(p.bottom)}" specular="0.05"/>'
            f'<material name="{n}_shoes" rgba="{_rgba(p.shoes)}" specular="0.4"/>')


def _geom(name: str, kind: str, look: str, **attrs: float | tuple[float, ...]) -> str:
    """One ``<geom>``: ``look`` is a material name or an "r g b a" string; tuples become vectors."""
    parts = [f'name="{name}" type="{kind}"']
    parts += [f'{key}="{_v(*val) if isinstance(val, tuple) else _v(val)}"' for key, val in attrs.items()]
    parts.append(f'rgba="{look}"' if look[0].isdigit() else f'material="{look}"')
    return "<geom " + " ".join(parts) + "/>"


def person_xml(p: PersonSpec, base_z: float) -> str:
    """A mocap body named ``person_<name>`` standing at its home on a surface at ``base_z``."""
    n, H, b = p.name, p.height, p.build
    k = H / 1.75
    leg = 0.47 * H
    shoulder = 0.815 * H
    hx, hy, hz = p.head_radii
    head_z, eye_z = p.head_z, p.eye_z
    tw, td = 0.17 * b * k, 0.10 * b * k     # torso half width and half depth
    skin, top, hair = f"{n}_skin", f"{n}_top", f"{n}_hair"
    g = []
    for s in (1, -1):
        y = s * 0.085 * b * k
        g.append(_geom(f"{n}_leg{s}", "capsule", f"{n}_bottom", fromto=(0, y, leg, 0, y, 0.09),
                       size=0.062 * b * k))
        g.append(_geom(f"{n}_shoe{s}", "box", f"{n}_shoes", pos=(0.04, y, 0.04),
                       size=(0.125 * k, 0.05, 0.04)))
        ya, yh = s * (tw + 0.045 * b), s * (tw + 0.065 * b)
        g.append(_geom(f"{n}_arm{s}", "capsule", top if p.sleeves else skin,
                       fromto=(0, ya, shoulder - 0.04, 0.02, yh, 0.50 * H), size=0.043 * b * k))
        g.append(_geom(f"{n}_hand{s}", "sphere", skin, pos=(0.025, yh, 0.47 * H), size=0.045 * k))
    g.append(_geom(f"{n}_hips", "box", f"{n}_bottom", pos=(0, 0, leg), size=(td * 0.95, tw * 0.92, 0.07 * k)))
    g.append(_geom(f"{n}_torso", "box", top, pos=(0, 0, (leg + shoulder) / 2),
                   size=(td, tw, (shoulder - leg) / 2)))
    g.append(_geom(f"{n}_neck", "capsule", skin, fromto=(0, 0, shoulder, 0, 0, head_z - 0.6 * hz),
                   size=0.048 * k))
    g.append(_geom(f"{n}_head", "ellipsoid", skin, pos=(0, 0, head_z), size=(hx, hy, hz)))
    # Eyes, nose and mouth on the front of the head: they say where the person looks.
    ey = 0.034 * k
    ex = hx * math.sqrt(max(0.0, 1 - (ey / hy) ** 2 - ((eye_z - head_z) / hz) ** 2))
    for s in (1, -1):
        g.append(_geom(f"{n}_eye{s}", "sphere", "0.97 0.97 0.95 1", pos=(ex - 0.006 * k, s * ey, eye_z),
                       size=0.015 * k))
        g.append(_geom(f"{n}_pupil{s}", "sphere", "0.05 0.04 0.04 1", pos=(ex + 0.004 * k, s * ey, eye_z),
                       size=0.0085 * k))
    nz = eye_z - 0.035 * k
    nx = hx * math.sqrt(max(0.0, 1 - ((nz - head_z) / hz) ** 2))
    g.append(_geom(f"{n}_nose", "ellipsoid", f"{n}_nose", pos=(nx, 0, nz),
                   size=(0.022 * k, 0.014 * k, 0.026 * k)))
    mz = eye_z - 0.072 * k
    mx = hx * math.sqrt(max(0.0, 1 - ((mz - head_z) / hz) ** 2))
    g.append(_geom(f"{n}_mouth", "box", f"{n}_lip", pos=(mx - 0.004, 0, mz),
                   size=(0.008, 0.024 * k, 0.007 * k)))
    # Hair: an ellipsoid a little larger than the head, shifted back and up, so it covers the back and
    # the crown and leaves the face free (the front of the hair is behind the eyes).
    if p.hair_style != "bald":
        g.append(_geom(f"{n}_hair", "ellipsoid", hair, pos=(-0.035 * k, 0, head_z + 0.018 * k),
                       size=(hx * 0.95, hy * 1.08, hz * 0.98)))
    else:  # a fringe at the back
        g.append(_geom(f"{n}_hair", "ellipsoid", hair, pos=(-0.05 * k, 0, head_z - 0.02 * k),
                       size=(hx * 0.62, hy * 1.02, hz * 0.55)))
    if p.hair_style == "long":
        g.append(_geom(f"{n}_hair_long", "box", hair, pos=(-0.07 * k, 0, head_z - 0.13 * k),
                       size=(0.035 * k, hy * 1.05, 0.12 * k)))
    elif p.hair_style == "bun":
        g.append(_geom(f"{n}_hair_bun", "sphere", hair, pos=(-0.115 * k, 0, head_z + 0.04 * k),
                       size=0.045 * k))
    elif p.hair_style == "cap":
        g.append(_geom(f"{n}_cap", "cylinder", top, pos=(-0.01 * k, 0, head_z + 0.07 * k),
                       size=(hy * 1.12, 0.035 * k)))
        g.append(_geom(f"{n}_visor", "box", top, pos=(hx * 0.85, 0, head_z + 0.06 * k),
                       size=(0.05 * k, hy * 0.8, 0.006)))
    fx, _, fz = p.face_offset
    hxp, hyp = p.home
    return (f'<body name="person_{n}" mocap="true" pos="{_v(hxp, hyp, base_z)}">' + "".join(g)
            + f'<site name="face_{n}" pos="{_v(fx, 0, fz)}" size="0.02" rgba="1 0 0 0" group="5"/></body>')


__all__ = ["PEOPLE", "PEOPLE_BY_NAME", "TEST_PEOPLE", "TRAIN_PEOPLE", "PersonSpec", "person_assets",
           "person_xml"]
