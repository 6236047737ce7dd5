"""The attack grid: a trained run's clean baseline and each attack on the same episode seeds.

``run_attack_grid`` loads the run's policy (``best`` checkpoint when the run has one, else
``latest``), builds ``episodes`` evaluation envs from the run's saved config, and plays them in
lockstep (one batched forward pass per step for all live episodes; adversarial attacks perturb the
whole batch in one gradient pass per PGD step). Episode i is seeded ``seed + i`` under every attack,
and the attack's own randomness is seeded from that seed too, so a grid is reproducible. Task
metrics and the failure rule come from the metrics the world declares (``robustness.metrics``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.envs import make_env
from pixelpilot.evaluation.policy import Policy, load_policy
from pixelpilot.robustness.adversarial import make_attacker
from pixelpilot.robustness.metrics import (
    damage_key,
    defended_summary,
    detector_metrics,
    failure_rule,
    primary_task_metric,
    sensor_table,
    summarize,
)
from pixelpilot.robustness.play import EpisodeLog, Recording, play
from pixelpilot.robustness.report import write_report
from pixelpilot.robustness.spec import DEFAULT_GRID, AttackSpec, parse_attack, parse_attacks, sensor_grid
from pixelpilot.robustness.tamper_detector import GuardedPolicy, ReplayFreezeDetector, parse_defense
from pixelpilot.robustness.video import VIDEO_ATTACKS, attack_videos
from pixelpilot.robustness.wrappers import attacked_keys, make_attacked_env
from pixelpilot.runs.folder import find_run
from pixelpilot.runs import auto_threads

DEFAULT_EPISODES = 10
CALIBRATION_SEED_OFFSET = 100_000  # detector calibration episodes: seeds far from the evaluation seeds
CALIBRATION_EPISODES = 20  # at least; thresholds from a handful of episodes underestimate clean runs


def _has_best(run_dir: Path) -> bool:
    return (run_dir / "checkpoints" / "best" / "best.json").is_file()


def _fit_replay(text: str, length: int) -> str:
    """The default grid's replay records 50 readings; where the median clean episode is shorter,
    it records half of one (episodes that end sooner are not attacked: see attacked_fraction)."""
    spec = parse_attack(text)
    if spec.kind != "replay" or spec["record"] < length:
        return text
    rec = max(1, length // 2)
    parts = [f"record={rec}"] + ([f"sensor={spec.sensor}"] if spec.sensor else [])
    return "replay:" + ",".join(parts)


@dataclass
class _Grid:
    """One grid's envs, policy and attackers; ``play`` runs one attack (or the clean baseline)."""

    policy: Policy
    envs: list[gym.Env]
    seeds: list[int]
    epsilon: float
    defense: dict | None
    attackers: dict[str, Any] = field(default_factory=dict)

    @property
    def space(self) -> gym.Space:
        return self.envs[0].observation_space

    @property
    def n_actions(self) -> int:
        return int(self.envs[0].action_space.n)

    def prepare(self, spec: AttackSpec) -> None:
        """Check an attack against this env and build its attacker (before anything is played)."""
        if spec.channel == "observation":
            attacked_keys(self.space, spec)
        else:
            make_attacked_env(self.envs[0], spec)  # checks the action space and action=K
        if spec.adversarial and spec.text not in self.attackers:
            self.attackers[spec.text] = make_attacker(spec, self.policy, self.space, seed=self.seeds[0])

    def play(self, spec: AttackSpec | None, detector=None, fallback: bool = False, keep_frames: int = 0) -> EpisodeLog:
        envs = self.envs if spec is None else [
            make_attacked_env(e, spec, attacker=self.attackers.get(spec.text), defer=True) for e in self.envs]
        guard = (GuardedPolicy(self.policy, detector, len(self.envs), self.defense["fallback"])
                 if detector is not None else None)
        return play(envs, self.policy, self.seeds, self.epsilon,
                    attacker=self.attackers.get(spec.text) if spec is not None else None,
                    guard=guard, fallback=fallback, record=Recording(frames=keep_frames))


def _check_fallback(defense: str | None, opts: dict | None, n_actions: int) -> None:
    fb = opts["fallback"] if opts else "hold"
    if fb != "hold" and not 0 <= fb < n_actions:
        raise PixelpilotError(f"--defense {defense}: fallback={fb} is not one of the agent's {n_actions} "
                              f"actions; pick 0..{n_actions - 1} or hold")


