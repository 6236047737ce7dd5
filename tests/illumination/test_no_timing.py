"""No timing in the results: the same config and seed give the same figures on a quiet and on a loaded
machine (issue 40). The small illumination task (pixels, the natively batched env, periodic evaluation
picking ``best``, the protocol evaluation and its baselines) runs twice, the second time beside two
processes that keep both cores busy; every figure but the clocks must agree to the bit."""

import json
import multiprocessing as mp
import os
import subprocess
import time
from pathlib import Path

from test_illum_task import PIXELPILOT, _tiny_overrides

# keys that are clocks or speeds (seconds, steps per second): the only ones allowed to differ
CLOCK_SUFFIXES = ("_s", "_ms", "steps_per_s", "time_s")


def _burn(stop_at: float) -> None:
    x = 0
    while time.monotonic() < stop_at:     # bounded: ends by itself even if the test dies
        x = (x * 31 + 7) % 1_000_003


def _figures(obj, path=""):
    """Every leaf of a JSON document with its path, clocks left out."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if isinstance(k, str) and (k.endswith(CLOCK_SUFFIXES) or k == "training_wall_clock_s"):
                continue
            yield from _figures(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _figures(v, f"{path}[{i}]")
    else:
        yield path, obj


def _run(out: Path, cache: Path) -> dict:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    sets = ["--set", "eval.interval=200", "--set", "eval.episodes=2", "--set", "train.checkpoint_interval=200"]
    proc = subprocess.run([str(PIXELPILOT), "run", "illumination", "--out", str(out), *_tiny_overrides(cache), *sets],
                          capture_output=True, text=True, timeout=400, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = out / "run"
    lines = {name: [json.loads(x) for x in (run / name).read_text().splitlines()]
             for name in ("progress.jsonl", "evaluations.jsonl")}
    return {"metrics": json.loads((out / "metrics.json").read_text()), **lines}


def test_same_figures_on_a_quiet_and_a_loaded_machine(tmp_path, tiny_studio):
    cache, _, _ = tiny_studio
    quiet = _run(tmp_path / "quiet", cache)
    burners = [mp.get_context("spawn").Process(target=_burn, args=(time.monotonic() + 300,), daemon=True)
               for _ in range(2)]
    for p in burners:
        p.start()
    try:
        loaded = _run(tmp_path / "loaded", cache)
    finally:
        for p in burners:
            p.terminate()
            p.join()
    assert len(quiet["evaluations.jsonl"]) >= 2        # the periodic evaluation ran and picked a best
    for part in quiet:
        a, b = dict(_figures(quiet[part])), dict(_figures(loaded[part]))
        # the report's own paths name the two folders; everything else must be the same to the bit
        a = {k: v for k, v in a.items() if not (isinstance(v, str) and str(tmp_path) in v)}
        b = {k: v for k, v in b.items() if not (isinstance(v, str) and str(tmp_path) in v)}
        assert a.keys() == b.keys(), part
        differ = {k: (a[k], b[k]) for k in a if a[k] != b[k]}
        assert not differ, f"{part}: figures that changed with the machine's load: {list(differ.items())[:5]}"
