"""Kill the training process at every save step and resume: no kill point leaves an unresumable run.

Fast tier: the kill is simulated in-process (``faults.action`` raises, after the files on disk are
exactly as the kill left them); one point is killed for real (``os._exit`` in a subprocess). Slow
tier: every point at its 1st, 2nd and 3rd hit, each a real ``os._exit`` of ``pixelpilot train``.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from helpers import TOTAL, assert_whole, tiny_config, write_config
from pixelpilot.core import faults
from pixelpilot.training.loop import train


class Killed(BaseException):
    pass


@pytest.fixture
def arm(monkeypatch):
    def arm(point: str, n: int = 1):
        faults.reset()
        monkeypatch.setenv(faults.ENV, f"{point}:{n}")

        def die(p):
            raise Killed(p)

        monkeypatch.setattr(faults, "action", die)

    yield arm
    faults.reset()


def _resume(run, cfg):
    """What a user does after a kill: --resume, or, if the kill came before the run had a config.yaml
    (the very first write), the same command again."""
    if (run / "config.yaml").is_file():
        return train(cfg, run, resume=True, quiet=True)
    return train(cfg, run, quiet=True)


# The first checkpoint (and first best) is the one with no older to fall back on; the fast tier kills
# each save step there (and pruning where it first deletes); the slow tier kills every point at hits 1-3.
FAST = [("train.logged", 1), ("checkpoint.renamed", 2), ("checkpoint.latest_written", 1),
        ("best.pointer_written", 1), ("io.before_replace", 1)]


@pytest.mark.parametrize("point,n", FAST)
def test_kill_at_a_save_step_resumes_to_a_whole_run(point, n, arm, tmp_path, monkeypatch):
    run = tmp_path / "run"
    arm(point, n)
    with pytest.raises(Killed):
        train(tiny_config(), run, quiet=True)
    monkeypatch.delenv(faults.ENV)
    res = _resume(run, tiny_config())
    assert res.env_steps == TOTAL
    assert_whole(run)


def _train_cli(args, env_extra=None):
    env = {**os.environ, **(env_extra or {})}
    return subprocess.run([sys.executable, "-m", "pixelpilot.cli", "train", "--quiet", *args],
                          capture_output=True, text=True, env=env, timeout=300)


def _kill(tmp_path, point: str, n: int):
    cfg_path = write_config(tmp_path / "c.yaml", tiny_config())
    run = tmp_path / "run"
    first = ["--config", str(cfg_path), "--out", str(run)]
    return _train_cli(first, {faults.ENV: f"{point}:{n}"}), run, first


def _resume_cli(run, first):
    return _train_cli(["--resume", str(run)] if (run / "config.yaml").is_file() else first)


def test_real_os_exit_between_rename_and_latest_json_resumes(tmp_path):
    killed, run, first = _kill(tmp_path, "checkpoint.renamed", 1)
    assert killed.returncode == faults.EXIT_STATUS, killed.stderr[-2000:]
    assert not (run / "checkpoints" / "latest.json").exists()  # the window: a step folder nobody names yet
    assert (run / "checkpoints" / "step_000000000200" / "state.json").is_file()
    assert train(tiny_config(), run, resume=True, quiet=True).env_steps == TOTAL  # the resume, in-process
    assert_whole(run)


@pytest.mark.slow
@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("point", faults.POINTS)
def test_real_kill_at_every_point_and_hit(point, n, tmp_path):
    killed, run, first = _kill(tmp_path, point, n)
    # a point with fewer than n hits is never reached: the first run simply finishes
    assert killed.returncode in (faults.EXIT_STATUS, 0), killed.stderr[-2000:]
    resumed = _resume_cli(run, first)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert_whole(run)


@pytest.mark.slow
@pytest.mark.parametrize("point", ["io.before_replace", "train.logged", "checkpoint.renamed"])
def test_a_resume_killed_in_turn_resumes_again(point, tmp_path):
    killed, run, first = _kill(tmp_path, "checkpoint.latest_written", 1)
    assert killed.returncode == faults.EXIT_STATUS, killed.stderr[-2000:]
    again = _train_cli(["--resume", str(run)], {faults.ENV: f"{point}:1"})  # io.before_replace: the log trim
    assert again.returncode == faults.EXIT_STATUS, again.stderr[-2000:]
    resumed = _resume_cli(run, first)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert_whole(run)
