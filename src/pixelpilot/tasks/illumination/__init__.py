"""``pixelpilot run illumination``: paper 000 end to end.

Render the studio dataset (or reuse the cache, or load the user's captures), calibrate the quality
shift c on the training vehicles' training images, train the DQN with the core learner, evaluate it
and the baselines with the paper's section IV protocol, and write ``metrics.json`` and the report.

The ``task:`` section of the config is validated by :class:`IlluminationTaskConfig`.
"""

from __future__ import annotations

import importlib.resources
import time
from pathlib import Path
from typing import Literal

import pixelpilot.core.gl  # noqa: E402,F401  (before mujoco: picks the offscreen GL backend)

import numpy as np  # noqa: E402
from pydantic import BaseModel, ConfigDict, Field, model_validator  # noqa: E402

from pixelpilot.config import RunConfig, config_from_dict, load_config, validate_section  # noqa: E402
from pixelpilot.worlds.illumination.baselines import (feedback_policy, no_action_policy, oracle_policy,  # noqa: E402
                                                    random_policy, tune_feedback)
from pixelpilot.worlds.illumination.env import (IlluminationEnv, calibrate_c_per_vehicle, default_cache_dir,  # noqa: E402
                                                 resolve_data)
from pixelpilot.tasks.illumination.protocol import Trace, run_protocol, trace_metrics  # noqa: E402
from pixelpilot.worlds.illumination.quality import QualityConfig, image_stats  # noqa: E402
from pixelpilot.worlds.illumination.studio import PAPER_LEVELS, StudioConfig, render_dataset  # noqa: E402
from pixelpilot.core.errors import PixelpilotError  # noqa: E402
from pixelpilot.core.io import atomic_write_json  # noqa: E402
from pixelpilot.evaluation.evaluate import load_policy  # noqa: E402
from pixelpilot.tasks.common import resumable, say_fn, task_run_dir, task_videos, train_config  # noqa: E402
from pixelpilot.tasks.illumination.report import write_report  # noqa: E402
from pixelpilot.tasks.registry import TaskOptions  # noqa: E402
from pixelpilot.runs import load_counters  # noqa: E402

ENV_ID = "pixelpilot/Illumination-v0"


class IlluminationTaskConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    # Paper 000 section IV: three vehicles for training (their images split 2:1 into train/test);
    # the unseen vehicles test generalisation (not in the paper).
    train_vehicles: list[str] = Field(default_factory=lambda: ["white_sedan", "red_hatchback", "black_suv"])
    unseen_vehicles: list[str] = Field(default_factory=lambda: ["silver_sedan", "blue_suv", "yellow_compact"])
    # Captured datasets: manifest.csv files from a real rig; when set, nothing is rendered.
    manifests: list[str] | None = None
    # rendered datasets, one folder per vehicle and scene hash; None: $PIXELPILOT_CACHE/illumination,
    # else ~/.cache/pixelpilot/illumination (where gymnasium.make of the env without data renders too)
    cache_dir: str | None = None
    resolution: int = Field(32, ge=8, le=512)     # square observation side (paper: 224)
    # Studio (rendered datasets only); see pixelpilot.worlds.illumination.studio.StudioConfig
    levels: list[int] = Field(default_factory=lambda: list(PAPER_LEVELS))  # paper: 20 DALI levels per lamp
    captures: int = Field(3, ge=2)                # paper: 3 captures per setting
    dimming_curve: str = "linear"
    lamp_power: float = Field(2.0, gt=0.0)
    ambient: float = Field(0.12, ge=0.0)
    flicker: float = Field(0.05, ge=0.0)
    noise_std: float = Field(2.0, ge=0.0)
    render_seed: int = 0
    quality: QualityConfig = Field(default_factory=QualityConfig)
    test_fraction: float = Field(1 / 3, gt=0.0, lt=1.0)   # paper: 2:1 train/test split
    split_seed: int = 0
    step_size: int = Field(25, ge=1)              # settings moved per increase/decrease action
    abrupt_band: float = Field(0.05, gt=0.0, le=0.5)     # "very high / very low": top/bottom 5 % of settings
    train_abrupt_interval: int = Field(100, ge=0)        # abrupt changes while training (0: none)
    action_cost: float = Field(0.0, ge=0.0, lt=1.0)      # training reward penalty per move (paper: none)
    # Training rewards q >= margin, the margin chosen so that this share of the training images is
    # rewarded (a stricter zone than quality.zone_fraction); None: reward q >= 0 as the paper.
    train_zone_fraction: float | None = Field(None, gt=0.0, lt=1.0)
    eval_iterations: int = Field(2000, ge=10)            # paper section IV: 2000 iterations
    eval_abrupt_interval: int = Field(250, ge=1)         # abrupt change "at regular intervals"
    eval_seed: int = 12345
    # which weights the protocol evaluates: best, the checkpoint of the best periodic evaluation (eval.interval,
    # eval.best_metric), played on the training vehicles' *training* images in the protocol's shape
    # (eval_iterations steps, an abrupt change every eval_abrupt_interval), so the test images stay unseen
    # until the protocol; latest, the last checkpoint (the paper trains and uses the last network)
    checkpoint: Literal["best", "latest"] = "best"
    feedback_tune_iterations: int = Field(2000, ge=10)   # per candidate and sequence, on training images

    @model_validator(mode="after")
    def _check(self) -> "IlluminationTaskConfig":
        if not self.train_vehicles:
            raise ValueError("train_vehicles must list at least one vehicle")
        for key in ("train_vehicles", "unseen_vehicles"):
            names = getattr(self, key)
            if len(set(names)) != len(names):  # twice in one list: its images counted twice, its score weighted
                twice = sorted({n for n in names if names.count(n) > 1})
                raise ValueError(f"{key} lists {', '.join(twice)} twice; list each vehicle once")
        if set(self.train_vehicles) & set(self.unseen_vehicles):
            raise ValueError("a vehicle cannot be both a training and an unseen vehicle")
        if self.eval_abrupt_interval >= self.eval_iterations:
            raise ValueError("eval_abrupt_interval must be smaller than eval_iterations")
        if any(not 0 <= lv <= 254 for lv in self.levels) or len(set(self.levels)) != len(self.levels):
            raise ValueError("levels must be distinct DALI levels in 0-254")
        return self


def default_config_path() -> Path:
    return Path(str(importlib.resources.files("pixelpilot") / "configs" / "illumination.yaml"))


def load_task_config(options: TaskOptions) -> tuple[RunConfig, IlluminationTaskConfig]:
    path = options.config or default_config_path()
    overrides = list(options.overrides)
    if options.seed is not None:
        overrides.append(f"train.seed={options.seed}")
    if options.device is not None:
        overrides.append(f"train.device={options.device}")
    cfg = load_config(path, overrides)
    task = validate_section(IlluminationTaskConfig, cfg.task, prefix="task", source=str(path))
    if cfg.env.id != ENV_ID:
        raise PixelpilotError(f"{path}: env.id must be {ENV_ID} for the illumination task; fix env.id")
    return cfg, task


def prepare_data(task: IlluminationTaskConfig, quiet: bool) -> tuple[list[str], float | None]:
    """Manifests of all vehicles (rendered or captured) and the render time (None if all cached)."""
    if task.manifests:
        return [str(Path(m).expanduser()) for m in task.manifests], None
    studio = StudioConfig(width=task.resolution, height=task.resolution, levels=tuple(task.levels),
                          captures=task.captures, dimming_curve=task.dimming_curve,  # type: ignore[arg-type]
                          lamp_power=task.lamp_power, ambient=task.ambient, flicker=task.flicker,
                          noise_std=task.noise_std, seed=task.render_seed)
    cache = Path(task.cache_dir).expanduser() if task.cache_dir else default_cache_dir()
    manifests, seconds = render_dataset([*task.train_vehicles, *task.unseen_vehicles], studio, cache, quiet=quiet)
    return [str(m) for m in manifests], seconds


