"""``pixelpilot sweep``: a grid of settings x seeds as Ray Tune trials, each a normal run folder.

Layout of ``--out``::

    sweep.json                       the plan: grid, seeds, every trial's resolved config
    trials/<setting>/seed_<n>/       one run folder per trial (as pixelpilot train writes it, + metrics.json);
                                     with --task, the task's folder (run/ and the task's metrics.json)
    ray/tune/                        Ray Tune's experiment (its result.json/progress.csv per trial,
                                     experiment state; Tuner.restore and ExperimentAnalysis read it)
    results.md, results.csv, results.json, final_metric.png

A rerun of the same command on the same ``--out`` resumes: Tune restores its experiment (unfinished
and errored trials run again, finished ones are kept) and every trial resumes its run folder from
its last checkpoint. A different grid, seed list or config on an existing sweep is refused.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from pixelpilot.config import config_from_dict
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_json
from pixelpilot.evaluation.evaluate import evaluation_figures
from pixelpilot.sweeps.cluster import check_address, ray_session
from pixelpilot.sweeps.spec import SCHEDULERS, SweepOptions, parse_grid, parse_seeds, plan_sweep, read_sweep_section
from pixelpilot.sweeps.table import write_results
from pixelpilot.sweeps.trial import run_trial
from pixelpilot.tasks.registry import get_task

PLAN = "sweep.json"


def _check_out(out: Path) -> dict | None:
    """The saved plan of a sweep in ``out`` (None: a new or empty folder); anything else is refused."""
    if out.exists() and not out.is_dir():
        raise PixelpilotError(f"--out {out} is a file, not a folder; choose a folder for the sweep")
    if not out.exists() or not any(out.iterdir()):
        return None
    f = out / PLAN
    if not f.is_file():
        raise PixelpilotError(f"--out {out} holds files that are not a pixelpilot sweep; choose a new folder")
    try:
        saved = json.loads(f.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError):
        raise PixelpilotError(f"{f} is damaged (not JSON); restore it or start the sweep in a new --out") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("trials"), list):
        raise PixelpilotError(f"{f} is not a sweep plan; restore it or start the sweep in a new --out")
    return saved


def _scheduler(name: str, max_steps: int):
    from ray.tune import schedulers  # Ray is running by now

    grace = max(1, max_steps // 4)
    if name == "asha":  # successive halving on the score at env-step milestones, half kept each rung
        # max_t one past the budget: ASHA stops any trial that reaches max_t, which would stop every
        # survivor at its last progress row, before its final evaluation
        return schedulers.ASHAScheduler(time_attr="env_steps", max_t=max_steps + 1, grace_period=grace,
                                        reduction_factor=2)
    if name == "median":  # stop a trial whose score falls below the median of the others at that step
        return schedulers.MedianStoppingRule(time_attr="env_steps", grace_period=grace, min_samples_required=2)
    return None


def _checked(options: SweepOptions) -> dict:
    """The sweep's settings (flags over the config's ``sweep:`` section), checked before any work."""
    section = read_sweep_section(options.config)
    grid = parse_grid(options.grid) if options.grid else section.grid
    for key, values in grid.items():
        if not values:
            raise PixelpilotError(f"sweep.grid.{key}: give at least one value")
    seeds = options.seeds if options.seeds is not None else (section.seeds if section.seeds is not None else "0")
    scheduler = options.scheduler or section.scheduler or "none"
    if scheduler not in SCHEDULERS:
        raise PixelpilotError(f"--scheduler {scheduler}: choose one of {', '.join(SCHEDULERS)}")
    cpus = options.cpus_per_trial if options.cpus_per_trial is not None else (section.cpus_per_trial or 1.0)
    if not cpus > 0:
        raise PixelpilotError(f"--cpus-per-trial {cpus}: give a positive number of CPUs")
    task = get_task(options.task) if options.task is not None else None
    metric = options.metric or section.metric or (task.metric if task else "mean_return")
    if not metric.replace("_", "").isalnum():
        raise PixelpilotError(f"--metric {metric!r}: name a number in a run's metrics.json, e.g. mean_return")
    return {"grid": grid, "seeds": parse_seeds(seeds), "scheduler": scheduler, "cpus": cpus, "metric": metric,
            "mode": task.mode if task else "max", "address": options.address or section.address}


def _tuner(plan, sweep: dict, checked: dict, out: Path, quiet: bool):
    """Tune's experiment in ``out/ray/tune``: restored where it exists, else a new grid of settings x seeds."""
    from ray import tune  # Ray is running by now

    trainable = tune.with_resources(tune.with_parameters(run_trial, sweep=sweep), {"cpu": checked["cpus"]})
    storage = out.resolve() / "ray"
    path = storage / "tune"
    if tune.Tuner.can_restore(str(path)):
        return tune.Tuner.restore(str(path), trainable, resume_unfinished=True, resume_errored=True)
    sched = _scheduler(checked["scheduler"], max(t.config["train"]["total_timesteps"] for t in plan.trials))
    return tune.Tuner(
        trainable,
        param_space={"setting": tune.grid_search(list(range(len(plan.settings)))),
                     "seed": tune.grid_search(checked["seeds"])},
        tune_config=tune.TuneConfig(scheduler=sched, metric="score" if sched else None,
                                    mode="max" if sched else None, reuse_actors=True),
        run_config=tune.RunConfig(name="tune", storage_path=str(storage), verbose=0 if quiet else 1,
                                  failure_config=tune.FailureConfig(max_failures=0)))


