"""World-model dreams (issue 45): DQN real-only vs DQN + dreams (config ``dream:``) at the same small
real budget, side by side on each world and seed, one torch thread each.

    .venv/bin/python benchmarks/bench_world_model.py [--worlds navigation cartpole-pixels illumination]
        [--seeds 0 1 2] [--results runs/bench-world-model] [--only-run WORLD:VARIANT:SEED]

Each run's figures are kept as ``RESULTS/WORLD-VARIANT-seedN.json`` (a rerun measures only the runs
that are missing, so pieces can run in separate processes); ``main()`` assembles the BENCHMARKS.md
section from them: the final score (the last periodic evaluation's) with 95 % t-intervals over seeds,
dream / real, the real steps at which the dream runs first reach real-only's mean final score (as a
share of the budget), wall clock dream / real, and where the world model errs (held-out one-step and
k-step frame error against copying the newest frame, reward error against the mean reward,
termination accuracy and recall).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from pixelpilot.config import config_from_dict, config_to_yaml, load_config
from pixelpilot.core.io import atomic_write_json
from pixelpilot.dreams.accounting import error_by_step, k_step_errors, one_step_errors
from pixelpilot.dreams.frames import model_batch, split_slots
from pixelpilot.dreams.rules import WORLD_RULES
from pixelpilot.dreams.world_model import ModelSettings, ModelShape, WorldModel
from pixelpilot.envs import make_vector_env
from pixelpilot.evaluation.stats import t_ci95
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.reporting.logger import read_progress
from pixelpilot.runs import load_counters
from pixelpilot.tasks.common import train_config
from pixelpilot.tasks.registry import TaskOptions, get_task
from pixelpilot.tasks.runner import load_task
from pixelpilot.training.collector import Collector

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "runs" / "bench-world-model"

# the dream: section every world gets (not tuned per world; docs/experiments/learners.md 2026-12-25): a small
# conv model (width 16) on 2 context frames, its frame loss weighting the pixels that change 11x (the agent
# faded from dreamed frames without), its heads trained on its own predicted frames (as they read them in
# dreams); rollouts of 5 imagined steps (the moving-pixel error grows ~10x from step 1 to 5) from 64 real
# states every 250 real steps, as many imagined rows as real ones in each update; sized for a 3k-step run
DREAM = {"kind": "conv", "context_frames": 2, "horizon": 5, "dream_ratio": 1.0, "warmup_steps": 2000,
         "interval": 250, "refit_interval": 500, "first_fit_steps": 300, "fit_steps": 100,
         "model_batch_size": 32, "width": 16, "rollouts": 64, "dream_capacity": 20_000, "moving_weight": 10.0,
         "heads_on": "predicted"}

# CartPole seen from its picture, which nobody here tuned anything for: generic pixel-DQN settings
CARTPOLE_PIXELS = {
    "name": "cartpole-pixels",
    "env": {"id": "CartPole-v1", "num_envs": 4, "vectorization": "sync", "kwargs": {"render_mode": "rgb_array"},
            "wrappers": [{"name": "pixelpilot.envs.pixels:RenderedObservation", "kwargs": {"size": 40}}]},
    "network": {"name": "conv", "layers": [[16, 5, 2], [32, 5, 2], [32, 3, 2]], "fc_size": 128},
    "agent": {"learning_rate": 5e-4, "batch_size": 32, "learning_starts": 1000, "train_freq": 1,
              "target_update_interval": 1000, "exploration_fraction": 0.2, "exploration_final_eps": 0.02},
    "replay": {"capacity": 20_000, "frame_stack": 2},
    "train": {"device": "cpu", "torch_threads": 1, "save_replay": "never", "log_interval": 1000},
    "eval": {"episodes": 5, "interval": 2000},
}

# Acrobot seen from its picture, with the same generic settings (only the env id differs)
ACROBOT_PIXELS = {**CARTPOLE_PIXELS, "name": "acrobot-pixels", "env": {**CARTPOLE_PIXELS["env"], "id": "Acrobot-v1"}}

# world -> (config source, the metric compared, periodic evaluation every N real steps, episodes, the real
# budget). A budget where real-only is neither at its ceiling nor at zero (docs/experiments/learners.md,
# 2026-12-25): navigation's real-only DQN is at 0.98 by 10k real steps
WORLDS = {
    "navigation": ("navigation.yaml", "success_rate", 500, 50, 3_000),
    "cartpole-pixels": (CARTPOLE_PIXELS, "mean_return", 2000, 5, 10_000),
    "acrobot-pixels": (ACROBOT_PIXELS, "mean_return", 2000, 5, 10_000),
    "illumination": ("illumination.yaml", "mean_return", 2000, 6, 10_000),
}


def budget(world: str) -> int:
    return WORLDS[world][4]


def world_config(world: str, variant: str, seed: int):
    source, _, every, episodes, steps = WORLDS[world]
    over = [f"train.seed={seed}", f"train.total_timesteps={steps}", f"eval.interval={every}",
            f"eval.episodes={episodes}", "train.checkpoint_interval=10000000", "train.torch_threads=1"]
    if variant == "dream":   # rewards and ends: the world's own rules where it declares them (dreams/rules.py)
        env_id = source["env"]["id"] if isinstance(source, dict) else load_config(ROOT / "configs" / source).env.id
        over.append("dream=" + json.dumps({**DREAM, "outcomes": "world" if env_id in WORLD_RULES else "learned"}))
    if world == "illumination":  # the task renders (or finds cached) its images and calibrates its zone
        opts = TaskOptions(out=Path(tempfile.gettempdir()), config=ROOT / "configs" / source, overrides=over, quiet=True)
        return load_task(get_task("illumination"), opts).train_cfg
    if isinstance(source, dict):
        cfg = config_from_dict(source)
        return load_config_from(cfg, over)
    return load_config(ROOT / "configs" / source, over)


def load_config_from(cfg, over: list[str]):
    """A dict-made config with ``key=value`` overrides, through the loader (as --set would)."""
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as fh:
        fh.write(config_to_yaml(cfg))
    try:
        return load_config(Path(fh.name), over)
    finally:
        Path(fh.name).unlink()


def measure(world: str, variant: str, seed: int, keep: Path | None = None) -> dict:
    """Train one run; its periodic evaluations, wall clock (evaluations excluded), dream figures and the
    machine's 1-minute load before and after. A dream run's page (``dream/report.md`` and its picture of
    real frames beside dreamed continuations) is copied to ``keep``."""
    torch.set_num_threads(1)
    metric = WORLDS[world][1]
    tmp = Path(tempfile.mkdtemp())
    load0 = os.getloadavg()[0]
    try:
        result = train_config(world_config(world, variant, seed), tmp / "run", quiet=True)
        if keep is not None and (tmp / "run" / "dream").is_dir():
            keep.mkdir(parents=True, exist_ok=True)
            for name in ("report.md", "continuations.png", "accounting.json"):
                if (tmp / "run" / "dream" / name).is_file():
                    shutil.copy2(tmp / "run" / "dream" / name, keep / name)
        evals = read_progress(tmp / "run" / "evaluations.jsonl")
        rows = read_progress(tmp / "run" / "progress.jsonl")
        fitted = [r for r in rows if r.get("phase") == "sleep" and "model_one_step_mse" in r]
        last = [r for r in rows if "phase" not in r][-1]
        keep = ("dream_steps", "model_fit_s", "model_eval_s", "dreaming_s", "world_model_refits", "imagined_sampled")
        return {"world": world, "variant": variant, "seed": seed, "metric": metric,
                "curve": [(r["step"], r[metric]) for r in evals], "final": evals[-1][metric],
                "train_s": result.wall_clock_s - load_counters(tmp / "run")["eval_s"],
                "load": [round(load0, 2), round(os.getloadavg()[0], 2)],
                "model": fitted[-1] if fitted else None, **{k: last.get(k) for k in keep}}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_or_load(world: str, variant: str, seed: int, results: Path) -> dict:
    name = f"{world}-{budget(world) // 1000}k-{variant}-seed{seed}"
    path = results / f"{name}.json"
    if path.is_file():
        return json.loads(path.read_text())
    res = measure(world, variant, seed, keep=results / f"{name}-page")
    atomic_write_json(path, res)
    print(f"{world} {variant} seed {seed}: final {res['final']:.3f}, {res['train_s']:.0f} s", flush=True)
    return res


def _ci(values: list[float]) -> str:
    lo, hi = t_ci95(values) if len(values) > 1 else (float("nan"), float("nan"))
    return f"{np.mean(values):.3f} ({lo:.3f} to {hi:.3f})" if len(values) > 1 else f"{values[0]:.3f} (1 seed)"


def reach_share(curves: list[list], bar: float, steps: int) -> float | None:
    """Mean over runs of the first evaluated real step with a score >= ``bar``, / ``steps`` (None: a run never did)."""
    hits = [next((s for s, v in c if v >= bar), None) for c in curves]
    return None if any(h is None for h in hits) else float(np.mean(hits)) / steps


def world_rows(world: str, runs: dict[str, list[dict]]) -> tuple[str, str]:
    """The comparison row and the model-error row of one world."""
    real, dream = runs["real"], runs["dream"]
    fr, fd = [r["final"] for r in real], [r["final"] for r in dream]
    ratio = np.mean(fd) / np.mean(fr) if np.mean(fr) > 0 else float("nan")
    steps = budget(world)
    share = reach_share([r["curve"] for r in dream], float(np.mean(fr)), steps)
    own = float(np.mean([reach_share([r["curve"]], r["final"], steps) for r in real]))   # each real run, its own final
    wall = np.mean([r["train_s"] for r in dream]) / np.mean([r["train_s"] for r in real])
    real_s = {r["seed"]: r["train_s"] for r in real}
    pairs = [d["train_s"] / real_s[d["seed"]] for d in dream if d["seed"] in real_s]   # each seed's, one after the other
    spread = f", per seed {min(pairs):.2f}-{max(pairs):.2f}x" if len(pairs) > 1 else ""
    comp = (f"| {world} ({real[0]['metric']}) | {steps:,} | {len(real)} | {_ci(fr)} | {_ci(fd)} | {ratio:.2f}x | "
            f"{'not reached' if share is None else f'{share:.2f}'} (real only: {own:.2f}) | {np.mean([r['train_s'] for r in real]):.0f} s | "
            f"{np.mean([r['train_s'] for r in dream]):.0f} s ({wall:.2f}x{spread}; model fit "
            f"{np.mean([r['model_fit_s'] for r in dream]):.0f} s, dreaming {np.mean([r['dreaming_s'] for r in dream]):.0f} s) | "
            f"{int(np.mean([r['dream_steps'] for r in dream])):,} |")
    ms = [r["model"] for r in dream if r["model"]]

    def avg(key: str) -> str:
        v = [m[key] for m in ms if m.get(key) is not None]
        return f"{np.mean(v):.4g}" if v else "-"

    err = (f"| {world} | {avg('model_one_step_mse')} / {avg('copy_one_step_mse')} | {avg('model_one_step_moving_mse')} / "
           f"{avg('copy_one_step_moving_mse')} | {avg('model_k_step_mse')} / "
           f"{avg('copy_k_step_mse')} | {avg('reward_mae')} / {avg('mean_reward_mae')} | {avg('termination_accuracy')} | "
           f"{avg('termination_recall')} | {avg('false_terminations')} |")
    return comp, err


def random_replay(world: str, transitions: int, seed: int = 0) -> ReplayBuffer:
    """``transitions`` real transitions of ``world``'s training envs under uniformly random actions."""
    cfg = world_config(world, "real", seed)
    envs = make_vector_env(cfg.env)
    try:
        # room for 4x the transitions: each episode's end takes a slot that holds no transition (its final
        # frame), so with navigation's few-step random episodes a replay of transitions + 64 slots never
        # held ``transitions`` and this loop ran on forever
        settings = ReplaySettings(4 * transitions + 64, envs.num_envs, frame_stack=cfg.replay.frame_stack)
        replay = ReplayBuffer(envs.single_observation_space, settings, verbose=False)
        collector, rng = Collector(envs, replay), np.random.default_rng(seed)
        collector.reset(seed=seed)
        for _ in range(4 * transitions):
            if len(replay) >= transitions:
                break
            collector.step(rng.integers(0, envs.single_action_space.n, envs.num_envs))
        else:
            raise RuntimeError(f"random_replay: {len(replay)} of {transitions} transitions after {4 * transitions} steps")
    finally:
        envs.close()
    return replay