def _prepare_all(grid: _Grid, parsed: list[AttackSpec], default_grid: bool) -> dict[str, str]:
    """Validate every attack; the default grid skips the ones this env cannot take (and says why)."""
    skipped: dict[str, str] = {}
    for spec in list(parsed):
        try:
            grid.prepare(spec)
        except PixelpilotError as exc:
            if not default_grid:
                raise
            skipped[spec.text] = str(exc)
            parsed.remove(spec)
    return skipped


def _with_sensor_grid(grid: _Grid, parsed: list[AttackSpec], sensors: list[str], median_len: int,
                      default_grid: bool) -> list[AttackSpec]:
    if default_grid:
        parsed = [parse_attack(_fit_replay(s.text, median_len)) for s in parsed]
    have = {s.text for s in parsed}
    for text in sensor_grid(sensors) if sensors else []:
        text = _fit_replay(text, median_len)
        if text not in have:
            spec = parse_attack(text)
            grid.prepare(spec)
            parsed.append(spec)
            have.add(text)
    return parsed


def _calibrate(grid: _Grid, cfg, seed: int, clean: dict, rule) -> tuple[ReplayFreezeDetector, float, list[int]]:
    """Fit the replay/freeze detector on separate clean episodes; the watched clean run's time base."""
    opts = grid.defense
    calib_seeds = [CALIBRATION_SEED_OFFSET + seed + i for i in range(max(len(grid.envs), CALIBRATION_EPISODES))]
    extra = [make_env(cfg.env, evaluation=True) for _ in range(len(calib_seeds) - len(grid.envs))]
    try:
        calib = play(grid.envs + extra, grid.policy, calib_seeds, grid.epsilon, record=Recording(readings=True))
    finally:
        for e in extra:
            e.close()
    detector = ReplayFreezeDetector(window=opts["window"], tile=opts["tile"], min_run=opts["min_run"]).fit(
        calib.readings, [list(a) for a in calib.actions])
    watched = grid.play(None, detector)
    clean["detector"] = detector_metrics(watched)
    names = [d.name for d in watched.episodes.declared]
    clean["defended"] = defended_summary(summarize(grid.play(None, detector, True), grid.n_actions, rule, clean),
                                         names)
    # attacks then run with the detector watching: time them against a watched clean run
    return detector, watched.seconds / max(watched.episodes.steps, 1), calib_seeds


def _play_attacks(grid: _Grid, parsed, rule, clean, detector, time_base) -> tuple[dict, dict]:
    attacks: dict[str, dict] = {}
    logs: dict[str, EpisodeLog] = {}
    for spec in parsed:
        log = grid.play(spec, detector)
        m = summarize(log, grid.n_actions, rule, clean, time_base)
        m.update(kind=spec.kind, sensor=spec.sensor, channel=spec.channel)
        if detector is not None:
            m["detector"] = detector_metrics(log)
            if spec.channel == "observation":
                m["defended"] = defended_summary(
                    summarize(grid.play(spec, detector, True), grid.n_actions, rule, clean),
                    [d.name for d in log.episodes.declared])
        attacks[spec.text], logs[spec.text] = m, log
    return attacks, logs


@dataclass(frozen=True)
class AttackGrid:
    """What an attack grid plays: the attacks (``specs``; None: DEFAULT_GRID), ``episodes`` per attack
    (None: DEFAULT_EPISODES) from seed ``seed`` on (None: the run's eval.seed), the ``checkpoint`` (None:
    best if the run has one), an optional ``defense`` ("detector[:fallback=...]": the replay/freeze
    detector, calibrated on separate clean episodes, monitors every attack, and every attack plays again
    with its fallback action), the per-sensor DoS/replay grid (``per_sensor``), the torch ``device``,
    ``eval_kwargs`` over the run's evaluation env kwargs (the driving task attacks its agent without the
    car's AEB: ``{"aeb": False}``) and ``video`` > 0 (with an ``out``): OUT/videos, clean beside attacked
    on the first ``video`` seeds, for each attack asked for, or the default grid's VIDEO_ATTACKS most
    damaging ones (:mod:`pixelpilot.robustness.video`)."""

    specs: list[str] | None = None
    episodes: int | None = None
    seed: int | None = None
    checkpoint: str | None = None
    defense: str | None = None
    per_sensor: bool = True
    device: str = "cpu"
    eval_kwargs: dict | None = None
    video: int = 0


