"""Illumination datasets: ``manifest.csv`` + images, rendered by the studio or captured on a real rig.

Manifest format (one header line, then one row per image; ``path`` relative to the manifest's folder
or absolute)::

    vehicle,lamp1,lamp2,capture,path
    car_a,0,0,0,images/000_000_0.png

Every vehicle must cover a full grid: each combination of its lamp1 levels and lamp2 levels, each
with the same number of captures. Problems are reported as one line naming the file and row.

Loaded images become one uint8 array per vehicle, ``(S, C, 3, H, W)``: S settings sorted by combined
level (ties by lamp1 then lamp2), C captures each, so the env steps by index lookup.
"""

from __future__ import annotations

import csv
import functools
import io
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from pixelpilot.worlds.illumination.quality import combined_level
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import read_text

COLUMNS = ("vehicle", "lamp1", "lamp2", "capture", "path")
MANIFEST_MAX_BYTES = 64 * 2**20
IMAGE_MAX_BYTES = 64 * 2**20
IMAGE_MAX_PIXELS = 8192 * 8192


@dataclass(frozen=True)
class ManifestRow:
    line: int          # line number in the file (header is line 1)
    vehicle: str
    lamp1: int
    lamp2: int
    capture: int
    path: Path


def _int(value: str, name: str, where: str, lo: int, hi: int | None) -> int:
    try:
        v = int(value)
    except ValueError:
        raise PixelpilotError(f"{where}: {name}={value!r} is not an integer; write a whole number") from None
    if v < lo or (hi is not None and v > hi):
        rng = f"{lo}-{hi}" if hi is not None else f">= {lo}"
        raise PixelpilotError(f"{where}: {name}={v} is outside {rng}; use a DALI level in {rng}"
                              if name.startswith("lamp") else f"{where}: {name}={v} must be {rng}")
    return v


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):  # a name too long for the file system, or with a NUL byte
        return False