def compare_kinds(world: str, transitions: int, steps: int, k: int = 2) -> list[str]:
    """Both frame models fitted alike on one random-policy replay of ``world``: held-out errors and seconds."""
    torch.set_num_threads(1)
    replay = random_replay(world, transitions)
    train, held = split_slots(replay)
    ch, h, w = replay.frames[next(iter(replay.frames))].shape[2:]
    rows = []
    for kind in ("conv", "diffusion"):
        rng = np.random.default_rng(0)
        model = WorldModel(ModelShape(ch, h, w, k, int(replay.actions.max()) + 1), ModelSettings(kind), seed=0)
        model.reward_spread = max(float(np.std(replay.rewards[np.divmod(train, replay.L)])), 1e-6)
        t0 = time.perf_counter()
        for _ in range(steps):
            model.train_step(model_batch(replay, rng.choice(train, 32), k))
        fit_s = time.perf_counter() - t0
        pick = rng.choice(held, min(256, len(held)), replace=False)
        t0 = time.perf_counter()
        one = one_step_errors(model, replay, pick, k)
        predict_ms = (time.perf_counter() - t0) / len(pick) * 1000
        many = k_step_errors(model, replay, pick, k, 5)
        rows.append(f"| {world} | {kind} | {one['model_one_step_mse']:.5f} (copy {one['copy_one_step_mse']:.5f}) | "
                    f"{many['model_k_step_mse']:.5f} (copy {many['copy_k_step_mse']:.5f}) | {one['reward_mae']:.3f} "
                    f"(mean {one['mean_reward_mae']:.3f}) | {one['termination_accuracy']:.3f} | {fit_s:.1f} s | "
                    f"{predict_ms:.2f} ms |")
        print(rows[-1], flush=True)
    return rows


