"""Shared pieces of the reliability tests: a tiny CartPole run, the check that a run is whole."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from pixelpilot.config import config_from_dict
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.reporting.logger import read_progress

TOTAL = 600


def tiny_config(total: int = TOTAL, **train):
    """CartPole, checkpoints every 200 steps, a periodic evaluation (so best/ is saved) every 200."""
    return config_from_dict({
        "name": "tiny", "env": {"id": "CartPole-v1"},
        "network": {"name": "mlp", "hidden_sizes": [16]},
        "agent": {"learning_starts": 100, "train_freq": 4, "target_update_interval": 100, "batch_size": 16},
        "replay": {"capacity": 1000},
        "train": {"total_timesteps": total, "log_interval": 100, "checkpoint_interval": 200, "device": "cpu",
                  "torch_threads": 1, **train},
        "eval": {"episodes": 2, "interval": 200},
    })


def write_config(path: Path, cfg) -> Path:
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    return path


def assert_whole(run: Path, total: int = TOTAL) -> None:
    """A finished run: latest.json names a checkpoint at ``total``, one continuous log, loadable."""
    latest = json.loads((run / "checkpoints" / "latest.json").read_text())
    assert latest["step"] == total
    state = json.loads((run / "checkpoints" / latest["path"] / "state.json").read_text())
    assert state["counters"]["env_steps"] == total
    steps = [r["step"] for r in read_progress(run / "progress.jsonl")]
    assert steps == sorted(set(steps)) and steps[-1] == total, steps
    assert load_policy(run).step == total
    if (run / "checkpoints" / "best" / "best.json").is_file():
        assert load_policy(run, checkpoint="best").step in (200, 400, 600)
    names = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert [n for n in names if n.startswith(".tmp-")] == []


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder`` with its size and mtime: "nothing written" means equal snapshots.
    The run's lock file is left out: taking the lock writes the writer's pid into it, by design."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != ".lock"}
