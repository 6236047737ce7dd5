"""Rendered studio for the illumination task (paper 000 section III.A), built with MuJoCo.

The paper's rig: a vehicle parked under a metallic frame carrying two dimmable LED luminaires, one
shining from the side and one from above, in an underground car park whose own (fluorescent) light is
weak and uneven, and a fixed colour camera. Each lamp takes 20 DALI levels {0, 80, 90, ..., 240, 250,
254}; the 400 combinations are captured 3 times each (1200 images per vehicle).

Here the vehicles are built procedurally (body, cabin, dark specular glass, wheels with metallic rims,
glossy paint) and differ in shape, colour and finish. Each capture adds sensor noise and a small
flicker of the ambient light, as the paper's repeated captures do. Shadows and multisampling are off:
on CPUs (Mesa llvmpipe) they dominate the render cost and the metric does not need them.

A rendered vehicle is written as PNGs plus ``manifest.csv`` (vehicle, lamp1, lamp2, capture, path) in a
folder named by a hash of every scene parameter, rendered into a temporary folder and renamed when
complete, so a killed render never leaves a half cache and any parameter change renders afresh.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal, Sequence

import pixelpilot.core.gl  # noqa: E402,F401  (before mujoco: picks the offscreen GL backend)

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from pixelpilot.core.errors import PixelpilotError  # noqa: E402

# Bump when the scene or the render procedure changes: it is part of every cache key.
STUDIO_VERSION = 1

# Paper 000 section III.A: 20 dimming levels per lamp (levels 1-79 differ too little to be used).
PAPER_LEVELS: tuple[int, ...] = (0, *range(80, 241, 10), 250, 254)
MANIFEST_COLUMNS = ("vehicle", "lamp1", "lamp2", "capture", "path")


@dataclass(frozen=True)
class VehicleSpec:
    """A procedurally built vehicle. Lengths in metres, colours RGB in [0, 1]."""

    name: str
    paint: tuple[float, float, float]
    length: float = 4.4
    width: float = 1.8
    body_height: float = 0.7      # height of the lower body box
    ground_clearance: float = 0.18
    cabin_length: float = 2.3
    cabin_height: float = 0.55
    cabin_offset: float = -0.15   # cabin centre along x relative to the body centre
    wheel_radius: float = 0.33
    # Paint finish, MuJoCo material terms: specular and shininess set the highlight size and
    # strength, which decides how much of the image saturates (paper: "high specularity").
    specular: float = 0.8
    shininess: float = 0.9
    glass_rgb: tuple[float, float, float] = (0.05, 0.06, 0.08)
    rim_rgb: tuple[float, float, float] = (0.75, 0.75, 0.78)


VEHICLES: dict[str, VehicleSpec] = {
    v.name: v
    for v in (
        VehicleSpec("white_sedan", (0.92, 0.92, 0.90)),
        VehicleSpec("red_hatchback", (0.72, 0.06, 0.05), length=3.9, cabin_length=2.1, cabin_offset=-0.35,
                    cabin_height=0.6, specular=0.9, shininess=0.95),
        VehicleSpec("black_suv", (0.04, 0.04, 0.05), length=4.7, width=1.95, body_height=0.85,
                    ground_clearance=0.25, cabin_length=2.9, cabin_height=0.65, cabin_offset=-0.3,
                    wheel_radius=0.38, specular=1.0, shininess=1.0),
        VehicleSpec("silver_sedan", (0.66, 0.68, 0.70), length=4.6, cabin_length=2.4, specular=1.0,
                    shininess=0.8, rim_rgb=(0.4, 0.4, 0.42)),
        VehicleSpec("blue_suv", (0.08, 0.18, 0.55), length=4.5, width=1.9, body_height=0.8,
                    ground_clearance=0.24, cabin_length=2.7, cabin_height=0.62, cabin_offset=-0.25,
                    wheel_radius=0.37, specular=0.7, shininess=0.7),
        VehicleSpec("yellow_compact", (0.90, 0.75, 0.10), length=3.6, width=1.7, cabin_length=1.9,
                    cabin_height=0.6, cabin_offset=-0.2, wheel_radius=0.3, specular=0.5, shininess=0.5),
        VehicleSpec("green_van", (0.10, 0.38, 0.20), length=4.9, width=1.95, body_height=1.0,
                    ground_clearance=0.2, cabin_length=3.6, cabin_height=0.75, cabin_offset=-0.4,
                    wheel_radius=0.35, specular=0.6, shininess=0.6),
        VehicleSpec("grey_matte", (0.35, 0.36, 0.37), specular=0.15, shininess=0.2),
    )
}


@dataclass(frozen=True)
class StudioConfig:
    """Everything that decides the rendered pixels; hashed into the cache key."""

    width: int = 64
    height: int = 64
    levels: tuple[int, ...] = PAPER_LEVELS
    captures: int = 3
    # DALI (IEC 62386) light output for a level: 'linear' (level/254) or 'logarithmic' (the
    # standard DALI curve, 0.1 % at level 1 to 100 % at 254). Linear is the default: with the log
    # curve all levels below ~150 are nearly black and the combined level says little about light.
    dimming_curve: Literal["linear", "logarithmic"] = "linear"
    lamp_power: float = 2.0            # diffuse intensity of a lamp at full output
    ambient: float = 0.12              # weak uneven car-park light (fluorescent tubes), intensity
    flicker: float = 0.05              # relative std of the ambient light between captures
    noise_std: float = 2.0             # sensor noise, std in 8-bit digital numbers
    seed: int = 0

    def key(self, vehicle: VehicleSpec) -> str:
        payload = {"studio_version": STUDIO_VERSION, "vehicle": asdict(vehicle), "studio": asdict(self)}
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def lamp_output(level: int | np.ndarray, curve: str = "linear") -> np.ndarray:
    """Relative light output in [0, 1] of a DALI level in 0..254 (0 is off)."""
    lv = np.asarray(level, dtype=np.float64)
    if curve == "linear":
        out = lv / 254.0
    elif curve == "logarithmic":
        # IEC 62386-102 standard dimming curve: X(n) = 10^((n - 1) / (253 / 3) - 1) percent.
        out = np.where(lv >= 1, 10.0 ** ((lv - 1.0) / (253.0 / 3.0) - 1.0) / 100.0, 0.0)
    else:
        raise PixelpilotError(f"unknown dimming curve {curve!r}; use 'linear' or 'logarithmic'")
    return np.clip(out, 0.0, 1.0)


# --------------------------------------------------------------------------------------------
# Scene


def _rgba(rgb: Sequence[float], a: float = 1.0) -> str:
    return " ".join(f"{x:.3f}" for x in (*rgb, a))


def _wheels_xml(v: VehicleSpec) -> str:
    wheel_x = v.length / 2 - 0.75 * v.wheel_radius - 0.35
    wheels = []
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        x, y = sx * wheel_x, sy * (v.width / 2 - 0.12)
        wheels.append(
            f'<geom name="tyre{i}" type="cylinder" size="{v.wheel_radius:.3f} 0.11" pos="{x:.3f} {y:.3f} '
            f'{v.wheel_radius:.3f}" euler="90 0 0" material="tyre"/>'
            f'<geom name="rim{i}" type="cylinder" size="{0.6 * v.wheel_radius:.3f} 0.115" pos="{x:.3f} '
            f'{y:.3f} {v.wheel_radius:.3f}" euler="90 0 0" material="rim"/>'
        )
    return "".join(wheels)


def _vehicle_xml(v: VehicleSpec) -> str:
    """The vehicle body: a box body with a hood, a cabin with windows, four wheels."""
    zb = v.ground_clearance + v.body_height / 2
    zc = v.ground_clearance + v.body_height + v.cabin_height / 2
    hl, hw = v.length / 2, v.width / 2
    cl, ch = v.cabin_length / 2, v.cabin_height / 2
    return f"""    <body name="vehicle" pos="0 0 0">
      <geom name="body" type="box" size="{hl:.3f} {hw:.3f} {v.body_height / 2:.3f}" pos="0 0 {zb:.3f}"
            material="paint"/>
      <geom name="hood" type="capsule" size="{v.body_height / 2.2:.3f} {hw - 0.25:.3f}"
            pos="{hl - 0.1:.3f} 0 {zb:.3f}" euler="90 0 0" material="paint"/>
      <geom name="cabin" type="box" size="{cl:.3f} {hw - 0.12:.3f} {ch:.3f}"
            pos="{v.cabin_offset:.3f} 0 {zc:.3f}" material="paint"/>
      <geom name="window_side_l" type="box" size="{cl - 0.15:.3f} 0.01 {ch * 0.7:.3f}"
            pos="{v.cabin_offset:.3f} {-(hw - 0.11):.3f} {zc + 0.03:.3f}" material="glass"/>
      <geom name="window_side_r" type="box" size="{cl - 0.15:.3f} 0.01 {ch * 0.7:.3f}"
            pos="{v.cabin_offset:.3f} {hw - 0.11:.3f} {zc + 0.03:.3f}" material="glass"/>
      <geom name="windscreen" type="box" size="0.01 {hw - 0.2:.3f} {ch * 0.75:.3f}"
            pos="{v.cabin_offset + cl + 0.005:.3f} 0 {zc:.3f}" material="glass"/>
      <geom name="roof_glass" type="box" size="{cl * 0.5:.3f} {hw * 0.5:.3f} 0.01"
            pos="{v.cabin_offset:.3f} 0 {zc + ch + 0.005:.3f}" material="glass"/>
      {_wheels_xml(v)}
    </body>