def _env_kwargs(task: IlluminationTaskConfig, manifests: list[str], quality: QualityConfig, **over) -> dict:
    kw = {"manifests": manifests, "vehicles": list(task.train_vehicles), "split": "train",
          "split_seed": task.split_seed, "test_fraction": task.test_fraction, "resolution": task.resolution,
          "quality": quality.model_dump(), "step_size": task.step_size, "abrupt_band": task.abrupt_band,
          "abrupt_interval": task.train_abrupt_interval, "action_cost": task.action_cost}
    kw.update(over)
    return kw


def protocol_envs(task: IlluminationTaskConfig, manifests: list[str], quality: QualityConfig,
                  vehicles: list[str], split: str, iterations: int) -> list[IlluminationEnv]:
    return [IlluminationEnv(**_env_kwargs(task, manifests, quality, vehicles=[v], split=split,
                                          episode_length=iterations,
                                          abrupt_interval=task.eval_abrupt_interval,
                                          terminate_on_invalid=False))
            for v in vehicles]


def _group_metrics(traces: list[Trace]) -> tuple[dict, dict]:
    return trace_metrics(traces).as_dict(), {tr.vehicle: trace_metrics([tr]).as_dict() for tr in traces}


def validation_kwargs(task: IlluminationTaskConfig) -> dict:
    """The periodic evaluation's env: the training images (the test images are the protocol's), played as
    the protocol plays (its length and abrupt changes), so ``best`` is picked on what the goals measure."""
    return {"split": "train", "episode_length": task.eval_iterations,
            "abrupt_interval": task.eval_abrupt_interval, "terminate_on_invalid": False}


def prepare_run(cfg: RunConfig, task: IlluminationTaskConfig, say=print, quiet: bool = False):
    """Data (rendered, cached or captured), the quality shift c, and the training RunConfig."""
    # 1. data: rendered (cached by scene hash) or captured
    manifests, render_s = prepare_data(task, quiet)
    say(f"dataset: {len(manifests)} manifests" + (f", rendered in {render_s:.1f} s" if render_s else " (cached)"))

    # 2. quality shift c, calibrated on the training vehicles' training images only
    quality = task.quality
    if quality.c is None:
        calib = resolve_data(manifests, task.train_vehicles, "train", task.split_seed, task.test_fraction,
                             task.resolution, quality, None)
        quality = quality.model_copy(update={"c": calib.c})
    train_data = resolve_data(manifests, task.train_vehicles, "train", task.split_seed, task.test_fraction,
                              task.resolution, quality, None)
    say(f"quality shift c = {quality.c:.4f}; training images in the zone: {train_data.in_zone.mean():.3f}")
    if task.train_zone_fraction is not None:
        t = train_data.terms
        lvl = np.broadcast_to(train_data.level[:, :, None], t["q"].shape)
        strict = quality.model_copy(update={"zone_fraction": task.train_zone_fraction})
        margin = max(float(quality.c - calibrate_c_per_vehicle(t["entropy"], t["luminance"], lvl, strict)), 0.0)
        say(f"training reward: q >= {margin:.4f} (a {task.train_zone_fraction:.0%} zone on the training images)")
    else:
        margin = 0.0

    # 3. the core learner's config: env kwargs carry the data and c
    data = cfg.model_dump(mode="json")
    data["env"]["kwargs"] = {**data["env"]["kwargs"], **_env_kwargs(task, manifests, quality, reward_margin=margin)}
    data["env"]["eval_kwargs"] = {**data["env"]["eval_kwargs"], **validation_kwargs(task)}
    return config_from_dict(data, source="illumination task"), manifests, quality, train_data