def run_attack_grid(run_dir: str | Path, settings: AttackGrid = AttackGrid(), out: str | Path | None = None) -> dict:
    """Clean baseline + each attack of ``settings`` on the same episode seeds.

    Returns the metrics dict; with ``out`` writes OUT/metrics.json, OUT/report.md and the figures
    (nothing is written if anything fails before).
    """
    run_dir = find_run(run_dir)
    specs, episodes, seed, defense = settings.specs, settings.episodes, settings.seed, settings.defense
    checkpoint, eval_kwargs, video = settings.checkpoint, settings.eval_kwargs, settings.video
    default_grid = not specs
    parsed = parse_attacks(specs)
    requested = list(parsed)
    opts = parse_defense(defense) if defense else None
    if episodes is not None and episodes < 1:
        raise PixelpilotError(f"--episodes {episodes}: need at least 1 episode")
    checkpoint = checkpoint or ("best" if _has_best(run_dir) else "latest")
    policy = load_policy(run_dir, settings.device, checkpoint)
    cfg = policy.config
    if eval_kwargs:
        env = cfg.env.model_copy(update={"eval_kwargs": {**cfg.env.eval_kwargs, **eval_kwargs}})
        cfg = cfg.model_copy(update={"env": env})
    torch.set_num_threads(cfg.train.torch_threads or auto_threads())  # as the run was trained
    episodes = episodes or DEFAULT_EPISODES
    seed = cfg.eval.seed if seed is None else seed
    grid = _Grid(policy, [make_env(cfg.env, evaluation=True) for _ in range(episodes)],
                 [seed + i for i in range(episodes)], cfg.agent.eval_epsilon, opts)
    try:
        _check_fallback(defense, opts, grid.n_actions)
        space = grid.space
        sensors = list(space.spaces) if isinstance(space, gym.spaces.Dict) else []
        skipped = _prepare_all(grid, parsed, default_grid)
        grid.play(None)  # warm-up (caches, allocator, lazy imports): the timed clean run is not the first one
        clean_log = grid.play(None, keep_frames=32)
        rule = failure_rule(clean_log)
        clean = summarize(clean_log, grid.n_actions, rule)
        median_len = int(np.median(clean_log.episodes.lengths))
        parsed = _with_sensor_grid(grid, parsed, sensors if settings.per_sensor else [], median_len, default_grid)
        detector = time_base = calib_seeds = None
        if opts is not None:
            detector, time_base, calib_seeds = _calibrate(grid, cfg, seed, clean, rule)
        attacks, logs = _play_attacks(grid, parsed, rule, clean, detector, time_base)
    finally:
        for e in grid.envs:
            e.close()
    task = primary_task_metric(clean_log.episodes.declared)
    metrics: dict[str, Any] = {
        "run": str(run_dir), "checkpoint": checkpoint, "checkpoint_step": policy.step, "env_id": cfg.env.id,
        "episodes": episodes, "seed": seed, "seeds": grid.seeds, "epsilon": grid.epsilon,
        "failure_rule": rule.describe(), "task_metric": task.name if task else None, "n_actions": grid.n_actions,
        "clean": clean, "attacks": attacks, "skipped": skipped,
        "ranking": sorted(attacks, key=lambda k: damage_key(attacks[k], task)),
        "sensors": sensor_table(attacks, clean, sensors, task.name if task else None) if sensors else None,
    }
    if detector is not None:
        metrics["detector"] = {**detector.summary(), "fallback": opts["fallback"], "calibration_seeds": calib_seeds}
    if out is not None:
        by_text = {s.text: s for s in parsed}
        shown = [by_text[t] for t in metrics["ranking"][:VIDEO_ATTACKS]] if default_grid else requested
        make = (lambda folder: attack_videos(policy, cfg.env, shown, grid.attackers, grid.seeds[:video], grid.epsilon,
                                             folder)) if video else None
        write_report(Path(out), metrics, clean_log, logs, policy, space, videos=make)
    return metrics


__all__ = ["DEFAULT_EPISODES", "DEFAULT_GRID", "AttackGrid", "run_attack_grid"]