"""


def scene_xml(v: VehicleSpec, cfg: StudioConfig) -> str:
    """MJCF of the studio with vehicle ``v``. Lights 0 and 1 are the controllable lamps."""
    amb = cfg.ambient
    return f"""
<mujoco model="illumination_studio">
  <visual>
    <global offwidth="{max(cfg.width, 64)}" offheight="{max(cfg.height, 64)}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight active="0" ambient="0 0 0" diffuse="0 0 0" specular="0 0 0"/>
    <map znear="0.05" zfar="60"/>
  </visual>
  <asset>
    <material name="paint" rgba="{_rgba(v.paint)}" specular="{v.specular:.3f}" shininess="{v.shininess:.3f}"
              reflectance="0"/>
    <material name="glass" rgba="{_rgba(v.glass_rgb)}" specular="1" shininess="1"/>
    <material name="tyre" rgba="0.03 0.03 0.03 1" specular="0.1" shininess="0.1"/>
    <material name="rim" rgba="{_rgba(v.rim_rgb)}" specular="1" shininess="0.9"/>
    <material name="lamp_glass" rgba="0.95 0.95 0.8 1" emission="0.2"/>
    <material name="floor" rgba="0.5 0.5 0.48 1" specular="0.2" shininess="0.2"/>
    <material name="wall" rgba="0.55 0.55 0.52 1" specular="0.05"/>
    <material name="steel" rgba="0.5 0.5 0.52 1" specular="0.6" shininess="0.6"/>
  </asset>
  <worldbody>
    <!-- lamp 1 (side) and lamp 2 (top) on the frame, paper Fig. 1c -->
    <light name="lamp_side" type="spot" pos="0.3 -3.4 1.9" dir="0 1 -0.35" cutoff="70" exponent="2"
           diffuse="{cfg.lamp_power} {cfg.lamp_power} {cfg.lamp_power}" specular="0.6 0.6 0.6"
           attenuation="1 0 0" castshadow="false"/>
    <light name="lamp_top" type="spot" pos="0 -1.2 3.4" dir="0 0.35 -1" cutoff="70" exponent="2"
           diffuse="{cfg.lamp_power} {cfg.lamp_power} {cfg.lamp_power}" specular="0.6 0.6 0.6"
           attenuation="1 0 0" castshadow="false"/>
    <!-- weak, uneven car-park fluorescent light (ambient) -->
    <light name="tube_a" type="point" pos="-5 3 3.2" diffuse="{amb:.3f} {amb:.3f} {amb * 1.05:.3f}"
           specular="0.02 0.02 0.02" ambient="{amb / 2:.3f} {amb / 2:.3f} {amb / 2:.3f}" attenuation="1 0.05 0"
           castshadow="false"/>
    <light name="tube_b" type="point" pos="6 5 3.2" diffuse="{amb * 0.6:.3f} {amb * 0.6:.3f} {amb * 0.65:.3f}"
           specular="0.01 0.01 0.01" attenuation="1 0.05 0" castshadow="false"/>
    <geom name="floor" type="plane" size="20 20 0.1" material="floor"/>
    <geom name="back_wall" type="box" size="20 0.1 3" pos="0 6 3" material="wall"/>
    <geom name="pillar_l" type="box" size="0.3 0.3 3" pos="-4.5 4 3" material="wall"/>
    <geom name="pillar_r" type="box" size="0.3 0.3 3" pos="4.5 4 3" material="wall"/>
    <!-- metallic frame carrying the lamps and the camera -->
    <geom name="frame_v" type="box" size="0.05 0.05 1.8" pos="0.3 -3.55 1.8" material="steel"/>
    <geom name="frame_h" type="box" size="0.05 1.9 0.05" pos="0 -1.7 3.6" material="steel"/>
    <geom name="frame_v2" type="box" size="0.05 0.05 1.8" pos="0 -3.55 1.8" material="steel"/>
    <geom name="lamp_side_box" type="box" size="0.25 0.05 0.2" pos="0.3 -3.45 1.9" material="lamp_glass"/>
    <geom name="lamp_top_box" type="box" size="0.25 0.2 0.05" pos="0 -1.2 3.5" material="lamp_glass"/>
{_vehicle_xml(v)}    <camera name="rig" pos="-2.9 -4.6 1.7" xyaxes="0.85 -0.53 0 0.12 0.19 0.975" fovy="45"/>
  </worldbody>