def read_manifest(path: str | Path) -> list[ManifestRow]:
    """Parse and validate a manifest (columns, values, files present, complete grid)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise PixelpilotError(f"manifest {path} not found; render a dataset or point to your manifest.csv")
    root = path.parent
    text = read_text(path, "manifest", "save it as UTF-8 CSV (vehicle,lamp1,lamp2,capture,path)", MANIFEST_MAX_BYTES)
    try:
        return _parse_manifest(path, root, text)
    except csv.Error as exc:
        raise PixelpilotError(f"{path}: not a readable CSV ({exc}); write one row per image, "
                              f"{','.join(COLUMNS)}") from None


def _parse_manifest(path: Path, root: Path, text: str) -> list[ManifestRow]:
    reader = csv.reader(io.StringIO(text, newline=""))
    header = next(reader, None)
    if header is None or tuple(h.strip() for h in header) != COLUMNS:
        raise PixelpilotError(f"{path}: header must be {','.join(COLUMNS)} (got {str(header)[:80]}); fix line 1")
    rows: list[ManifestRow] = []
    seen: dict[tuple[str, int, int, int], int] = {}
    for line, rec in enumerate(reader, start=2):
        if not rec or all(not x.strip() for x in rec):
            continue
        where = f"{path} row {line}"
        if len(rec) != len(COLUMNS):
            raise PixelpilotError(f"{where}: expected {len(COLUMNS)} columns, got {len(rec)}; "
                                  f"write {','.join(COLUMNS)}")
        vehicle, l1, l2, cap, rel = (x.strip() for x in rec)
        if not vehicle:
            raise PixelpilotError(f"{where}: empty vehicle name; name the vehicle")
        row = ManifestRow(line, vehicle, _int(l1, "lamp1", where, 0, 254), _int(l2, "lamp2", where, 0, 254),
                          _int(cap, "capture", where, 0, None), (root / rel) if rel else root)
        if not rel or not _is_file(row.path):
            raise PixelpilotError(f"{where}: image file {row.path} not found; fix the path or add the file")
        key = (vehicle, row.lamp1, row.lamp2, row.capture)
        if key in seen:
            raise PixelpilotError(f"{where}: duplicates row {seen[key]} (same vehicle, lamps and capture); "
                                  "remove one or number the captures")
        seen[key] = line
        rows.append(row)
    if not rows:
        raise PixelpilotError(f"{path}: no image rows; add one row per image")
    _check_grid(path, rows)
    return rows


def _check_grid(path: Path, rows: list[ManifestRow]) -> None:
    by_vehicle: dict[str, list[ManifestRow]] = {}
    for r in rows:
        by_vehicle.setdefault(r.vehicle, []).append(r)
    for vehicle, vr in by_vehicle.items():
        l1 = sorted({r.lamp1 for r in vr})
        l2 = sorted({r.lamp2 for r in vr})
        caps: dict[tuple[int, int], set[int]] = {}
        first: dict[tuple[int, int], int] = {}
        for r in vr:
            caps.setdefault((r.lamp1, r.lamp2), set()).add(r.capture)
            first.setdefault((r.lamp1, r.lamp2), r.line)
        for a in l1:
            for b in l2:
                if (a, b) not in caps:
                    raise PixelpilotError(
                        f"{path}: incomplete grid for vehicle {vehicle!r}: no image for lamp1={a}, lamp2={b} "
                        f"({len(l1)}x{len(l2)} levels expected); capture it or remove those levels")
        n = max(len(c) for c in caps.values())
        for key, c in caps.items():
            if len(c) != n:
                raise PixelpilotError(
                    f"{path} row {first[key]}: vehicle {vehicle!r} lamp1={key[0]}, lamp2={key[1]} has "
                    f"{len(c)} captures, other settings have {n}; give every setting the same number")


@dataclass
class VehicleImages:
    """One vehicle's images, sorted by combined level."""

    vehicle: str
    lamps: np.ndarray      # (S, 2) int DALI levels
    level: np.ndarray      # (S,) combined level
    images: np.ndarray     # (S, C, 3, H, W) uint8

    @property
    def n_settings(self) -> int:
        return self.images.shape[0]

    @property
    def n_captures(self) -> int:
        return self.images.shape[1]


def _read_image(row: ManifestRow, path: Path, size: tuple[int, int] | None) -> np.ndarray:
    try:
        data = np.fromfile(row.path, dtype=np.uint8) if row.path.stat().st_size <= IMAGE_MAX_BYTES else None
    except OSError:
        data = None
    head = data[:24].tobytes() if data is not None else b""
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) == 24:  # refuse a decompression bomb before decoding
        w, h = struct.unpack(">II", head[16:24])
        if w * h > IMAGE_MAX_PIXELS:
            raise PixelpilotError(f"{path} row {row.line}: image {row.path} is {w}x{h} pixels, more than "
                                  f"{IMAGE_MAX_PIXELS:,}; use captures of a camera's size")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data is not None and data.size else None
    if img is None:
        raise PixelpilotError(f"{path} row {row.line}: cannot read image {row.path}; replace it with a PNG/JPEG")
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if size is not None and (img.shape[1], img.shape[0]) != size:
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    return img.transpose(2, 0, 1)


def load_vehicles(manifests: Sequence[str | Path], vehicles: Sequence[str] | None = None,
                  size: tuple[int, int] | None = None, combined: str = "mean") -> list[VehicleImages]:
    """Load vehicles from one or more manifests; ``size`` = (width, height) resizes captured images."""
    key = tuple((str(Path(m).expanduser().resolve()), os.path.getmtime(Path(m).expanduser()))
                if Path(m).expanduser().is_file() else (str(m), 0.0) for m in manifests)
    return list(_load_cached(key, tuple(vehicles) if vehicles is not None else None, size, combined))


