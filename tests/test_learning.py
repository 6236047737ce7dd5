"""Learning thresholds: the learner must actually learn."""

from pathlib import Path

import pytest

from pixelpilot.config import load_config
from pixelpilot.reporting.logger import read_progress
from pixelpilot.evaluation.evaluate import evaluate_run
from pixelpilot.training.loop import train

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.slow   # ~90 s on one core: the fast tier's learning checks are the probe tasks (tests/test_training.py)
def test_dqn_reaches_475_on_cartpole_within_50k_steps(tmp_path):
    cfg = load_config(CONFIGS / "cartpole.yaml", ["train.checkpoint_interval=100000"])
    assert cfg.train.total_timesteps == 50_000
    train(cfg, tmp_path / "run", quiet=True)
    evals = read_progress(tmp_path / "run" / "evaluations.jsonl")
    assert len(evals) == 10 and evals[-1]["step"] == 50_000
    best = max(e["mean_return"] for e in evals)
    assert best >= 475, [e["mean_return"] for e in evals]
    # the kept best checkpoint reproduces its score on the same evaluation seeds
    m = evaluate_run(tmp_path / "run", checkpoint="best", write=False)
    assert m["mean_return"] == best
