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

# The sections make bench writes, in order: (key for --only, title). BENCHMARKS.md holds these and
# nothing else; the record of experiments tried is docs/experiments/<world>.md.
SECTIONS = [
    ("core", "Core learner (issue 2)"),
    ("solve", "Time to solve: PQN, DQN, SB3 (issue 11)"),
    ("solve-navigation", "Time to solve navigation: PQN, DQN (issue 11)"),
    ("solve-illumination", "Time to solve illumination: PQN, DQN (issue 11)"),
    ("pqn-device", "PQN on the torch batch (issue 11)"),
    ("illumination", "Illumination (issue 3)"),
    ("navigation", "Navigation (issue 4)"),
    ("dreams", "Dreams (issue 4)"),
    ("world-model", "World-model dreams: DQN in imagination (issue 45)"),
    ("attacks", "Attacks (issue 5)"),
    ("drone", "Drone world (issue 12)"),
    ("driving", "Driving (issue 13)"),
    ("robot", "Robot (issue 14)"),
    ("deploy", "Field export: ONNX latency (issue 15)"),
    ("rigs", "Episode videos and serve to a rig (issue 44)"),
    ("ray", "Render-bound sampling on Ray actors (issue 15)"),
    ("atari", "Atari: Breakout throughput and replay memory (issue 42)"),
]


def _prefix(title: str) -> str:
    return title.split(" (")[0]


def hand_notes(section: str) -> str:
    """What was written by hand below a measured section's ``_Section took N s._`` line. Pure."""
    m = TOOK.search(section)
    return section[m.end():].strip() if m else ""


def hand_written(previous: dict[str, str], sections: list[tuple[str, str]]) -> list[str]:
    """Problems with an existing BENCHMARKS.md that a rewrite would lose: a section this script does
    not write, or notes below a section's ``_Section took`` line (one line each, naming the fix). Pure."""
    mine = {_prefix(title) for _, title in sections}
    where = "move it to docs/experiments/<world>.md (BENCHMARKS.md holds only what make bench writes)"
    out = [f"section '{t}' is not one make bench writes; {where}"
           for t in previous if t not in mine and t != "Benchmarks"]
    out += [f"section '{t}' has text below its '_Section took' line; {where}"
            for t, body in previous.items() if t in mine and hand_notes(body)]
    return out


def assemble(header: list[str], sections: list[tuple[str, str]], measured: dict[str, tuple[str, float]],
             previous: dict[str, str]) -> str:
    """BENCHMARKS.md from ``header``, the sections in order (``(key, title)``), those ``measured`` now
    (key -> (body, seconds)) and the ``previous`` file's sections (:func:`_sections`): a section not
    measured now stays as it was; nothing else is written. Pure."""
    parts = list(header)
    for key, title in sections:
        kept = previous.get(_prefix(title))
        if key not in measured:
            if kept:  # keep the last measured section as it was
                parts += [kept, ""]
            continue
        body, seconds = measured[key]
        head = [] if body.lstrip().startswith("## ") else [f"## {title}", ""]
        parts += [*head, body, "", f"_Section took {seconds:.0f} s._", ""]
    return "\n".join(parts).rstrip() + "\n"


def _measurers(args) -> dict:
    """key -> the function that measures that section (the benchmarks/ scripts, imported here: they
    are heavy, and a refused BENCHMARKS.md should be refused before they load)."""
    import bench_atari
    import bench_attacks
    import bench_core
    import bench_deploy
    import bench_dreams
    import bench_drone
    import bench_driving
    import bench_navigation
    import bench_ray
    import bench_rigs
    import bench_robot
    import bench_solve
    import bench_world_model

    pairs = lambda items: {k: Path(v) for k, _, v in (i.partition("=") for i in items)}  # noqa: E731
    runs, defended = pairs(args.attack_run), pairs(args.attack_defended)
    out = {"core": bench_core.main, "solve": bench_solve.main,
           "solve-navigation": bench_solve.main_navigation,
           "solve-illumination": bench_solve.main_illumination,
           "pqn-device": bench_solve.main_device, "navigation": bench_navigation.main,
           "dreams": bench_dreams.main, "world-model": lambda: bench_world_model.main(tuple(args.world_model_worlds), tuple(args.world_model_seeds)),
           "attacks": lambda: bench_attacks.main(runs=runs or None, defended=defended or None),
           "drone": lambda: bench_drone.main(["--face-range"]), "driving": lambda: bench_driving.main([]),
           "robot": lambda: bench_robot.main([]), "deploy": bench_deploy.main, "rigs": bench_rigs.main,
           "ray": lambda: bench_ray.main([]), "atari": bench_atari.main}
    try:
        import bench_illumination
        out["illumination"] = bench_illumination.main
    except ImportError as exc:
        print(f"skipping illumination benchmarks: {exc}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=[key for key, _ in SECTIONS], nargs="+")
    ap.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md")
    ap.add_argument("--attack-run", action="append", default=[], metavar="NAME=DIR",
                    help="attacks: measure this trained run instead of training one (illumination, navigation)")
    ap.add_argument("--attack-defended", action="append", default=[], metavar="NAME=DIR",
                    help="attacks: an already defended copy of the illumination run")
    ap.add_argument("--world-model-worlds", nargs="+", default=["navigation", "cartpole-pixels"],
                    help="world-model: the worlds compared (bench_world_model.WORLDS), NAME or NAME:0,1 (its own seeds)")
    ap.add_argument("--world-model-seeds", type=int, nargs="+", default=[0, 1, 2], help="world-model: the seeds")
    args = ap.parse_args()
    previous = _sections(args.out)
    problems = hand_written(previous, SECTIONS)
    if problems:  # before an hour of measuring, not after: nothing is written
        for line in problems:
            print(f"{args.out}: {line}", file=sys.stderr)
        raise SystemExit(2)
    header = ["# Benchmarks", "",
              f"Written by `make bench` (`.venv/bin/python benchmarks/run_all.py`) on "
              f"{dt.date.today().isoformat()}. Ratios are measured side by side in one run on the same "
              "machine; absolute times depend on the machine and on what else runs on it.", "",
              f"Machine of this writing: {describe()}. Learning figures are bit-identical only on the same "
              "CPU kernels (docs/determinism.md).", ""]
    measure = _measurers(args)
    measured: dict[str, tuple[str, float]] = {}
    for key, title in SECTIONS:
        if (args.only and key not in args.only) or key not in measure:
            continue
        fn = measure[key]
        t = time.perf_counter()
        print(f"== {title}", flush=True)
        body = fn()
        measured[key] = (body, time.perf_counter() - t)
    text = assemble(header, SECTIONS, measured, previous)
    atomic_write_text(args.out, text)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