KIND_TRANSITIONS, KIND_STEPS = 2000, 150


def probe_models(world: str, variants: dict[str, dict], transitions: int = 4000, steps: int = 300,
                 by_step: int = 5, seed: int = 0) -> list[dict]:
    """The dream runs' frame model (``DREAM``'s width, learning rate and batch) fitted ``steps`` Adam steps
    under each of ``variants`` (name -> ModelSettings fields) on one random-policy replay of ``world``:
    the held-out one-step errors, the moving-pixel error after 1..``by_step`` open-loop steps (the
    horizon's measurement), reward and end errors, fit seconds."""
    torch.set_num_threads(1)
    replay = random_replay(world, transitions, seed)
    train, held = split_slots(replay)
    ch, h, w = replay.frames[next(iter(replay.frames))].shape[2:]
    k, n_actions = DREAM["context_frames"], int(replay.actions.max()) + 1
    out = []
    for name, fields in variants.items():
        rng = np.random.default_rng(seed)
        settings = ModelSettings(**{"kind": "conv", "width": DREAM["width"], "learning_rate": 1e-3, **fields})
        model = WorldModel(ModelShape(ch, h, w, k, n_actions), settings, seed=seed)
        model.reward_spread = max(float(np.std(replay.rewards[np.divmod(train, replay.L)])), 1e-6)
        t0 = time.perf_counter()
        for _ in range(steps):
            model.train_step(model_batch(replay, rng.choice(train, DREAM["model_batch_size"]), k))
        fit_s = time.perf_counter() - t0
        pick = rng.choice(held, min(512, len(held)), replace=False)
        row = {"world": world, "variant": name, "fields": fields, "fit_steps": steps, "fit_s": round(fit_s, 1),
               **one_step_errors(model, replay, pick, k), "by_step": error_by_step(model, replay, held, k, by_step)}
        out.append(row)
        print(json.dumps({k2: v for k2, v in row.items() if k2 != "by_step"}), flush=True)
        print("  moving MSE by step (model / copy):", " ".join(
            f"{r['model_moving_mse']:.4f}/{r['copy_moving_mse']:.4f}" for r in row["by_step"]), flush=True)
    return out


