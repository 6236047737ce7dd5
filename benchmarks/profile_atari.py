"""Where a pixelpilot Atari loop spends its time (issue 42's throughput goals): one short run of
configs/atari-dqn.yaml (the benchmark's settings: Huber, clipping at 10, learning starts 1,000, replay
100k) or configs/atari-pqn.yaml on Breakout, one torch thread, split into phases.

Phases come from cProfile's cumulative times of the functions that do each part (env step, storing,
replay sampling, the update, backward, the optimizer, gradient clipping) and from forward hooks on the
Q-networks (the acting forward in inference mode, the training forward, the target network's forward,
GroupNorm and the uint8 -> float input). Times are the process's CPU seconds (``time.process_time``:
EnvPool's C++ threads included), so a busy shared machine moves them less than wall-clock ones; the
wall clock is printed beside them. Not part of ``make bench``: a diagnosis, not a figure.

    .venv/bin/python benchmarks/profile_atari.py dqn [--steps 2000] [--set network.channels_last=false]
    .venv/bin/python benchmarks/profile_atari.py pqn [--steps 4096]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import torch
from torch import nn

from pixelpilot.agents import acting
from pixelpilot.config import load_config
from pixelpilot.models.towers import ImageInput
from pixelpilot.training.loop import train

ROOT = Path(__file__).resolve().parents[1]
COMMON = ["train.device=cpu", "train.torch_threads=1", "eval.interval=0", "train.checkpoint_interval=100000000",
          "train.log_interval=1000"]
DQN = ["agent.loss=huber", "agent.max_grad_norm=10.0", "agent.learning_starts=1000", "replay.capacity=100000"]

# phase -> (file name ending, function name) whose cumulative time it is
FUNCTIONS = {
    "env step (vector env)": [("sync_vector_env.py", "step"), ("envpool_vector.py", "step")],
    "store (replay add / rollout add)": [("buffer.py", "add"), ("pqn.py", "add")],
    "replay sample (stack gather)": [("buffer.py", "sample")],
    "update, all of it": [("dqn.py", "update"), ("agents/pqn.py", "update")],
    "  backward": [("~", "<method 'run_backward' of 'torch._C._EngineBase' objects>")],
    "  optimizer step": [("adam.py", "step")],
    "  gradient clipping": [("clip_grad.py", "clip_grad_norm_")],
    "PQN bootstrap values (max_q)": [("agents/pqn.py", "max_q")],
    "logging (progress rows)": [("services.py", "log_when_due")],
}


class Clock:
    """CPU seconds spent in forward passes, by kind, through module hooks."""

    def __init__(self):
        self.spent: dict[str, float] = defaultdict(float)
        self._start: dict[int, float] = {}

    def watch(self, module: nn.Module, kind) -> None:
        def pre(mod, _inputs):
            self._start[id(mod)] = time.process_time()

        def post(mod, _inputs, _out):
            name = kind() if callable(kind) else kind
            self.spent[name] += time.process_time() - self._start.pop(id(mod))

        module.register_forward_pre_hook(pre)
        module.register_forward_hook(post)


def _forward_kind() -> str:
    return "  training forward" if torch.is_grad_enabled() else "act / bootstrap forward (inference)"


def instrument(clock: Clock) -> None:
    """Hooks on every Q-network a learner builds (QActor.__init__ wrapped; the DQN target net is its copy)."""
    original = acting.QActor.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        clock.watch(self.q, _forward_kind)
        for m in self.q.modules():
            if isinstance(m, nn.GroupNorm):
                clock.watch(m, "GroupNorm forward (inside the forwards)")
            if isinstance(m, ImageInput):
                clock.watch(m, "uint8 -> float input (inside the forwards)")

    acting.QActor.__init__ = init
    from pixelpilot.agents.dqn import DQNLearner
    dqn_init = DQNLearner.__init__

    def dqn(self, *args, **kwargs):
        dqn_init(self, *args, **kwargs)
        self.q_target._forward_hooks.clear()
        self.q_target._forward_pre_hooks.clear()
        clock.watch(self.q_target, "target forward")

    DQNLearner.__init__ = dqn


def cumulative(stats: pstats.Stats, ending: str, name: str) -> float:
    return sum(v[3] for (file, _line, func), v in stats.stats.items()
               if func == name and file.replace(os.sep, "/").endswith(ending))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("algo", choices=["dqn", "pqn"])
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE config overrides")
    a = ap.parse_args()
    steps = a.steps or (2000 if a.algo == "dqn" else 4096)
    overrides = [f"train.total_timesteps={steps}", *COMMON, *(DQN if a.algo == "dqn" else []), *a.set]
    cfg = load_config(ROOT / "configs" / f"atari-{a.algo}.yaml", overrides)
    clock = Clock()
    instrument(clock)
    tmp = Path(tempfile.mkdtemp())
    prof = cProfile.Profile(time.process_time)
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        prof.enable()
        result = train(cfg, tmp / "run", quiet=True)
        prof.disable()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    stats = pstats.Stats(prof)
    loop = cumulative(stats, f"training/{a.algo}.py", f"train_{a.algo}")
    print(f"{a.algo}: {result.env_steps:,} env steps, {result.learner.num_updates:,} updates; loop "
          f"{result.env_steps / result.wall_clock_s:.1f} env steps/s wall; {loop:.2f} CPU s in train_{a.algo} "
          f"(run {cpu:.2f} CPU s, {wall:.2f} s wall, load {os.getloadavg()[0]:.2f}); overrides: {' '.join(a.set)}")
    print(f"| phase | CPU s | share of train_{a.algo} | ms per env step |\n|---|---|---|---|")
    rows = [(k, sum(cumulative(stats, e, n) for e, n in v)) for k, v in FUNCTIONS.items()]
    rows += sorted(clock.spent.items())
    for name, sec in rows:
        print(f"| {name} | {sec:.2f} | {sec / loop:.1%} | {sec / result.env_steps * 1e3:.3f} |")
    print("\ntop functions by own time:")
    stats.sort_stats("tottime").print_stats(12)


if __name__ == "__main__":
    main()