def _evaluate_all(task, manifests, quality, train_data, policy, say) -> tuple[dict, dict, dict]:
    """The DQN and the baselines on the same sequences (paper section IV): metrics and traces."""
    T = task.eval_iterations
    groups = {"test": (task.train_vehicles, "test"), "unseen": (task.unseen_vehicles, "all")}
    envs = {g: protocol_envs(task, manifests, quality, vs, split, T) for g, (vs, split) in groups.items() if vs}
    # feedback controller tuned on the training vehicles' training images; each candidate is scored on
    # two sequences other than the evaluation's, so the choice does not hinge on where one sequence's
    # abrupt jumps land
    tune_envs = protocol_envs(task, manifests, quality, task.train_vehicles, "train", task.feedback_tune_iterations)
    _, _, mean_l = image_stats(train_data.images, quality.threshold)
    setpoint, deadband, tune_frac = tune_feedback(
        lambda p: float(np.mean([trace_metrics(run_protocol(tune_envs, p, seed=task.eval_seed + k)).in_zone_fraction
                                 for k in (1, 2)])),
        mean_l[train_data.in_zone])
    say(f"feedback controller: setpoint L* {setpoint}, deadband {deadband} (in zone {tune_frac:.3f} on training images)")
    policies = {"dqn": lambda: (lambda obs, info: policy.act(obs)), "random": lambda: random_policy(task.eval_seed),
                "no_action": lambda: no_action_policy(), "feedback": lambda: feedback_policy(setpoint, deadband),
                "oracle": lambda: oracle_policy([e.data for es in envs.values() for e in es], task.step_size)}
    traces: dict[str, dict[str, list[Trace]]] = {}
    metrics: dict = {"baselines": {}}
    # All groups' envs step in one lockstep run (one network forward per step for all vehicles).
    all_envs = [e for es in envs.values() for e in es]
    bounds, start = {}, 0
    for g, es in envs.items():
        bounds[g] = (start, start + len(es))
        start += len(es)
    for name, make in policies.items():
        all_traces = run_protocol(all_envs, make(), seed=task.eval_seed)
        traces[name] = {}
        entry: dict = {"per_vehicle": {}}
        for g, (a, b) in bounds.items():
            traces[name][g] = all_traces[a:b]
            entry[g], per = _group_metrics(all_traces[a:b])
            entry["per_vehicle"].update(per)
        if name == "dqn":
            metrics.update(entry["test"])
            metrics["test"] = entry["test"]
            if "unseen" in entry:
                metrics["unseen"] = entry["unseen"]
            metrics["per_vehicle"] = entry["per_vehicle"]
        else:
            metrics["baselines"][name] = entry
    feedback = {"setpoint": setpoint, "deadband": deadband, "tune_in_zone_fraction": tune_frac}
    return metrics, traces, feedback


def _goals(test: dict, unseen: dict, train_s: float) -> dict:
    return {
        "in_zone_fraction_test": {"value": test["in_zone_fraction"], "target": ">= 0.95",
                                  "met": test["in_zone_fraction"] >= 0.95},
        "in_zone_fraction_unseen": {"value": unseen.get("in_zone_fraction"), "target": ">= 0.90",
                                    "met": bool(unseen) and unseen["in_zone_fraction"] >= 0.90},
        "recovery_ratio_test": {"value": test["recovery_ratio"], "target": "<= 1.2",
                                "met": test["recovery_ratio"] is not None and test["recovery_ratio"] <= 1.2},
        "training_wall_clock_s": {"value": train_s, "target": "<= 600", "met": train_s <= 600},
    }


def _checkpoint_note(best: bool, step: int) -> str:
    if best:
        return (f"evaluated: the best periodic checkpoint (step {step:,}), picked on the training vehicles' training "
                "images played as the protocol plays them (the test images are first seen here)")
    return f"evaluated: the last checkpoint (step {step:,})"