def kinds_rows(world: str, results: Path) -> list[str]:
    path = results / f"kinds-{world}.json"
    if path.is_file():
        return json.loads(path.read_text())
    rows = compare_kinds(world, KIND_TRANSITIONS, KIND_STEPS)
    atomic_write_json(path, rows)
    return rows


def kinds_section(worlds, results: Path = RESULTS) -> list[str]:
    rows = [r for w in worlds for r in kinds_rows(w, results)]
    return [f"Frame models compared (the default is picked here): each fitted {KIND_STEPS} Adam steps (batch 32, 2 "
            f"context frames, width 32) on the same {KIND_TRANSITIONS:,} random-policy transitions, errors on its "
            "held-out tenth, one torch thread.", "",
            "| world | kind | one-step MSE | 5-step MSE | reward MAE | termination accuracy | fit | predict per frame |",
            "|---|---|---|---|---|---|---|---|", *rows]


def section(results: list[dict]) -> str:
    by: dict[str, dict[str, list[dict]]] = {}
    for r in results:
        by.setdefault(r["world"], {}).setdefault(r["variant"], []).append(r)
    comps, errs = [], []
    for world, runs in by.items():
        if {"real", "dream"} <= set(runs):
            c, e = world_rows(world, runs)
            comps.append(c)
            errs.append(e)
    return "\n".join([
        f"DQN real-only vs DQN + world-model dreams (`dream:` {json.dumps(DREAM)}, and `outcomes: world` where the "
        f"world declares its reward and end rules: {', '.join(WORLD_RULES)}), each world at its real budget "
        "(real env steps), one torch thread, final = the last periodic greedy evaluation; 95 % t-intervals over seeds; wall clock = "
        "training seconds, periodic evaluations excluded. Goals: dream / real >= 1.2x, real-only's final reached "
        "in <= 0.6 of the real steps, wall clock <= 3x. Share of steps: the first evaluated real step at which the "
        "dream runs score real-only's mean final score, mean over seeds / the budget; in brackets, when the "
        "real-only runs first scored their own final score.", "",
        "| world | real steps | seeds | real only | with dreams | dream / real | share of steps to real's final | "
        "real wall | dream wall | imagined steps |", "|---|---|---|---|---|---|---|---|---|---|", *comps, "",
        "Where the model errs (last refit of each dream run, held-out real transitions, mean over seeds): frame MSE on "
        "[0, 1] pixels, model / copying the newest frame, over the whole frame and over the pixels that changed "
        "(moving); reward MAE, model / predicting the mean. Where the world's rules give the dreams' rewards and "
        "ends (`outcomes: world`) the heads' figures are still measured, but the dreams do not use them.", "",
        "| world | one-step MSE | one-step moving MSE | 5-step MSE | reward MAE | termination accuracy | "
        "recall of real ends | false ends |", "|---|---|---|---|---|---|---|---|", *errs])


