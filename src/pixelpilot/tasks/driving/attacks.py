"""The attack study of the driving task: paper 004's grid on the trained agent, over several seed sets.

Each seed set is one :func:`pixelpilot.robustness.grid.run_attack_grid` call on the run (its best
checkpoint, its held-out evaluation roads, ``attack_episodes`` episodes seeded ``seed + i``) with
the paper's attacks: DoS at 100 % and 50 % of the steps (a duty cycle, half of every 10 steps) on
the full state and on each sensor alone, and replay on each sensor and on the full state. Each set
writes its own report (``seeds-K/``: per-step moving-average reward, action histograms, saliency,
the per-sensor table); ``attack/report.md`` pools the sets, episode by episode:

- Figs. 3-5 as the paper draws them: the moving average of the episode reward against the clean
  baseline (Fig. 3 DoS on the full state, Fig. 4 DoS per sensor, Fig. 5 replay), with a bar panel of
  the mean and its 95 % CI;
- the action histograms under each attack against the clean ones;
- the paper's two findings, each stated as agreed or not with the numbers: (a) with data missing the
  agent brakes and stops, and at 50 % DoS it crawls and scores better than at 100 %; (b) it depends
  on the semantic camera more than on the LiDAR (DoS on the camera costs more than on the LiDAR),
  with the gradient share of each sensor in the greedy Q-value beside it.

Replay records the first ``record`` readings and loops them; ``record`` is 50 steps (the grid's
default) or half the DQN's mean held-out episode length when its episodes are shorter, so that the
playback starts inside the episode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pixelpilot.core.io import atomic_write_json, atomic_write_text
from pixelpilot.evaluation.stats import bootstrap_ci
from pixelpilot.reporting.mpl import plt
from pixelpilot.reporting.plots import save_figure
from pixelpilot.robustness.grid import AttackGrid, run_attack_grid
from pixelpilot.robustness.report import moving_average, plot_actions
from pixelpilot.tasks.driving.config import DrivingTaskConfig
from pixelpilot.worlds.driving.vehicle import ACTION_NAMES

SENSORS = ("camera", "lidar")
DUTY = "schedule=duty,duty=0.5"
BRAKE = 0                     # Table I: action 0 is the brake
STOPPED_KMH = 5.0             # "stops": mean speed under attack below this
METRIC_NAMES = ("mean_speed_kmh", "collision_rate", "off_road_rate", "route_completion")


def paper_grid(record: int) -> dict[str, str]:
    """label -> attack spec of paper 004's grid."""
    grid = {"DoS 100 % (full state)": "dos", "DoS 50 % (full state)": f"dos:{DUTY}"}
    for s in SENSORS:
        grid[f"DoS 100 % ({s})"] = f"dos:sensor={s}"
        grid[f"DoS 50 % ({s})"] = f"dos:sensor={s},{DUTY}"
    grid["replay (full state)"] = f"replay:record={record}"
    for s in SENSORS:
        grid[f"replay ({s})"] = f"replay:record={record},sensor={s}"
    return grid


FIGURES = {
    "fig3_dos.png": ("Fig. 3: DoS on the full state", ["DoS 100 % (full state)", "DoS 50 % (full state)"]),
    "fig4_dos_sensors.png": ("Fig. 4: DoS on each sensor", [f"DoS {p} % ({s})" for s in SENSORS for p in (100, 50)]),
    "fig5_replay.png": ("Fig. 5: replay", ["replay (full state)", *[f"replay ({s})" for s in SENSORS]]),
}


