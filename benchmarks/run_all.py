"""`make bench`: run every benchmark side by side in one process and write BENCHMARKS.md."""

from __future__ import annotations

import argparse
import datetime as dt
import os
import re
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from pixelpilot.core.io import atomic_write_text
from pixelpilot.core.machine import describe


def _sections(path: Path) -> dict[str, str]:
    """'## ' sections of an existing BENCHMARKS.md, keyed by a title prefix they start with."""
    if not path.is_file():
        return {}
    out, cur, title = {}, [], None
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            if title:
                out[title] = "\n".join(cur).rstrip()
            title, cur = line[3:].split(" (")[0], [line]
        elif title:
            cur.append(line)
    if title:
        out[title] = "\n".join(cur).rstrip()
    return out


TOOK = re.compile(r"^_Section took \d+ s\._$", re.M)


def hand_notes(section: str) -> str:
    """What was written by hand below a measured section's ``_Section took N s._`` line: kept when
    the section is measured again (``--only``), so notes on a table are not lost with it. Pure."""
    m = TOOK.search(section)
    return section[m.end():].strip() if m else ""


def assemble(header: list[str], sections: list[tuple[str, str]], measured: dict[str, tuple[str, float]],
             previous: dict[str, str]) -> str:
    """BENCHMARKS.md from ``header``, the sections in order (``(key, title)``), those ``measured`` now
    (key -> (body, seconds)) and the ``previous`` file's sections (:func:`_sections`): a section not
    measured now stays as it was; a measured one keeps the notes written below its last table; sections
    this script does not write (by hand, or by a world's own script) follow. Pure."""
    parts = list(header)
    for key, title in sections:
        kept = previous.get(title.split(" (")[0])
        if key not in measured:
            if kept:  # keep the last measured section as it was
                parts += [kept, ""]
            continue
        body, seconds = measured[key]
        head = [] if body.lstrip().startswith("## ") else [f"## {title}", ""]
        notes = hand_notes(kept) if kept else ""
        parts += [*head, body, "", f"_Section took {seconds:.0f} s._", "", *([notes, ""] if notes else [])]
    mine = {title.split(" (")[0] for _, title in sections}
    parts += [body + "\n" for title, body in previous.items() if title not in mine and title != "Benchmarks"]
    return "\n".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=["core", "solve", "solve-navigation", "solve-illumination", "pqn-device", "illumination", "navigation", "dreams", "attacks", "drone", "driving", "robot", "deploy", "ray"], nargs="+")
    ap.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md")
    ap.add_argument("--attack-run", action="append", default=[], metavar="NAME=DIR",
                    help="attacks: measure this trained run instead of training one (illumination, navigation)")
    ap.add_argument("--attack-defended", action="append", default=[], metavar="NAME=DIR",
                    help="attacks: an already defended copy of the illumination run")
    args = ap.parse_args()
    import bench_core
    import bench_solve
    sections = [("core", "Core learner (issue 2)", bench_core.main),
                ("solve", "Time to solve: PQN, DQN, SB3 (issue 11)", bench_solve.main),
                ("solve-navigation", "Time to solve navigation: PQN, DQN (issue 11)", bench_solve.main_navigation),
                ("solve-illumination", "Time to solve illumination: PQN, DQN (issue 11)",
                 bench_solve.main_illumination),
                ("pqn-device", "PQN on the torch batch (issue 11)", bench_solve.main_device)]
    try:
        import bench_illumination
        sections.append(("illumination", "Illumination (issue 3)", bench_illumination.main))
    except ImportError as exc:
        print(f"skipping illumination benchmarks: {exc}")
    import bench_dreams
    import bench_navigation
    sections.append(("navigation", "Navigation (issue 4)", bench_navigation.main))
    sections.append(("dreams", "Dreams (issue 4)", bench_dreams.main))
    import bench_attacks
    import bench_deploy
    import bench_drone
    import bench_driving
    import bench_robot
    pairs = lambda items: {k: Path(v) for k, _, v in (i.partition("=") for i in items)}  # noqa: E731
    runs, defended = pairs(args.attack_run), pairs(args.attack_defended)
    sections.append(("attacks", "Attacks (issue 5)",
                     lambda: bench_attacks.main(runs=runs or None, defended=defended or None)))
    sections.append(("drone", "Drone world (issue 12)", lambda: bench_drone.main(["--face-range"])))
    sections.append(("driving", "Driving (issue 13)", lambda: bench_driving.main([])))
    sections.append(("robot", "Robot (issue 14)", lambda: bench_robot.main([])))
    sections.append(("deploy", "Field export: ONNX latency (issue 15)", bench_deploy.main))
    import bench_ray
    sections.append(("ray", "Render-bound sampling on Ray actors (issue 15)", lambda: bench_ray.main([])))
    header = ["# Benchmarks", "",
              f"Written by `make bench` (`.venv/bin/python benchmarks/run_all.py`) on "
              f"{dt.date.today().isoformat()}. Ratios are measured side by side in one run on the same "
              "machine; absolute times depend on the machine and on what else runs on it.", "",
              f"Machine of this writing: {describe()}. Learning figures are bit-identical only on the same "
              "CPU kernels (docs/determinism.md).", ""]
    previous = _sections(args.out)
    measured: dict[str, tuple[str, float]] = {}
    for key, title, fn in sections:
        if args.only and key not in args.only:
            continue
        t = time.perf_counter()
        print(f"== {title}", flush=True)
        body = fn()
        measured[key] = (body, time.perf_counter() - t)
    text = assemble(header, [(k, t) for k, t, _ in sections], measured, previous)
    atomic_write_text(args.out, text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