GOAL_SEEDS = 3
GOAL_WORLDS = ("navigation", "illumination", "acrobot-pixels")   # the two of three: its own and an external


def plan(worlds, seeds) -> dict[str, tuple[int, ...]]:
    """World -> seeds: ``worlds`` entries are a name (the ``seeds`` given) or ``NAME:0,1`` (its own). Pure."""
    out = {}
    for w in worlds:
        name, _, own = w.partition(":")
        if name not in WORLDS:
            print(f"world-model: unknown world {name!r}; use one of {', '.join(WORLDS)}", file=sys.stderr)
            raise SystemExit(2)
        out[name] = tuple(int(x) for x in own.split(",")) if own else tuple(seeds)
    return out


def coverage(seeds_of: dict[str, tuple[int, ...]], runs: list[dict]) -> list[str]:
    """What the section measured against what the goals ask (3 seeds; navigation, illumination and an
    external env), said plainly, and the machine's load during the runs. Pure."""
    out = []
    for w, seeds in seeds_of.items():
        if len(seeds) < GOAL_SEEDS:
            out.append(f"**{w}: {len(seeds)} seed{'s' if len(seeds) > 1 else ''} ({', '.join(map(str, seeds))}), "
                       f"not the goals' {GOAL_SEEDS}**" + (" (one seed has no interval)." if len(seeds) == 1 else
                                                           f" (t-intervals with {len(seeds) - 1} degree"
                                                           f"{'s' if len(seeds) > 2 else ''} of freedom)."))
    if any(len(s) < GOAL_SEEDS for s in seeds_of.values()):
        out.append("That is what fit the time on a shared 2-core machine.")
    missing = [w for w in GOAL_WORLDS if w not in seeds_of]
    if missing:
        out.append(f"**Not measured: {', '.join(missing)}.**")
    loads = [x for r in runs for x in r.get("load", [])]
    if loads:
        out.append(f"1-minute load average of the 2-core machine at the start and end of the runs: "
                   f"{min(loads):.1f} to {max(loads):.1f} (other training ran beside them: the wall clocks are "
                   "read as ratios, and those move with the load too).")
    return [" ".join(out), ""] if out else []