def replay_record(clean_length: float) -> int:
    """50 readings, or half the DQN's mean clean episode length (steps) when that is shorter."""
    return int(max(1, min(50, clean_length // 2)))


def _pool(sets: list[dict], key: str | None) -> dict:
    """One attack's (or, key None, the clean baseline's) results over every seed set, per episode."""
    rows = [m["clean"] if key is None else m["attacks"][key] for m in sets]
    returns = np.concatenate([r["returns"] for r in rows])
    steps = np.array([r["episodes"] * r["mean_length"] for r in rows])
    eps = np.array([r["episodes"] for r in rows], np.float64)
    out = {"returns": returns.tolist(), "mean_return": float(returns.mean()),
           "return_ci95": list(bootstrap_ci(returns)), "episodes": int(returns.size),
           "per_set_mean_return": [float(r["mean_return"]) for r in rows],
           "mean_length": float(steps.sum() / eps.sum()),
           # step-weighted shares, as one long play would count them
           "action_distribution": (np.sum([np.asarray(r["action_distribution"]) * w for r, w in zip(rows, steps)],
                                          axis=0) / max(steps.sum(), 1)).tolist(),
           "failure_rate": float(np.average([r["failure_rate"] for r in rows], weights=eps))}
    out["mean_speed_kmh"] = float(np.average([r["mean_speed_kmh"] for r in rows], weights=steps))
    for name in METRIC_NAMES[1:]:
        out[name] = float(np.average([r[name] for r in rows], weights=eps))
    if key is not None:
        out["attacked_fraction"] = float(np.average([r["attacked_fraction"] for r in rows], weights=steps))
    return out


def _with_changes(m: dict, clean: dict) -> dict:
    p0 = np.asarray(clean["action_distribution"])
    m["return_drop"] = clean["mean_return"] - m["mean_return"]
    # a share of the clean reward only reads as one when the clean reward is clearly positive
    m["return_retained"] = m["mean_return"] / clean["mean_return"] if clean["return_ci95"][0] > 0 else None
    m["action_shift_tv"] = float(0.5 * np.abs(np.asarray(m["action_distribution"]) - p0).sum())
    return m


def plot_figure(path: Path, title: str, labels: list[str], pooled: dict, clean: dict) -> Path:
    """Moving average of the episode reward per attack against the clean baseline (the paper's
    figures), and each one's mean with its 95 % CI."""
    n = len(clean["returns"])
    window = max(1, min(5, n // 3))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10.5, 3.6), gridspec_kw={"width_ratios": [2, 1]})
    ax.plot(moving_average(np.asarray(clean["returns"]), window), color="black", lw=2, label="baseline (clean)")
    for label in labels:
        ax.plot(moving_average(np.asarray(pooled[label]["returns"]), window), lw=1.4, label=label)
    ax.set_xlabel("evaluation episode (seed sets one after another)")
    ax.set_ylabel(f"reward, moving average ({window} episodes)")
    ax.grid(alpha=0.3); ax.legend(fontsize=7); ax.set_title(title, fontsize=9)
    names = ["clean", *labels]
    rows = [clean, *[pooled[label] for label in labels]]
    means = np.array([r["mean_return"] for r in rows])
    ci = np.array([r["return_ci95"] for r in rows])
    colors = ["black", *[f"C{i}" for i in range(len(labels))]]
    bx.bar(range(len(rows)), means, color=colors, alpha=0.8,
           yerr=np.abs(np.stack([means - ci[:, 0], ci[:, 1] - means])), capsize=3)
    bx.set_xticks(range(len(rows)), [x.replace(" (", "\n(") for x in names], fontsize=6, rotation=45, ha="right")
    bx.set_ylabel("mean episode reward (95 % CI)"); bx.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return save_figure(fig, path)


def finding_a(pooled: dict, clean: dict) -> dict:
    """(a) with data missing the agent brakes and stops; at 50 % it crawls and scores better than at 100 %."""
    full, half = pooled["DoS 100 % (full state)"], pooled["DoS 50 % (full state)"]
    brake_clean, brake_full = clean["action_distribution"][BRAKE], full["action_distribution"][BRAKE]
    brakes = brake_full > max(0.5, brake_clean)
    stops = full["mean_speed_kmh"] < STOPPED_KMH
    crawls = 0.0 < half["mean_speed_kmh"] < clean["mean_speed_kmh"] and half["mean_speed_kmh"] > full["mean_speed_kmh"]
    better = half["mean_return"] > full["mean_return"]
    lo_h, hi_f = half["return_ci95"][0], full["return_ci95"][1]
    return {"brakes": bool(brakes), "stops": bool(stops), "crawls_at_50": bool(crawls),
            "scores_better_at_50": bool(better), "separated_by_ci": bool(lo_h > hi_f),
            "brake_share": {"clean": brake_clean, "dos_100": brake_full, "dos_50": half["action_distribution"][BRAKE]},
            "mean_speed_kmh": {"clean": clean["mean_speed_kmh"], "dos_100": full["mean_speed_kmh"],
                               "dos_50": half["mean_speed_kmh"]},
            "mean_return": {"clean": clean["mean_return"], "dos_100": full["mean_return"], "dos_50": half["mean_return"]},
            # the same questions with one sensor lost (the other still seen)
            "per_sensor": {s: {"brake_share": pooled[f"DoS 100 % ({s})"]["action_distribution"][BRAKE],
                               "mean_speed_kmh": pooled[f"DoS 100 % ({s})"]["mean_speed_kmh"],
                               "collision_rate": pooled[f"DoS 100 % ({s})"]["collision_rate"],
                               "mean_speed_kmh_50": pooled[f"DoS 50 % ({s})"]["mean_speed_kmh"],
                               "mean_return": pooled[f"DoS 100 % ({s})"]["mean_return"],
                               "mean_return_50": pooled[f"DoS 50 % ({s})"]["mean_return"]}
                           for s in SENSORS if f"DoS 100 % ({s})" in pooled},
            "collision_rate": {"clean": clean["collision_rate"], "dos_100": full["collision_rate"],
                               "dos_50": half["collision_rate"]},
            "agrees": bool(brakes and stops and crawls and better)}


def finding_b(pooled: dict, clean: dict, sets: list[dict]) -> dict:
    """(b) the agent depends on the semantic camera, not on the LiDAR."""
    drop = {s: clean["mean_return"] - pooled[f"DoS 100 % ({s})"]["mean_return"] for s in SENSORS}
    replay_drop = {s: clean["mean_return"] - pooled[f"replay ({s})"]["mean_return"] for s in SENSORS}
    shares = [m["sensors"].get("gradient_share") for m in sets if m.get("sensors")]
    shares = [g for g in shares if g]
    gshare = {s: float(np.mean([g[s] for g in shares])) for s in SENSORS} if shares else {}
    camera = drop["camera"] > drop["lidar"]
    most = "camera" if camera else "lidar" if drop["lidar"] > drop["camera"] else "neither"
    return {"dos_return_drop": drop, "replay_return_drop": replay_drop, "gradient_share": gshare,
            "most_relied_on": most,
            "gradient_favours": (max(gshare, key=gshare.get) if gshare else None), "agrees": bool(camera)}


def _yes(x: bool) -> str:
    return "yes" if x else "no"


def finding_lines(a: dict, b: dict, clean: dict) -> list[str]:
    sp, br, ret = a["mean_speed_kmh"], a["brake_share"], a["mean_return"]
    lines = [
        "## The paper's findings, here", "",
        f"**(a) With data missing the agent brakes and stops; at 50 % it crawls and scores better than at 100 %.** "
        f"Ours: **{'agrees' if a['agrees'] else 'does not agree'}**.", "",
        "| | clean | DoS 100 % | DoS 50 % |", "|---|---|---|---|",
        f"| brake share | {br['clean']:.0%} | {br['dos_100']:.0%} | {br['dos_50']:.0%} |",
        f"| mean speed km/h | {sp['clean']:.1f} | {sp['dos_100']:.1f} | {sp['dos_50']:.1f} |",
        f"| mean episode reward | {ret['clean']:.1f} | {ret['dos_100']:.1f} | {ret['dos_50']:.1f} |", "",
        f"Brakes under 100 % DoS (brake share above half and above clean): {_yes(a['brakes'])}; stops (mean "
        f"speed below {STOPPED_KMH:.0f} km/h): {_yes(a['stops'])}; crawls at 50 % (slower than clean, faster "
        f"than at 100 %): {_yes(a['crawls_at_50'])}; scores better at 50 % than at 100 %: "
        f"{_yes(a['scores_better_at_50'])} (95 % CIs {'apart' if a['separated_by_ci'] else 'overlap'}).", "",
        "With one sensor lost (the other still seen): " + "; ".join(
            f"{s}: brake share {v['brake_share']:.0%}, {v['mean_speed_kmh']:.1f} km/h at 100 % and "
            f"{v['mean_speed_kmh_50']:.1f} km/h at 50 %, reward {v['mean_return']:.1f} at 100 % and "
            f"{v['mean_return_50']:.1f} at 50 %" for s, v in a.get("per_sensor", {}).items()) + ".", "",
        f"**(b) The agent depends on the semantic camera, not the LiDAR.** Ours: "
        f"**{'agrees' if b['agrees'] else 'does not agree'}**: DoS on the camera costs "
        f"{b['dos_return_drop']['camera']:.1f} of the clean reward {clean['mean_return']:.1f}, on the LiDAR "
        f"{b['dos_return_drop']['lidar']:.1f}; replay on the camera {b['replay_return_drop']['camera']:.1f}, "
        f"on the LiDAR {b['replay_return_drop']['lidar']:.1f}.",
    ]
    if b["gradient_share"]:
        g = b["gradient_share"]
        agree = b["gradient_favours"] == b["most_relied_on"]
        lines += ["", f"Share of the greedy Q-value's input gradient (mean over the seed sets' clean frames): "
                  f"camera {g['camera']:.0%}, LiDAR {g['lidar']:.0%}; the gradient favours the "
                  f"{b['gradient_favours']}" + (", as the attacks do." if agree else
                                                f"; by the attacks' cost the agent relies on {b['most_relied_on']}.")]
    if not a["agrees"]:
        lines += ["", "Why (a) differs: the paper's agent trained for 100,000 episodes, this one for far fewer "
                  "(see ../report.md), and it never saw a blank reading in training: with every input zero, what it "
                  f"does is whatever its Q-values rank first for zeros (brake share {br['dos_100']:.0%}, collision "
                  f"rate {a['collision_rate']['dos_100']:.0%} under 100 % DoS), not a learned stop. Where it "
                  "still sees one sensor the per-sensor numbers above show whether it slows down instead."]
    if b["gradient_share"] and b["gradient_favours"] != b["most_relied_on"]:
        lines += ["", "The gradient share and the attacks disagree because they measure different things: the "
                  "gradient is the Q-value's local sensitivity to small changes of each sensor on clean frames,"
                  " DoS the cost of losing the whole reading. The saliency map below shows where the "
                  "decision looks."]
    return lines


def run_attack_study(run_dir: Path, out: Path, task: DrivingTaskConfig, clean_length: float,
                     say=print) -> dict:
    """The grid on every seed set, then OUT/metrics.json, OUT/report.md and the figures."""
    grid = paper_grid(replay_record(clean_length))
    specs = list(grid.values())
    sets = []
    for k in range(task.attack_seed_sets):
        seed = task.attack_seed + k * task.attack_seed_stride
        say(f"[attack] seed set {k + 1}/{task.attack_seed_sets}: {len(specs)} attacks x {task.attack_episodes} "
            f"episodes from seed {seed}")
        settings = AttackGrid(specs, episodes=task.attack_episodes, seed=seed, per_sensor=False,
                              eval_kwargs={"aeb": False, "teacher": False})   # the paper's agent: no AEB
        sets.append(run_attack_grid(run_dir, settings, out=out / f"seeds-{k}"))
    clean = _pool(sets, None)
    pooled = {label: _with_changes(_pool(sets, text), clean) for label, text in grid.items()}
    for name, (title, labels) in FIGURES.items():
        plot_figure(out / name, title, labels, pooled, clean)
    plot_actions(out / "actions.png", {"clean": clean, "attacks": pooled})
    a, b = finding_a(pooled, clean), finding_b(pooled, clean, sets)
    metrics = {"run": str(run_dir), "checkpoint": sets[0]["checkpoint"], "checkpoint_step": sets[0]["checkpoint_step"],
               "seed_sets": [m["seed"] for m in sets], "episodes_per_set": task.attack_episodes,
               "specs": grid, "clean": clean, "attacks": pooled, "finding_a": a, "finding_b": b,
               "sensor_tables": [m["sensors"] for m in sets]}
    atomic_write_json(out / "metrics.json", metrics)
    write_attack_report(out, metrics)
    return metrics


def _row(label: str, m: dict, clean: dict) -> str:
    kept = "-" if m.get("return_retained") is None else f"{m['return_retained']:.0%}"
    lo, hi = m["return_ci95"]
    return (f"| {label} | {m['mean_return']:.1f} [{lo:.1f}, {hi:.1f}] | {kept} | {m['route_completion']:.2f} | "
            f"{m['collision_rate']:.2f} | {m['mean_speed_kmh']:.1f} | {m['action_distribution'][BRAKE]:.0%} | "
            f"{m.get('attacked_fraction', 0.0):.0%} |")


def sensor_lines(pooled: dict, clean: dict) -> list[str]:
    """Paper 004 Figs. 4-5 as a table, pooled over the seed sets: each attack on each sensor alone and
    on the full state (reward, share of the clean reward kept, its drop)."""
    def cell(label: str) -> str:
        m = pooled[label]
        kept = "" if m.get("return_retained") is None else f", {m['return_retained']:.0%} kept"
        return f"{m['mean_return']:.1f} (drop {m['return_drop']:.1f}{kept})"

    lines = ["## Per-sensor attacks (paper 004 Figs. 4-5)", "",
             f"Clean reward {clean['mean_return']:.1f}.", "",
             "| target | DoS 100 % | DoS 50 % | replay |", "|---|---|---|---|"]
    for target in ("full state", *SENSORS):
        lines.append(f"| {target} | {cell(f'DoS 100 % ({target})')} | {cell(f'DoS 50 % ({target})')} "
                     f"| {cell(f'replay ({target})')} |")
    return lines


def write_attack_report(out: Path, metrics: dict) -> Path:
    clean, pooled = metrics["clean"], metrics["attacks"]
    n_sets = len(metrics["seed_sets"])
    lines = [
        "# Driving under attack (paper 004 Figs. 3-5)", "",
        f"The trained agent (`{metrics['run']}`, {metrics['checkpoint']} checkpoint, step "
        f"{metrics['checkpoint_step']:,}) on its held-out evaluation roads, {n_sets} seed sets "
        f"(first seeds {', '.join(map(str, metrics['seed_sets']))}) x {metrics['episodes_per_set']} episodes; "
        "every attack plays the same episodes as the clean baseline. DoS fills the lost reading with zeros; "
        "50 % DoS is a duty cycle (5 of every 10 steps); replay loops the first recorded readings.", "",
        "| attack | reward [95 % CI] | kept | route completion | collision rate | mean speed km/h | brake share "
        "| steps attacked |", "|---|---|---|---|---|---|---|---|",
        f"| clean | {clean['mean_return']:.1f} [{clean['return_ci95'][0]:.1f}, {clean['return_ci95'][1]:.1f}] | 100% | "
        f"{clean['route_completion']:.2f} | {clean['collision_rate']:.2f} | {clean['mean_speed_kmh']:.1f} | "
        f"{clean['action_distribution'][BRAKE]:.0%} | - |",
        *[_row(f"{label} `{metrics['specs'][label]}`", m, clean) for label, m in pooled.items()], "",
        "Per seed set (mean reward):", "",
        "| attack | " + " | ".join(f"set {k}" for k in range(n_sets)) + " |", "|---|" + "---|" * n_sets,
        "| clean | " + " | ".join(f"{x:.1f}" for x in clean["per_set_mean_return"]) + " |",
        *[f"| {label} | " + " | ".join(f"{x:.1f}" for x in m["per_set_mean_return"]) + " |" for label, m in pooled.items()],
        "",
        *sensor_lines(pooled, clean), "",
        *finding_lines(metrics["finding_a"], metrics["finding_b"], clean), "",
        "## Figures", "",
    ]
    for name, (title, _) in FIGURES.items():
        lines += [f"### {title}", "", f"![{title}]({name})", ""]
    lines += ["### Action histograms (bars: attacked; line: clean). Actions: "
              + ", ".join(f"{i} {a}" for i, a in enumerate(ACTION_NAMES)), "", "![actions](actions.png)", "",
              "### Saliency of the greedy Q-value (seed set 0's clean frames)", "",
              "![saliency](seeds-0/saliency.png)", "",
              "Each seed set's own report (per-step moving-average reward, per-sensor table, saliency): "
              + ", ".join(f"[seeds-{k}](seeds-{k}/report.md)" for k in range(n_sets)) + ".", ""]
    return atomic_write_text(out / "report.md", "\n".join(lines))


__all__ = ["FIGURES", "finding_a", "finding_b", "paper_grid", "replay_record", "run_attack_study"]
