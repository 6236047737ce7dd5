"""The CLI's commands as functions: ``cli.py`` parses arguments and calls these (and the task registry).

Each takes plain values, does the work through the layers below, and returns what the CLI prints.
Folders given with ``--run`` may be a run or a task's ``--out`` folder (:func:`find_run`).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import torch
import yaml

from pixelpilot.config import RunConfig, config_from_dict, load_config
from pixelpilot.config.schema import MAX_SEED
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import StagedFolder, atomic_write_text
from pixelpilot.evaluation.evaluate import evaluate_run
from pixelpilot.robustness.compare import check_comparable, compare_grids, render_comparison, staged_baseline, train_seconds
from pixelpilot.robustness.defenses import defended_config
from pixelpilot.robustness.grid import AttackGrid, run_attack_grid
from pixelpilot.runs import auto_threads
from pixelpilot.runs.checkpoints import saved_config
from pixelpilot.runs.folder import find_run
from pixelpilot.runs.outputs import check_evaluation_target, check_new_run, check_not_in_run, check_output, owns_output
from pixelpilot.tasks.common import train_config
from pixelpilot.tasks.registry import TaskOptions
from pixelpilot.training.loop import TrainResult


MAX_EPISODES = 100_000


def check_play_args(episodes: int | None, seed: int | None, epsilon: float | None = None) -> None:
    """evaluate/attack arguments, checked before anything is loaded or played."""
    if episodes is not None and not 1 <= episodes <= MAX_EPISODES:
        raise PixelpilotError(f"--episodes {episodes}: need 1 to {MAX_EPISODES:,} episodes")
    if seed is not None and not 0 <= seed <= MAX_SEED:
        raise PixelpilotError(f"--seed {seed}: seeds are whole numbers from 0 to {MAX_SEED:,}")
    if epsilon is not None and not (math.isfinite(epsilon) and 0.0 <= epsilon <= 1.0):
        raise PixelpilotError(f"--epsilon {epsilon}: the exploration rate is a number in [0, 1]")


def _no_task_section(cfg: RunConfig, source: Path | None) -> None:
    if cfg.task:
        raise PixelpilotError(f"{source or 'config'}: the task: section ({', '.join(map(str, cfg.task))}) is read "
                              "by pixelpilot run TASK, not by train; remove it or run the task")


def train_command(config: Path | None, overrides: list[str], out: Path | None, resume: Path | None,
                  quiet: bool) -> TrainResult:
    if resume is not None:
        if out is not None:
            raise PixelpilotError("pass either --resume DIR or --out DIR, not both")
        run_dir = find_run(resume, "--resume")
        if config is not None:
            cfg = load_config(config, overrides)
            _no_task_section(cfg, config)
        else:
            base = saved_config(run_dir).model_dump(mode="json")
            cfg = load_config(None, overrides, base=base) if overrides else config_from_dict(base)
        return train_config(cfg, run_dir, resume=True, quiet=quiet)
    cfg = load_config(config, overrides)
    _no_task_section(cfg, config)
    out = out or Path("runs") / cfg.name
    check_new_run(out)
    return train_config(cfg, out, quiet=quiet)


def check_video(video: int | None) -> int:
    if video is not None and video < 0:
        raise PixelpilotError(f"--video {video}: give the number of episodes to record (0: none)")
    return video or 0


def evaluate_command(run: Path, episodes: int | None, seed: int | None, epsilon: float | None, device: str,
                     checkpoint: str, force: bool = False, video: int | None = None) -> dict:
    check_play_args(episodes, seed, epsilon)
    video = check_video(video)
    run_dir = find_run(run)
    check_evaluation_target(run_dir, force)
    # torch's threads as the run was trained (its default, one per core, stalls a small network's forward
    # passes on cores other work shares: 22 ms each for illumination's, against 0.1 ms on one thread)
    torch.set_num_threads(saved_config(run_dir).train.torch_threads or auto_threads())
    m = evaluate_run(run_dir, episodes=episodes, seed=seed, epsilon=epsilon, device=device,
                     checkpoint=checkpoint, video=video)
    out = {k: m[k] for k in ("episodes", "mean_return", "return_ci95", "mean_length") if k in m}
    if video:
        out["videos"] = [str(run_dir / "videos" / v["mp4"]) for v in m["videos"]]
    return out


def parse_env_overrides(items: list[str]) -> dict:
    """``--env KEY=VALUE`` items as evaluation env kwargs (values read as YAML: false, 3, 0.5, text)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip().isidentifier():
            raise PixelpilotError(f"--env {item!r} is invalid; pass KEY=VALUE, e.g. --env aeb=false")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise PixelpilotError(f"--env {item!r}: the value is not valid YAML; pass e.g. true, 3, 0.5") from None
    return out


