"""One sweep trial, run by Ray Tune in a worker: a normal run folder (or task folder), trained, then scored.

A trial of a config trains it into ``OUT/trials/<setting>/seed_<n>/`` with the same code as
``pixelpilot train`` (``tasks.common.train_config``: the same files, checkpoints and lock), resuming
the folder when it already holds the run (a killed sweep's trial continues from its last checkpoint,
a finished one is only evaluated again), then evaluates its final weights as ``pixelpilot evaluate``
does (``metrics.json`` in the run). A trial of a task (``--task NAME``) is that task's folder: the
task's runner prepares, trains (or resumes) ``run/`` inside it, picks the checkpoint and evaluates it
with the task's own protocol into ``metrics.json`` (no report).

Every logged row that carries the score is sent to Tune with ``tune.report``: ``score`` is the
periodic greedy evaluation's mean return when the run evaluates before its end (0 < ``eval.interval``
< ``total_timesteps``), else the mean of the last 100 training episodes; the last report carries
``final_metric`` (the sweep's metric) and, where the metrics have it, ``final_mean_return``.
"""

from __future__ import annotations

from pathlib import Path

from pixelpilot.config import config_from_dict
from pixelpilot.core.io import atomic_write_json
from pixelpilot.evaluation.evaluate import evaluate_run
from pixelpilot.tasks.common import resumable, train_config
from pixelpilot.tasks.protocol import TaskRun
from pixelpilot.tasks.registry import get_task
from pixelpilot.tasks.runner import train_and_evaluate


def score_of(kind: str, row: dict, eval_interval: int, total_timesteps: int) -> float | None:
    """The scheduler's number in a logged row, or None if this row does not carry it: the periodic
    evaluation's return where the run evaluates before its end, else the training return."""
    if 0 < eval_interval < total_timesteps:
        return row.get("mean_return") if kind == "eval" else None
    return row.get("return_recent_100") if kind == "progress" else None


def train_and_score(sweep: dict, trial: dict, on_row) -> tuple[dict, int, Path]:
    """Train the trial and score it: (its metrics, its env steps, its run folder)."""
    cfg = config_from_dict(trial["config"], source=trial["folder"])
    folder = Path(sweep["out"]) / trial["folder"]
    if sweep.get("task"):
        task = get_task(sweep["task"])
        run = TaskRun(out=folder, cfg=cfg, settings=task.settings.model_validate(trial["settings"]), train_cfg=cfg,
                      source=trial["folder"], quiet=True, on_row=on_row)
        metrics = train_and_evaluate(task, run)
        atomic_write_json(folder / "metrics.json", metrics)
        return metrics, int(run.counters["env_steps"]), run.run_dir
    result = train_config(cfg, folder, resume=resumable(folder), quiet=True, on_row=on_row)
    return evaluate_run(folder), int(result.env_steps), folder


def run_trial(params: dict, sweep: dict) -> None:
    """Tune's function trainable: ``params`` = {"setting": i, "seed": s}; ``sweep`` = the plan (JSON)."""
    from ray import tune  # the worker already runs Ray; pixelpilot's import does not pull it in

    trial = next(t for t in sweep["trials"] if t["setting"] == params["setting"] and t["seed"] == params["seed"])
    cfg = config_from_dict(trial["config"], source=trial["folder"])
    name = sweep["names"][trial["setting"]]

    def on_row(kind: str, row: dict) -> None:
        score = score_of(kind, row, cfg.eval.interval, cfg.train.total_timesteps)
        if score is not None:
            tune.report({"score": float(score), "env_steps": int(row["step"]), "kind": kind, "setting": name,
                         "seed": trial["seed"]})

    m, env_steps, run_dir = train_and_score(sweep, trial, on_row)
    metric = sweep.get("metric", "mean_return")
    value = m.get(metric)
    value = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
    # the scheduler's score stays a return where the metrics have one; else the metric, higher is better
    sign = -1.0 if sweep.get("mode") == "min" else 1.0
    score = m["mean_return"] if "mean_return" in m else (sign * value if value is not None else None)
    tune.report({"score": float(score) if score is not None else float("nan"), "final_metric": value,
                 **({"final_mean_return": float(m["mean_return"])} if "mean_return" in m else {}),
                 "env_steps": env_steps, "kind": "final", "setting": name, "seed": trial["seed"],
                 "run_dir": str(run_dir)})


__all__ = ["run_trial", "score_of", "train_and_score"]
