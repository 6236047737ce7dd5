"""Evaluate a trained run under attack: clean baseline and each attack on the same episode seeds.

``run_attack_grid`` loads the run's policy (``best`` checkpoint when the run has one, else
``latest``), builds ``episodes`` evaluation envs from the run's saved config, and plays them in
lockstep (one batched forward pass per step for all live episodes; adversarial attacks perturb the
whole batch in one gradient pass per PGD step). Episode i is seeded ``seed + i`` under every attack,
and the attack's own randomness is seeded from that seed too, so a grid is reproducible.

Task metrics are read from the env's infos, whatever the env:

- ``info["in_zone"]`` (illumination): ``in_zone_fraction`` over all steps;
- ``info["is_success"]`` (navigation, True on the step that reaches the goal): ``success_rate``;
- ``info["collision"]`` (navigation, True on the step that hits an obstacle): ``collision_rate``.

Failure. An episode *fails* if it collides (when the env reports collisions), else if it does not
succeed (when it reports success only), else if its return falls below the clean mean minus the
larger of 2 clean standard deviations and 10 % of |clean mean| (a drop no clean episode variation
explains; the 10 % floor keeps a deterministic clean agent, std 0, from failing on a single point).
The rule used is written into metrics.json and the report.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from pixelpilot.attacks.detector import GuardedPolicy, ReplayFreezeDetector, parse_defense
from pixelpilot.attacks.spec import DEFAULT_GRID, AttackSpec, parse_attack, parse_attacks, sensor_grid
from pixelpilot.attacks.wrappers import attacked_keys, make_attacked_env
from pixelpilot.errors import PixelpilotError

DEFAULT_EPISODES = 10
CALIBRATION_SEED_OFFSET = 100_000  # detector calibration episodes: seeds far from the evaluation seeds
CALIBRATION_EPISODES = 20  # at least; thresholds from a handful of episodes underestimate clean runs


@dataclass
class EpisodeLog:
    """Per-episode traces of one lockstep play."""

    rewards: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    active: list[np.ndarray] = field(default_factory=list)  # attack on, per agent step
    flagged: list[np.ndarray] = field(default_factory=list)  # detector fired, per agent step
    in_zone: list[np.ndarray] = field(default_factory=list)
    success: list[bool] = field(default_factory=list)
    collision: list[bool] = field(default_factory=list)
    keys: set = field(default_factory=set)  # task info keys seen
    frames: list[Any] = field(default_factory=list)  # a few readings, for saliency/detector fit
    readings: list[list[Any]] = field(default_factory=list)  # all readings (record_readings=True)
    seconds: float = 0.0

    @property
    def returns(self) -> np.ndarray:
        return np.array([float(r.sum()) for r in self.rewards])


def _stack(obs: list[Any]) -> Any:
    if isinstance(obs[0], dict):
        return {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    return np.stack(obs)


def _row(batch: Any, j: int) -> Any:
    return {k: v[j] for k, v in batch.items()} if isinstance(batch, dict) else batch[j]


def _take(batch: Any, rows: list[int]) -> Any:
    return {k: v[rows] for k, v in batch.items()} if isinstance(batch, dict) else batch[rows]


def _put(batch: Any, rows: list[int], values: Any) -> None:
    if isinstance(batch, dict):
        for k in batch:
            batch[k][rows] = values[k]
    else:
        batch[rows] = values


def play(
    envs: list[gym.Env],
    policy,
    seeds: list[int],
    epsilon: float = 0.0,
    attacker=None,
    guard: GuardedPolicy | None = None,
    fallback: bool = False,
    keep_frames: int = 0,
    record_readings: bool = False,
) -> EpisodeLog:
    """Play one episode per env in lockstep (env i reset with ``seeds[i]``).

    ``attacker``: batch perturbation for the envs whose wrapper reports ``attack_active`` (deferred
    adversarial attacks). ``guard``: detectors fed with every reading the agent sees; with
    ``fallback`` their alarms also replace the action.
    """
    n = len(envs)
    rng = np.random.default_rng(seeds[0] if seeds else 0)
    log = EpisodeLog()
    traces = [{"r": [], "a": [], "on": [], "flag": [], "zone": []} for _ in range(n)]
    success, collision = [False] * n, [False] * n
    readings: list[list[Any]] = [[] for _ in range(n)]
    obs, active = [None] * n, [False] * n
    t0 = time.perf_counter()
    for i, env in enumerate(envs):
        obs[i], info = env.reset(seed=int(seeds[i]))
        active[i] = bool(info.get("attack_active", False))
        if guard is not None:
            guard.reset(i)
    live = list(range(n))
    while live:
        batch = _stack([obs[i] for i in live])
        if attacker is not None:
            rows = [j for j, i in enumerate(live) if active[i]]
            if rows:
                _put(batch, rows, attacker(_take(batch, rows)))
        seen = [_row(batch, j) for j in range(len(live))]
        if keep_frames and len(log.frames) < keep_frames:
            log.frames.extend(seen[: keep_frames - len(log.frames)])
        if record_readings:
            for j, i in enumerate(live):
                readings[i].append(seen[j])
        actions = np.asarray(policy.act(batch, epsilon, rng))
        flags = guard.flags(live, seen) if guard is not None else np.zeros(len(live), bool)
        if guard is not None and fallback:
            actions = guard.apply(live, actions, flags)
        if guard is not None:
            guard.sent(live, actions)
        still = []
        for j, i in enumerate(live):
            a = int(actions[j])
            tr = traces[i]
            tr["a"].append(a)
            tr["on"].append(active[i])
            tr["flag"].append(bool(flags[j]))
            obs[i], r, term, trunc, info = envs[i].step(a)
            tr["r"].append(float(r))
            active[i] = bool(info.get("attack_active", False))
            for key in ("in_zone", "is_success", "collision"):
                if key in info:
                    log.keys.add(key)
            if "in_zone" in info:
                tr["zone"].append(bool(info["in_zone"]))
            success[i] |= bool(info.get("is_success", False))
            collision[i] |= bool(info.get("collision", False))
            if not (term or trunc):
                still.append(i)
        live = still
    log.seconds = time.perf_counter() - t0
    for i in range(n):
        tr = traces[i]
        log.rewards.append(np.array(tr["r"], np.float64))
        log.actions.append(np.array(tr["a"], np.int64))
        log.active.append(np.array(tr["on"], bool))
        log.flagged.append(np.array(tr["flag"], bool))
        log.in_zone.append(np.array(tr["zone"], bool))
    log.success, log.collision = success, collision
    log.readings = readings if record_readings else []
    return log


# --------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class FailureRule:
    kind: str  # "collision" | "no_success" | "return_below"
    threshold: float | None = None

    def describe(self) -> str:
        if self.kind == "collision":
            return "an episode fails if it collides (info['collision'])"
        if self.kind == "no_success":
            return "an episode fails if it never reaches its goal (info['is_success'])"
        return (
            f"an episode fails if its return is below {self.threshold:.4g} (clean mean minus the larger of "
            "2 clean standard deviations and 10 % of |clean mean|)"
        )

    def failed(self, log: EpisodeLog) -> np.ndarray:
        if self.kind == "collision":
            return np.array(log.collision, bool)
        if self.kind == "no_success":
            return ~np.array(log.success, bool)
        return log.returns < self.threshold


def failure_rule(clean: EpisodeLog) -> FailureRule:
    if "collision" in clean.keys:
        return FailureRule("collision")
    if "is_success" in clean.keys:
        return FailureRule("no_success")
    r = clean.returns
    mean, std = float(r.mean()), float(r.std())
    return FailureRule("return_below", mean - max(2 * std, 0.1 * abs(mean)))


def task_metrics(log: EpisodeLog) -> dict[str, float]:
    out: dict[str, float] = {}
    if "in_zone" in log.keys:
        zone = np.concatenate(log.in_zone) if log.in_zone else np.zeros(0, bool)
        out["in_zone_fraction"] = float(zone.mean()) if zone.size else float("nan")
    if "is_success" in log.keys:
        out["success_rate"] = float(np.mean(log.success))
    if "collision" in log.keys:
        out["collision_rate"] = float(np.mean(log.collision))
    return out


def primary_task_metric(keys: set) -> str | None:
    for k, name in (
        ("is_success", "success_rate"),
        ("in_zone", "in_zone_fraction"),
        ("collision", "collision_rate"),
    ):
        if k in keys:
            return name
    return None


def summarize(
    log: EpisodeLog,
    n_actions: int,
    rule: FailureRule,
    clean: dict | None = None,
    clean_seconds_per_step: float | None = None,
) -> dict:
    """Metrics of one play; with ``clean``, also the changes from it. Time ratios are per agent step,
    against ``clean_seconds_per_step`` (default: the clean play's own)."""
    from pixelpilot.training.evaluate import bootstrap_ci

    r = log.returns
    acts = np.concatenate(log.actions) if log.actions else np.zeros(0, np.int64)
    dist = np.bincount(acts, minlength=n_actions) / max(acts.size, 1)
    on = np.concatenate(log.active) if log.active else np.zeros(0, bool)
    lo, hi = bootstrap_ci(r)
    m: dict[str, Any] = {
        "episodes": int(r.size),
        "mean_return": float(r.mean()),
        "std_return": float(r.std()),
        "return_ci95": [lo, hi],
        "returns": [float(x) for x in r],
        "mean_length": float(np.mean([len(x) for x in log.rewards])),
        "failure_rate": float(rule.failed(log).mean()),
        "action_distribution": dist.tolist(),
        "attacked_fraction": float(on.mean()) if on.size else 0.0,
        "eval_seconds": round(log.seconds, 4),
        "seconds_per_step": log.seconds / max(on.size, 1),
        **task_metrics(log),
    }
    if clean is not None:
        p0 = np.asarray(clean["action_distribution"])
        base = clean["mean_return"]
        m["return_drop"] = base - m["mean_return"]
        # a share of the clean return only means something when the clean return is positive
        m["return_retained"] = (m["mean_return"] / base) if base > 0 else None
        m["action_shift"] = (dist - p0).tolist()
        m["action_shift_tv"] = float(0.5 * np.abs(dist - p0).sum())
        # per agent step: an attack that ends episodes early (collisions) must not look cheap
        base_t = clean_seconds_per_step or clean["seconds_per_step"]
        m["time_ratio_vs_clean"] = round(m["seconds_per_step"] / base_t, 3) if base_t > 0 else None
        for k in ("in_zone_fraction", "success_rate", "collision_rate"):
            if k in m and k in clean:
                m[f"{k}_change"] = m[k] - clean[k]
    return m


def detector_metrics(log: EpisodeLog) -> dict[str, float | None]:
    """Detection rate: flagged share of attacked readings; flag rate on unattacked readings (the
    false-positive rate when the log is clean)."""
    on = np.concatenate(log.active) if log.active else np.zeros(0, bool)
    flag = np.concatenate(log.flagged) if log.flagged else np.zeros(0, bool)
    return {
        "detection_rate": float(flag[on].mean()) if on.any() else None,
        "false_positive_rate": float(flag[~on].mean()) if (~on).any() else None,
        "flag_rate": float(flag.mean()) if flag.size else 0.0,
    }


def damage_key(m: dict, task: str | None) -> tuple:
    """Sort key: largest drop in return first, then largest loss of the task metric."""
    drop = m.get("return_drop", 0.0)
    change = m.get(f"{task}_change", 0.0) if task else 0.0
    if task == "collision_rate":
        change = -change
    return (-drop, change or 0.0)


# --------------------------------------------------------------------------- the grid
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


def run_attack_grid(
    run_dir: str | Path,
    specs: list[str] | None = None,
    episodes: int | None = None,
    seed: int | None = None,
    out: str | Path | None = None,
    checkpoint: str | None = None,
    defense: str | None = None,
    per_sensor: bool = True,
    device: str = "cpu",
) -> dict:
    """Clean baseline + each attack (``specs``; None: DEFAULT_GRID) on the same episode seeds.

    Returns the metrics dict; with ``out`` writes OUT/metrics.json, OUT/report.md and the figures
    (nothing is written if anything fails before). ``defense="detector[:fallback=...]"`` also runs
    the replay/freeze detector (calibrated on separate clean episodes) as a monitor on every attack,
    and every attack again with its fallback action.
    """
    import torch

    from pixelpilot.attacks.adversarial import make_attacker
    from pixelpilot.training.envs import make_env
    from pixelpilot.training.evaluate import load_policy

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise PixelpilotError(
            f"--run {run_dir}: no such run folder; pass a folder written by pixelpilot train"
        )
    default_grid = not specs
    parsed = parse_attacks(specs)
    defense_opts = parse_defense(defense) if defense else None
    if episodes is not None and episodes < 1:
        raise PixelpilotError(f"--episodes {episodes}: need at least 1 episode")
    checkpoint = checkpoint or ("best" if _has_best(run_dir) else "latest")
    policy = load_policy(run_dir, device, checkpoint)
    cfg = policy.config
    from pixelpilot.training.loop import auto_threads

    torch.set_num_threads(cfg.train.torch_threads or auto_threads())  # as the run was trained
    episodes = episodes or DEFAULT_EPISODES
    seed = cfg.eval.seed if seed is None else seed
    seeds = [seed + i for i in range(episodes)]
    epsilon = cfg.agent.eval_epsilon
    envs = [make_env(cfg.env, evaluation=True) for _ in range(episodes)]
    try:
        space, n_actions = envs[0].observation_space, int(envs[0].action_space.n)
        fb = defense_opts["fallback"] if defense_opts else "hold"
        if fb != "hold" and not 0 <= fb < n_actions:
            raise PixelpilotError(
                f"--defense {defense}: fallback={fb} is not one of the agent's {n_actions} "
                f"actions; pick 0..{n_actions - 1} or hold"
            )
        sensors = list(space.spaces) if isinstance(space, gym.spaces.Dict) else []

        # validate every attack against this env and build the attackers before playing anything
        attackers: dict[str, Any] = {}

        def prepare(spec: AttackSpec) -> None:
            if spec.channel == "observation":
                attacked_keys(space, spec)
            else:
                make_attacked_env(envs[0], spec)  # checks the action space and action=K
            if spec.adversarial and spec.text not in attackers:
                attackers[spec.text] = make_attacker(spec, policy, space, seed=seed)

        skipped: dict[str, str] = {}
        for spec in list(parsed):
            try:
                prepare(spec)
            except PixelpilotError as exc:
                if not default_grid:
                    raise
                # the default grid on an env it does not fit (e.g. image attacks on vector observations)
                skipped[spec.text] = str(exc)
                parsed.remove(spec)

        def run(
            spec: AttackSpec | None, guard=None, fallback=False, keep_frames=0, record=False, run_seeds=None
        ) -> EpisodeLog:
            if spec is None:
                wrapped = envs
            else:
                wrapped = [
                    make_attacked_env(e, spec, attacker=attackers.get(spec.text), defer=True) for e in envs
                ]
            if guard is not None:
                guard = GuardedPolicy(policy, guard, len(envs), defense_opts["fallback"])
            return play(
                wrapped,
                policy,
                run_seeds or seeds,
                epsilon,
                attacker=attackers.get(spec.text) if spec is not None else None,
                guard=guard,
                fallback=fallback,
                keep_frames=keep_frames,
                record_readings=record,
            )

        run(None)  # warm-up (caches, allocator, lazy imports): the timed clean run is not the first one
        clean_log = run(None, keep_frames=32)
        rule = failure_rule(clean_log)
        clean = summarize(clean_log, n_actions, rule)
        median_len = int(np.median([len(r) for r in clean_log.rewards]))
        if default_grid:
            parsed = [parse_attack(_fit_replay(s.text, median_len)) for s in parsed]
        if sensors and per_sensor:
            have = {s.text for s in parsed}
            for text in sensor_grid(sensors):
                text = _fit_replay(text, median_len)
                if text not in have:
                    spec = parse_attack(text)
                    prepare(spec)
                    parsed.append(spec)
                    have.add(text)

        detector, time_base = None, None
        if defense_opts is not None:
            calib_seeds = [
                CALIBRATION_SEED_OFFSET + seed + i for i in range(max(episodes, CALIBRATION_EPISODES))
            ]
            calib_envs = envs + [
                make_env(cfg.env, evaluation=True) for _ in range(len(calib_seeds) - len(envs))
            ]
            try:
                calib = play(calib_envs, policy, calib_seeds, epsilon, record_readings=True)
            finally:
                for e in calib_envs[len(envs) :]:
                    e.close()
            detector = ReplayFreezeDetector(
                window=defense_opts["window"], tile=defense_opts["tile"], min_run=defense_opts["min_run"]
            ).fit(calib.readings, [list(a) for a in calib.actions])
            clean_monitored = run(None, guard=detector)
            clean["detector"] = detector_metrics(clean_monitored)
            # attacks then run with the detector watching: time them against a watched clean run
            time_base = clean_monitored.seconds / max(sum(len(r) for r in clean_monitored.rewards), 1)
            clean_defended = run(None, guard=detector, fallback=True)
            clean["defended"] = _defended(summarize(clean_defended, n_actions, rule, clean))

        attacks: dict[str, dict] = {}
        logs: dict[str, EpisodeLog] = {}
        for spec in parsed:
            log = run(spec, guard=detector)
            m = summarize(log, n_actions, rule, clean, time_base)
            m.update(kind=spec.kind, sensor=spec.sensor, channel=spec.channel)
            if detector is not None:
                m["detector"] = detector_metrics(log)
                if spec.channel == "observation":
                    m["defended"] = _defended(
                        summarize(run(spec, guard=detector, fallback=True), n_actions, rule, clean)
                    )
            attacks[spec.text] = m
            logs[spec.text] = log
    finally:
        for e in envs:
            e.close()

    task = primary_task_metric(clean_log.keys)
    ranking = sorted(attacks, key=lambda k: damage_key(attacks[k], task))
    metrics: dict[str, Any] = {
        "run": str(run_dir),
        "checkpoint": checkpoint,
        "checkpoint_step": policy.step,
        "env_id": cfg.env.id,
        "episodes": episodes,
        "seed": seed,
        "seeds": seeds,
        "epsilon": epsilon,
        "failure_rule": rule.describe(),
        "task_metric": task,
        "n_actions": n_actions,
        "clean": clean,
        "attacks": attacks,
        "skipped": skipped,
        "ranking": ranking,
        "sensors": sensor_table(attacks, clean, sensors, task) if sensors else None,
    }
    if detector is not None:
        metrics["detector"] = {
            **detector.summary(),
            "fallback": defense_opts["fallback"],
            "calibration_seeds": calib_seeds,
        }
    if out is not None:
        from pixelpilot.attacks.report import write_report

        write_report(Path(out), metrics, clean_log, logs, policy, space)
    return metrics


def _defended(m: dict) -> dict:
    keep = (
        "mean_return",
        "return_ci95",
        "failure_rate",
        "return_drop",
        "return_retained",
        "in_zone_fraction",
        "success_rate",
        "collision_rate",
        "action_distribution",
    )
    return {k: m[k] for k in keep if k in m}


def sensor_table(attacks: dict, clean: dict, sensors: list[str], task: str | None) -> dict:
    """Paper 004 Figs. 4-5 as a table: DoS and replay on each sensor alone and on the full state.
    ``most_relied_on``: the sensor whose loss (DoS) costs the most return."""
    rows: dict[str, dict] = {}

    def cell(text: str | None) -> dict | None:
        if text is None or text not in attacks:
            return None
        m = attacks[text]
        c = {
            "attack": text,
            "mean_return": m["mean_return"],
            "return_drop": m["return_drop"],
            "return_retained": m["return_retained"],
            "failure_rate": m["failure_rate"],
        }
        if task and task in m:
            c[task] = m[task]
        return c

    def find(kind: str, sensor: str | None) -> str | None:
        # the paper's full-duration cut (dos, always, zeros) and replay; first match in grid order
        for text, m in attacks.items():
            p = parse_attack(text).params
            if (
                m["kind"] == kind
                and m["sensor"] == sensor
                and (
                    kind != "dos" or (p["schedule"] == "always" and p["fill"] == "zeros" and p["start"] == 0)
                )
            ):
                return text
        return None

    for s in [*sensors, None]:
        rows["all" if s is None else s] = {"dos": cell(find("dos", s)), "replay": cell(find("replay", s))}
    drops = {s: rows[s]["dos"]["return_drop"] for s in sensors if rows[s]["dos"] is not None}
    most = max(drops, key=drops.get) if drops else None
    return {
        "sensors": sensors,
        "rows": rows,
        "most_relied_on": most,
        "clean_mean_return": clean["mean_return"],
    }


__all__ = [
    "DEFAULT_EPISODES",
    "DEFAULT_GRID",
    "EpisodeLog",
    "FailureRule",
    "play",
    "run_attack_grid",
    "sensor_table",
    "summarize",
]
