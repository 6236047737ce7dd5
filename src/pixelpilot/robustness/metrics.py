"""Metrics of plays under attack: the failure rule, per-attack summaries, the sensor table.

Task metrics are whatever the world declares (``pixelpilot.core.metrics``): e.g. ``success_rate``
and ``collision_rate`` for navigation, ``in_zone_fraction`` for illumination.

Failure. An episode *fails* if it sets the world's failure flag (e.g. a collision), else if it
never sets its success flag (when it declares only success), else if its return falls below the
clean mean minus the larger of 2 clean standard deviations and 10 % of |clean mean| (a drop no clean
episode variation explains; the 10 % floor keeps a deterministic clean agent, std 0, from failing on
a single point). The rule used is written into metrics.json and the report.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pixelpilot.core.metrics import InfoMetric, by_role
from pixelpilot.evaluation.stats import bootstrap_ci
from pixelpilot.robustness.play import EpisodeLog
from pixelpilot.robustness.spec import parse_attack


@dataclass(frozen=True)
class FailureRule:
    kind: str  # "failure_flag" | "no_success" | "return_below"
    threshold: float | None = None
    metric: str | None = None  # the declared metric of the flag
    key: str | None = None     # its info key

    def describe(self) -> str:
        if self.kind == "failure_flag":
            return f"an episode fails if it sets info['{self.key}'] ({self.metric})"
        if self.kind == "no_success":
            return f"an episode fails if it never sets info['{self.key}'] ({self.metric})"
        return (
            f"an episode fails if its return is below {self.threshold:.4g} (clean mean minus the larger of "
            "2 clean standard deviations and 10 % of |clean mean|)"
        )

    def failed(self, log: EpisodeLog) -> np.ndarray:
        if self.kind == "return_below":
            return log.returns < self.threshold
        flags = np.array([m.get(self.metric, 0.0) > 0 for m in log.episodes.metrics], bool)
        return flags if self.kind == "failure_flag" else ~flags


def failure_rule(clean: EpisodeLog) -> FailureRule:
    declared = clean.episodes.declared
    fail, success = by_role(declared, "failure"), by_role(declared, "success")
    if fail is not None:
        return FailureRule("failure_flag", metric=fail.name, key=fail.key)
    if success is not None:
        return FailureRule("no_success", metric=success.name, key=success.key)
    r = clean.returns
    mean, std = float(r.mean()), float(r.std())
    return FailureRule("return_below", mean - max(2 * std, 0.1 * abs(mean)))


def primary_task_metric(declared: tuple[InfoMetric, ...]) -> InfoMetric | None:
    """The metric a ranking of attacks looks at after the return: success, else the first declared."""
    return by_role(declared, "success") or (declared[0] if declared else None)


def summarize(log: EpisodeLog, n_actions: int, rule: FailureRule, clean: dict | None = None,
              clean_seconds_per_step: float | None = None) -> dict:
    """Metrics of one play; with ``clean``, also the changes from it. Time ratios are per agent step,
    against ``clean_seconds_per_step`` (default: the clean play's own)."""
    r = log.returns
    dist = log.episodes.action_distribution(n_actions)
    on = np.concatenate(log.active) if log.active else np.zeros(0, bool)
    lo, hi = bootstrap_ci(r)
    m: dict[str, Any] = {
        "episodes": int(r.size), "mean_return": float(r.mean()), "std_return": float(r.std()),
        "return_ci95": [lo, hi], "returns": [float(x) for x in r],
        "mean_length": float(log.episodes.lengths.mean()),
        "failure_rate": float(rule.failed(log).mean()),
        "action_distribution": dist.tolist(),
        "attacked_fraction": float(on.mean()) if on.size else 0.0,
        "eval_seconds": round(log.seconds, 4),
        "seconds_per_step": log.seconds / max(on.size, 1),
        **log.episodes.summary,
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
        for d in log.episodes.declared:
            if d.name in m and d.name in clean:
                m[f"{d.name}_change"] = m[d.name] - clean[d.name]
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


def damage_key(m: dict, task: InfoMetric | None) -> tuple:
    """Sort key: largest drop in return first, then largest loss of the task metric."""
    drop = m.get("return_drop", 0.0)
    change = (m.get(f"{task.name}_change", 0.0) or 0.0) if task else 0.0
    if task is not None and not task.higher_is_better:
        change = -change
    return (-drop, change)


def defended_summary(m: dict, metric_names) -> dict:
    """The part of an attack's summary kept for its defended (detector fallback) rerun."""
    keep = ("mean_return", "return_ci95", "failure_rate", "return_drop", "return_retained",
            "action_distribution", *metric_names)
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


__all__ = ["FailureRule", "damage_key", "detector_metrics", "defended_summary", "failure_rule", "primary_task_metric",
           "sensor_table", "summarize"]