</mujoco>
"""


class Studio:
    """One vehicle in the studio; ``render(lamp1, lamp2, rng)`` returns an HxWx3 uint8 capture."""

    def __init__(self, vehicle: VehicleSpec, cfg: StudioConfig):
        self.vehicle, self.cfg = vehicle, cfg
        self.model = mujoco.MjModel.from_xml_string(scene_xml(vehicle, cfg))
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        try:
            self.renderer = mujoco.Renderer(self.model, height=cfg.height, width=cfg.width)
        except Exception as exc:  # no EGL/OSMesa: say which packages give one
            raise PixelpilotError(
                f"MuJoCo could not open an offscreen renderer ({exc}); install Mesa EGL "
                "(apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) or set MUJOCO_GL=osmesa"
            ) from None
        self._lamp_diffuse = self.model.light_diffuse[:2].copy()
        self._lamp_specular = self.model.light_specular[:2].copy()
        self._amb_diffuse = self.model.light_diffuse[2:].copy()
        self._amb_ambient = self.model.light_ambient[2:].copy()

    def render(self, lamp1: int, lamp2: int, rng: np.random.Generator) -> np.ndarray:
        out = lamp_output(np.array([lamp1, lamp2]), self.cfg.dimming_curve)[:, None]
        m = self.model
        m.light_diffuse[:2] = self._lamp_diffuse * out
        m.light_specular[:2] = self._lamp_specular * out
        flick = max(0.0, 1.0 + self.cfg.flicker * rng.standard_normal())
        m.light_diffuse[2:] = self._amb_diffuse * flick
        m.light_ambient[2:] = self._amb_ambient * flick
        self.renderer.update_scene(self.data, camera="rig")
        img = self.renderer.render().astype(np.float32)
        if self.cfg.noise_std > 0:
            img += rng.normal(0.0, self.cfg.noise_std, size=img.shape).astype(np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    def close(self) -> None:
        self.renderer.close()


# --------------------------------------------------------------------------------------------
# Dataset rendering with cache


def vehicle_spec(name: str) -> VehicleSpec:
    if name not in VEHICLES:
        raise PixelpilotError(f"unknown vehicle {name!r}; choose from: {', '.join(VEHICLES)}")
    return VEHICLES[name]


def _write_manifest(path: Path, rows: list[tuple]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(MANIFEST_COLUMNS)
    w.writerows(rows)
    path.write_text(buf.getvalue())


def render_vehicle(name: str, cfg: StudioConfig, cache_dir: str | Path, progress=None) -> Path:
    """Render (or reuse) one vehicle's dataset; returns the path of its manifest.csv."""
    spec = vehicle_spec(name)
    cache_dir = Path(cache_dir).expanduser()
    final = cache_dir / f"{name}-{cfg.key(spec)}"
    manifest = final / "manifest.csv"
    if manifest.is_file():
        return manifest
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = cache_dir / f".tmp-{final.name}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "images").mkdir(parents=True)
    # One generator per vehicle, seeded from the cache key, so a vehicle renders identically
    # whichever other vehicles are rendered with it.
    rng = np.random.default_rng([cfg.seed, int(cfg.key(spec), 16) % (2**32)])
    studio = Studio(spec, cfg)
    total = len(cfg.levels) ** 2 * cfg.captures
    task = progress.add_task(f"render {name}", total=total) if progress is not None else None
    rows = []
    try:
        for l1 in cfg.levels:
            for l2 in cfg.levels:
                for k in range(cfg.captures):
                    img = studio.render(l1, l2, rng)
                    rel = f"images/{l1:03d}_{l2:03d}_{k}.png"
                    cv2.imwrite(str(tmp / rel), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
                    rows.append((name, l1, l2, k, rel))
                    if task is not None:
                        progress.advance(task)
        _write_manifest(tmp / "manifest.csv", rows)
        (tmp / "scene.json").write_text(json.dumps(
            {"studio_version": STUDIO_VERSION, "vehicle": asdict(spec), "studio": asdict(cfg)}, indent=2))
        try:
            os.replace(tmp, final)
        except OSError:
            if not manifest.is_file():  # someone else finished first: theirs is identical
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        studio.close()
    return manifest


def render_dataset(vehicles: Sequence[str], cfg: StudioConfig, cache_dir: str | Path,
                   quiet: bool = False) -> tuple[list[Path], float | None]:
    """Render (or reuse) several vehicles with a progress bar; returns the manifests and the seconds
    spent rendering (None when every vehicle was cached)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    t0 = time.perf_counter()
    cache_dir = Path(cache_dir).expanduser()
    todo = [v for v in vehicles if not (cache_dir / f"{v}-{cfg.key(vehicle_spec(v))}" / "manifest.csv").is_file()]
    manifests = []
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  disable=quiet or not todo) as progress:
        for v in vehicles:
            manifests.append(render_vehicle(v, cfg, cache_dir, progress=progress))
    return manifests, (time.perf_counter() - t0) if todo else None