def _notes(task, quality, feedback: dict, unseen: dict) -> list[str]:
    q = quality
    return [f"feedback controller tuned on training images: setpoint mean L* = {feedback['setpoint']}, "
            f"deadband = {feedback['deadband']}",
            f"recovery ratio on unseen vehicles: {unseen.get('recovery_ratio')}",
            f"quality metric: q = {q.w1} E/{q.entropy_scale:g} + {q.w2} w(level) L + c; w = N({q.mu}, {q.sigma}) "
            f"scaled to {'peak 1' if q.weight_norm == 'peak' else 'the raw pdf'}; level = {q.combined_level} of the "
            f"two lamps; L = share of pixels with L* >= {q.threshold:g} (0-255); c calibrated so that each training "
            f"vehicle has >= {q.zone_fraction:.0%} of its training images in the zone",
            f"abrupt changes jump to the top or bottom {task.abrupt_band:.0%} of the sorted settings; "
            f"training reward action cost {task.action_cost}",
            "recovery_steps_optimal_mean: fewest moves to a setting with an in-zone capture (a lower bound); "
            "reversals: an increase right after a decrease or vice versa, chosen on an in-zone image"]


def training_config(options: TaskOptions) -> RunConfig:
    """What ``pixelpilot run illumination`` trains: its data rendered (or cached) and c calibrated into
    the env kwargs. A sweep's trials train this config; the task's protocol evaluation is not run."""
    cfg, task = load_task_config(options)
    return prepare_run(cfg, task, say_fn(options.quiet), options.quiet)[0]


def run(options: TaskOptions) -> dict:
    out = Path(options.out)
    cfg, task = load_task_config(options)
    out.mkdir(parents=True, exist_ok=True)
    say = say_fn(options.quiet)
    run_cfg, manifests, quality, train_data = prepare_run(cfg, task, say, options.quiet)
    run_dir = task_run_dir(out)
    # a re-run continues (or just re-evaluates) the run
    result = train_config(run_cfg, run_dir, resume=resumable(run_dir), quiet=options.quiet)
    train_s = float(load_counters(run_dir).get("wall_clock_s", result.wall_clock_s))
    say(f"trained {result.env_steps} env steps in {train_s:.1f} s")
    t_eval = time.perf_counter()
    best = task.checkpoint == "best" and (run_dir / "checkpoints" / "best").is_dir()
    policy = load_policy(run_dir, checkpoint="best" if best else "latest")
    say(f"evaluating the {'best' if best else 'latest'} checkpoint (step {policy.step:,})")
    metrics, traces, feedback = _evaluate_all(task, manifests, quality, train_data, policy, say)
    test, unseen = metrics["test"], metrics.get("unseen", {})
    metrics.update({
        "goals": _goals(test, unseen, train_s),
        "train_vehicles": list(task.train_vehicles), "unseen_vehicles": list(task.unseen_vehicles),
        "iterations": task.eval_iterations, "abrupt_interval": task.eval_abrupt_interval, "step_size": task.step_size,
        "quality": {"c": quality.c, "w1": quality.w1, "w2": quality.w2, "zone_fraction": quality.zone_fraction,
                    "train_images_in_zone": float(train_data.in_zone.mean())},
        "feedback": feedback,
        "training": {"wall_clock_s": train_s, "env_steps": int(result.env_steps)},
        "checkpoint": "best" if best else "latest", "checkpoint_step": int(policy.step),
        "dataset": {"manifests": manifests, "resolution": task.resolution,
                    "settings": int(train_data.shape[1]), "captures": task.captures},
        "eval_s": time.perf_counter() - t_eval,
    })
    metrics["videos"], video_lines = task_videos(policy, run_cfg, out)
    atomic_write_json(out / "metrics.json", metrics)
    write_report(out, metrics, train_data, traces["dqn"]["test"], traces["dqn"].get("unseen", []),
                 run_dir / "progress.jsonl", [_checkpoint_note(best, policy.step), *_notes(task, quality, feedback, unseen)],
                 videos=video_lines)
    say(f"in zone: test {test['in_zone_fraction']:.3f}, unseen {unseen.get('in_zone_fraction')}; "
        f"recovery ratio {test['recovery_ratio']}; report: {out / 'report.md'}")
    return metrics