def run_sweep(options: SweepOptions) -> dict:
    checked = _checked(options)
    check_address(checked["address"])  # seconds, before the configs (a task may render its data first)
    out = Path(options.out)
    saved = _check_out(out)
    plan = plan_sweep(options.config, options.task, checked["grid"], checked["seeds"], options.overrides,
                      quiet=options.quiet)
    scheduler, metric = checked["scheduler"], checked["metric"]
    if options.task is None:  # a task's trials hold the task's own metrics (its evaluation), not evaluate's
        figures = evaluation_figures(config_from_dict(plan.trials[0].config))
        if metric not in figures:  # before any trial trains: the table could never be filled
            raise PixelpilotError(f"--metric {metric}: the trials' metrics.json will not hold it; pick one of: "
                                  f"{', '.join(figures)}")
    sweep = {**plan.to_json(), "out": str(out.resolve()), "scheduler": scheduler, "metric": metric,
             "mode": checked["mode"]}
    if saved is not None and (saved.get("trials") != sweep["trials"] or saved.get("scheduler") != scheduler):
        raise PixelpilotError(f"--out {out} holds a different sweep (another grid, seed list, config or scheduler); "
                              "rerun it with the same command, or choose a new --out")
    t0 = time.perf_counter()
    with ray_session(checked["address"], quiet=options.quiet) as ray:
        out.mkdir(parents=True, exist_ok=True)
        if saved is None:
            atomic_write_json(out / PLAN, sweep)
        grid_result = _tuner(plan, sweep, checked, out, options.quiet).fit()
        errors = [str(e).strip().splitlines()[-1][:200] for e in grid_result.errors]
        del ray
    wall = time.perf_counter() - t0
    rows = write_results(out, sweep, scheduler, wall, metric)
    pick = min if checked["mode"] == "min" else max
    best = pick((r for r in rows if r["mean"] is not None), key=lambda r: r["mean"], default=None)
    return {"out": str(out), "trials": len(plan.trials), "scheduler": scheduler,
            "finished": sum(r["seeds_finished"] for r in rows), "errored": len(errors),
            "first_error": errors[0] if errors else None, "metric": metric, "best_setting": best["setting"] if best else None,
            "best_mean": round(best["mean"], 4) if best else None, "wall_clock_s": round(wall, 1)}


__all__ = ["SweepOptions", "run_sweep"]