def attack_command(run: Path, out: Path, grid: AttackGrid, force: bool = False,
                   env_overrides: list[str] | None = None) -> dict:
    check_play_args(grid.episodes, grid.seed)
    eval_kwargs = parse_env_overrides(env_overrides or [])
    run_dir = find_run(run)
    check_output(out, "attack", force, own_run=run_dir)
    # metrics, report and figures are staged beside OUT and swapped in together: the old set or the new one
    with StagedFolder(out, keep=not owns_output(out, "attack")) as stage:
        m = run_attack_grid(run_dir, replace(grid, specs=grid.specs or None, eval_kwargs=eval_kwargs or None),
                            out=stage)
    return {"clean": round(m["clean"]["mean_return"], 4),
            **{t: round(m["attacks"][t]["mean_return"], 4) for t in m["ranking"]}}


def attack_compare_command(run: Path, compare: Path, out: Path, grid: AttackGrid, force: bool = False) -> dict:
    check_play_args(grid.episodes, grid.seed)
    grid = replace(grid, specs=grid.specs or None, video=0)  # the comparison records no videos
    run = find_run(run)
    check_output(out, "attack", force, own_run=run)
    if not (Path(compare) / "metrics.json").is_file() or (Path(compare) / "config.yaml").is_file():
        compare = find_run(compare, "--compare")
    check_comparable(run, compare)
    with StagedFolder(out, keep=not owns_output(out, "attack")) as stage, \
            staged_baseline(compare, stage, grid) as base:
        m = run_attack_grid(run, replace(grid, specs=base.specs, episodes=base.episodes, seed=base.seed), out=stage)
        c = compare_grids(base.metrics, {"defended": m}, train_s={"vanilla": base.train_s,
                                                                   "defended": train_seconds(run)})
        atomic_write_text(stage / "comparison.json", json.dumps(c, indent=2))
        atomic_write_text(stage / "comparison.md", render_comparison(c))
        base.commit()
    s = c["summary"]["defended"]
    return {"goal_met": f"{s['goal_met']}/{s['attacks']}", "misses": s["misses"]}


def defend_command(run: Path, specs: list[str], out: Path, overrides: list[str] | None = None,
                   quiet: bool = False) -> TrainResult:
    """Retrain a defended copy of a run into ``out``; everything is checked before ``out`` is written."""
    run_dir, out = find_run(run), Path(out)
    cfg = defended_config(saved_config(run_dir), specs, overrides)
    check_not_in_run(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise PixelpilotError(f"--out {out} is not an empty folder; choose a new folder for the defended run")
    return train_config(cfg, out, quiet=quiet)


def export_command(run: Path, fmt: str, out: Path, checkpoint: str | None, force: bool = False) -> dict:
    if fmt != "onnx":
        raise PixelpilotError(f"--format {fmt}: pixelpilot exports onnx; use --format onnx")
    if Path(out).exists() and not force:
        raise PixelpilotError(f"--out {out} already exists; choose a new file name or pass --force")
    run_dir = find_run(run)
    best = (run_dir / "checkpoints" / "best" / "best.json").is_file()
    # deferred: onnx (and ml_dtypes), ~1.5 s of every command's start where imported at the top
    from pixelpilot.deploy.onnx import export_onnx

    meta = export_onnx(run_dir, out, checkpoint or ("best" if best else "latest"))
    return {"model": str(out), "inputs": [s["name"] for s in meta["observation"]], "actions": meta["action_names"],
            "checkpoint_step": meta["checkpoint_step"]}


def serve_command(model: Path, source: str, max_frames: int | None, send: str | None = None,
                  lamps: str | None = None) -> int:
    if max_frames is not None and max_frames < 1:
        raise PixelpilotError(f"--max-frames {max_frames}: give at least 1")
    # deferred: onnx and onnxruntime, imported by the commands that use them
    from pixelpilot.deploy.serve import serve

    return serve(model, source, max_frames, send=send, lamps=lamps)


def list_envs() -> list[tuple[str, str, bool]]:
    """pixelpilot's registered envs: (id, entry point, has a native batch)."""
    out = []
    for env_id, spec in sorted(gym.registry.items()):
        if env_id.startswith("pixelpilot/"):
            out.append((env_id, str(spec.entry_point), spec.vector_entry_point is not None))
    return out


__all__ = ["attack_command", "attack_compare_command", "check_play_args", "defend_command", "detect_command",
           "evaluate_command",
           "list_envs", "train_command"]


def detect_command(action: str, options: TaskOptions, fold: int = 0) -> dict:
    """``pixelpilot detect train|eval``: the robot's detector on one fold (pixelpilot.tasks.robot.detect)."""
    # deferred: the robot world and the detector pull in mujoco and OpenCV, which other commands do not need
    from pixelpilot.tasks.robot.detect import detect_eval, detect_train

    return (detect_train if action == "train" else detect_eval)(options, fold)