@functools.lru_cache(maxsize=8)
def _load_cached(key: tuple, vehicles: tuple[str, ...] | None, size: tuple[int, int] | None,
                 combined: str) -> tuple[VehicleImages, ...]:
    # Cached per process: a SyncVectorEnv of n envs reads the PNGs once. Arrays are read-only so
    # that sharing them is safe.
    rows_by_vehicle: dict[str, tuple[Path, list[ManifestRow]]] = {}
    for mpath, _ in key:
        for r in read_manifest(mpath):
            if r.vehicle in rows_by_vehicle and rows_by_vehicle[r.vehicle][0] != Path(mpath):
                raise PixelpilotError(f"vehicle {r.vehicle!r} appears in {rows_by_vehicle[r.vehicle][0]} and "
                                      f"{mpath}; give each vehicle one manifest")
            rows_by_vehicle.setdefault(r.vehicle, (Path(mpath), []))[1].append(r)
    names = list(vehicles) if vehicles is not None else list(rows_by_vehicle)
    out = []
    for name in names:
        if name not in rows_by_vehicle:
            raise PixelpilotError(f"vehicle {name!r} is in none of the manifests; available: "
                                  f"{', '.join(rows_by_vehicle)}")
        mpath, rows = rows_by_vehicle[name]
        settings = sorted({(r.lamp1, r.lamp2) for r in rows})
        lamps = np.array(settings, dtype=np.int64)
        level = combined_level(lamps[:, 0], lamps[:, 1], combined)
        order = np.lexsort((lamps[:, 1], lamps[:, 0], level))
        lamps, level = lamps[order], level[order]
        index = {tuple(lamps[i]): i for i in range(len(lamps))}
        caps = sorted({r.capture for r in rows})
        cap_index = {}
        for r in rows:  # captures numbered per setting in order of their capture id
            cap_index.setdefault((r.lamp1, r.lamp2), []).append(r)
        first = _read_image(rows[0], mpath, size)
        images = np.empty((len(lamps), len(caps), *first.shape), dtype=np.uint8)
        for (a, b), rs in cap_index.items():
            for k, r in enumerate(sorted(rs, key=lambda r: r.capture)):
                img = _read_image(r, mpath, size)
                if img.shape != first.shape:
                    raise PixelpilotError(f"{mpath} row {r.line}: image is {img.shape[2]}x{img.shape[1]}, row "
                                          f"{rows[0].line} is {first.shape[2]}x{first.shape[1]}; use one size")
                images[index[(a, b)], k] = img
        images.setflags(write=False)
        out.append(VehicleImages(name, lamps, level, images))
    return tuple(out)


def split_captures(v: VehicleImages, test_fraction: float = 1 / 3, seed: int = 0) -> tuple[VehicleImages, VehicleImages]:
    """Paper 000 section IV: 2:1 train/test split of a vehicle's images, stratified per setting.

    Of each setting's C captures, round(C * test_fraction) chosen at random go to test, so that every
    setting is present in both (the paper's test set has 400 images per car, one per setting).
    """
    c = v.n_captures
    n_test = int(round(c * test_fraction))
    if not 1 <= n_test < c:
        raise PixelpilotError(f"vehicle {v.vehicle!r} has {c} captures per setting; a train/test split needs "
                              "at least 2 (the studio renders 3)")
    rng = np.random.default_rng([seed, sum(map(ord, v.vehicle))])
    perm = np.argsort(rng.random((v.n_settings, c)), axis=1)
    test_idx, train_idx = np.sort(perm[:, :n_test], 1), np.sort(perm[:, n_test:], 1)
    s = np.arange(v.n_settings)[:, None]
    train = v.images[s, train_idx]
    test = v.images[s, test_idx]
    train.setflags(write=False)
    test.setflags(write=False)
    return (VehicleImages(v.vehicle, v.lamps, v.level, train), VehicleImages(v.vehicle, v.lamps, v.level, test))