def main(worlds=("navigation", "cartpole-pixels"), seeds=(0, 1, 2), results: Path = RESULTS) -> str:
    seeds_of = plan(worlds, seeds)
    runs = [run_or_load(w, v, s, results) for w, ss in seeds_of.items() for s in ss for v in ("real", "dream")]
    command = ("`.venv/bin/python benchmarks/run_all.py --only world-model --world-model-worlds "
               f"{' '.join(worlds)} --world-model-seeds {' '.join(map(str, seeds))}`")
    return "\n".join([*kinds_section(list(seeds_of)[:1], results), "", *coverage(seeds_of, runs),
                      f"Command: {command}; each run's figures are kept in `runs/bench-world-model/`, a dream "
                      "run's page (`dream/report.md`, real frames beside dreamed continuations) in its `-page` "
                      "folder.", "", section(runs)])


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--worlds", nargs="+", default=["navigation", "cartpole-pixels"], help="NAME or NAME:0,1")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--kinds", action="store_true", help="only the conv / diffusion comparison")
    ap.add_argument("--only-run", metavar="WORLD:VARIANT:SEED", help="measure this one run (if missing) and stop")
    ap.add_argument("--probe", metavar="JSON", help="fit the frame model under these variants (name -> settings) "
                    "on a random-policy replay of each world and print its errors (docs/experiments/learners.md)")
    ap.add_argument("--probe-steps", type=int, default=300)
    args = ap.parse_args()
    if args.probe:
        rows = [r for w in plan(args.worlds, args.seeds) for r in probe_models(w, json.loads(args.probe),
                                                                               steps=args.probe_steps)]
        atomic_write_json(args.results / f"probe-{int(time.time())}.json", rows)
    elif args.kinds:
        print("\n".join(kinds_section(list(plan(args.worlds, args.seeds)), args.results)))
    elif args.only_run:
        w, v, s = args.only_run.split(":")
        run_or_load(w, v, int(s), args.results)
    else:
        print(main(tuple(args.worlds), tuple(args.seeds), args.results))
