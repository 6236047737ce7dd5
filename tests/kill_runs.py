"""Start a `pixelpilot train` in a subprocess and SIGKILL it once its checkpoints pass a step."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path


def spawn_train(cfg_path: Path | None, out: Path, resume: bool = False) -> subprocess.Popen:
    args = [sys.executable, "-m", "pixelpilot.cli", "train", "--quiet"]
    args += ["--resume", str(out)] if resume else ["--config", str(cfg_path), "--out", str(out)]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def kill_after_checkpoint(proc: subprocess.Popen, run: Path, step: int, timeout: float = 120) -> int | None:
    """SIGKILL ``proc`` once ``run``'s latest checkpoint is at ``step`` or later; the step it was
    killed at, or None if the run ended (or the time ran out) first."""
    latest = run / "checkpoints" / "latest.json"
    deadline = time.time() + timeout
    killed = None
    while time.time() < deadline and proc.poll() is None:
        if latest.is_file():
            at = json.loads(latest.read_text())["step"]
            if at >= step:
                proc.send_signal(signal.SIGKILL)
                killed = at
                break
        time.sleep(0.05)
    proc.wait()
    return killed if proc.returncode == -signal.SIGKILL else None
