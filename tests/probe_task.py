"""A probe task for the runner's tests: PixelProbe trained a few seconds, scored on its own episodes.

Run as a script (``python tests/probe_task.py OUT CONFIG``) it runs the task as ``pixelpilot run``
does, so a test can kill it mid-training.
"""

import sys
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field

from pixelpilot.core.io import atomic_write_text
from pixelpilot.evaluation.evaluate import run_episodes
from pixelpilot.tasks.protocol import Task, without_task_section
from pixelpilot.tasks.registry import TaskOptions
from pixelpilot.tasks.runner import run_task

sys.path.insert(0, str(Path(__file__).resolve().parent))
from probe_runs import probe_config  # noqa: E402


class ProbeSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")

    eval_episodes: int = Field(10, ge=1)
    eval_seed: int = 5000
    train: bool = True


def evaluate(policy, cfg, settings, run):
    m = run_episodes(policy, cfg, settings.eval_episodes, settings.eval_seed)
    return {"mean_return": m["mean_return"], "episodes": m["episodes"], "checkpoint": run.checkpoint,
            "checkpoint_step": policy.step, "train_env_steps": int(run.counters["env_steps"])}


def report(out, metrics, run):
    atomic_write_text(out / "report.md", f"# probe\n\nmean return {metrics['mean_return']:.2f}\n")


PROBE = Task(name="probe", config="cartpole.yaml", settings=ProbeSettings, env_id="pixelpilot/PixelProbe-v0",
             training_config=without_task_section, evaluate=evaluate, report=report)


def write_probe_config(path: Path, total: int = 1500, **train) -> Path:
    """The probe run's config as a file, with a task: section (the runner reads and strips it)."""
    data = probe_config(total=total).model_dump(mode="json")
    data["train"].update(train)
    data["eval"].update(interval=500, episodes=5)  # periodic evaluations: the run has a best checkpoint
    data["task"] = {"eval_episodes": 10}
    path.write_text(yaml.safe_dump(data))
    return path


if __name__ == "__main__":
    run_task(PROBE, TaskOptions(out=Path(sys.argv[1]), config=Path(sys.argv[2]), quiet=True))
