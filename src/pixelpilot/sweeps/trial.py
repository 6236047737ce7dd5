"""One sweep trial, run by Ray Tune in a worker: a normal run folder, trained, then evaluated.

The trial trains its resolved config into ``OUT/trials/<setting>/seed_<n>/`` with the same code as
``pixelpilot train`` (``tasks.common.train_config``: the same files, checkpoints and lock), resuming
the folder when it already holds the run (a killed sweep's trial continues from its last checkpoint,
a finished one is only evaluated again), then evaluates its final weights as ``pixelpilot evaluate``
does (``metrics.json`` in the run). Every logged row that carries the score is sent to Tune with
``tune.report``: ``score`` is the periodic greedy evaluation's mean return when the run evaluates
before its end (0 < ``eval.interval`` < ``total_timesteps``), else the mean of the last 100 training
episodes; the last report carries ``final_mean_return``.
"""

from __future__ import annotations

from pathlib import Path

from pixelpilot.config import config_from_dict
from pixelpilot.evaluation.evaluate import evaluate_run
from pixelpilot.tasks.common import resumable, train_config


def score_of(kind: str, row: dict, eval_interval: int, total_timesteps: int) -> float | None:
    """The scheduler's number in a logged row, or None if this row does not carry it: the periodic
    evaluation's return where the run evaluates before its end, else the training return."""
    if 0 < eval_interval < total_timesteps:
        return row.get("mean_return") if kind == "eval" else None
    return row.get("return_recent_100") if kind == "progress" else None


def run_trial(params: dict, sweep: dict) -> None:
    """Tune's function trainable: ``params`` = {"setting": i, "seed": s}; ``sweep`` = the plan (JSON)."""
    from ray import tune  # the worker already runs Ray; pixelpilot's import does not pull it in

    trial = next(t for t in sweep["trials"] if t["setting"] == params["setting"] and t["seed"] == params["seed"])
    cfg = config_from_dict(trial["config"], source=trial["folder"])
    run_dir = Path(sweep["out"]) / trial["folder"]
    interval = cfg.eval.interval

    def on_row(kind: str, row: dict) -> None:
        score = score_of(kind, row, interval, cfg.train.total_timesteps)
        if score is not None:
            tune.report({"score": float(score), "env_steps": int(row["step"]), "kind": kind,
                         "setting": sweep["names"][trial["setting"]], "seed": trial["seed"]})

    result = train_config(cfg, run_dir, resume=resumable(run_dir), quiet=True, on_row=on_row)
    m = evaluate_run(run_dir)
    tune.report({"score": float(m["mean_return"]), "final_mean_return": float(m["mean_return"]),
                 "env_steps": int(result.env_steps), "kind": "final", "setting": sweep["names"][trial["setting"]],
                 "seed": trial["seed"], "run_dir": str(run_dir)})


__all__ = ["run_trial", "score_of"]
