"""Atari benchmarks (issue 42), measured side by side in one run, one torch thread each, Breakout:

(a) env steps per second, updates included: pixelpilot's DQN (configs/atari-dqn.yaml) against
    Stable-Baselines3's DQN with the same network (Nature CNN), hyperparameters and game (ALE/Breakout-v5
    through SB3's AtariWrapper and a 4-frame stack), and pixelpilot's PQN on EnvPool
    (configs/atari-pqn.yaml, EnvPool on one thread), as the config runs it (``agent.precision: auto``:
    bfloat16 forwards where the CPU does bfloat16 natively) and in float32. Short runs past learning_starts: a throughput
    figure, not a learning one. Beside the wall clock (the goals' measure), the env steps per CPU
    second of the process (EnvPool's threads included): on a shared 2-core machine the load moves the
    wall clock between one learner's run and the next, the CPU seconds much less. A short warm-up run
    first, so that no learner pays for the imports the first one would.
(b) the replay at Atari scale: the bytes a 1M-transition buffer of stacked 84x84 frames allocates, and
    the resident memory that filling 100k transitions adds, against the frames' own bytes.

    .venv/bin/python benchmarks/bench_atari.py [--dqn-steps 4000] [--pqn-steps 4096]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from pixelpilot.agents.pqn import native_bf16
from pixelpilot.config import load_config
from pixelpilot.core.machine import describe
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.training.loop import train

ROOT = Path(__file__).resolve().parents[1]
GAME = "ALE/Breakout-v5"
LEARNING_STARTS = 1000   # short runs: the rest of the steps train every 4 (CleanRL's 80k would be all warm-up)
REPLAY = 100_000         # both replays (CleanRL's 1M would be 6.6 GiB here and 53 GiB in SB3's layout)
# the hyperparameters both DQNs share in (a): configs/atari-dqn.yaml's, with SB3's Huber loss and its gradient
# clipping at 10 (SB3's DQN has no MSE option), and the short runs' warm-up and replay above
SHARED = ["agent.loss=huber", "agent.max_grad_norm=10.0", f"agent.learning_starts={LEARNING_STARTS}",
          f"replay.capacity={REPLAY}", "train.device=cpu", "train.torch_threads=1", "eval.interval=0",
          "train.checkpoint_interval=100000000", "train.log_interval=1000"]


def run_sb3(steps: int) -> tuple[float, float]:
    """SB3's DQN: env steps per second and per CPU second over ``learn``."""
    import ale_py
    from stable_baselines3 import DQN
    from stable_baselines3.common.atari_wrappers import AtariWrapper
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    gym.register_envs(ale_py)
    torch.set_num_threads(1)
    env = VecFrameStack(DummyVecEnv([lambda: AtariWrapper(gym.make(GAME, frameskip=1))]), n_stack=4)
    model = DQN("CnnPolicy", env, learning_rate=1e-4, buffer_size=REPLAY, learning_starts=LEARNING_STARTS,
                batch_size=32, tau=1.0, gamma=0.99, train_freq=4, gradient_steps=1, target_update_interval=1000,
                exploration_fraction=0.1, exploration_initial_eps=1.0, exploration_final_eps=0.01,
                max_grad_norm=10.0, optimize_memory_usage=False, seed=1, verbose=0, device="cpu")
    t, cpu = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    env.close()
    return steps / wall, steps / cpu


def run_pixelpilot(config: str, steps: int, extra: list[str]) -> tuple[float, float, int]:
    """(env steps per second over the training loop, env steps per CPU second over ``train`` (its
    set-up included: a little against pixelpilot), updates) of one pixelpilot run."""
    cfg = load_config(ROOT / "configs" / config, [f"train.total_timesteps={steps}", *extra])
    tmp = Path(tempfile.mkdtemp())
    try:
        cpu = time.process_time()
        result = train(cfg, tmp / "run", quiet=True)
        cpu = time.process_time() - cpu
        updates = result.learner.num_updates
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return result.env_steps / result.wall_clock_s, result.env_steps / cpu, updates


def _rss() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize()


def replay_memory(fill: int = 100_000) -> tuple[str, str]:
    """(the 1M buffer's start-up line, a row on the resident memory of ``fill`` stored transitions)."""
    space = gym.spaces.Box(0, 255, (4, 84, 84), np.uint8)
    big = ReplayBuffer(space, ReplaySettings(1_000_000, 1, frame_stack=4, max_memory_fraction=1.0), verbose=False)
    line, ratio = big.summary, big.nbytes / big.frame_bytes
    del big
    before = _rss()
    buf = ReplayBuffer(space, ReplaySettings(fill, 1, frame_stack=4), verbose=False)
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 256, (1, 4, 84, 84), dtype=np.uint8)
    zeros, one = np.zeros(1, bool), np.zeros(1, np.int64)
    for _ in range(fill):
        nxt = np.concatenate([obs[:, 1:], rng.integers(0, 256, (1, 1, 84, 84), dtype=np.uint8)], axis=1)
        buf.add(obs, one, np.zeros(1, np.float32), nxt, zeros, zeros)
        obs = nxt
    grown = _rss() - before
    frames = fill * 84 * 84
    row = (f"| {fill:,} transitions filled | {grown / 2**20:,.0f} MiB resident | {frames / 2**20:,.0f} MiB of frames | "
           f"{grown / frames:.3f}x |")
    return f"`{line}` ({ratio:.4f}x)", row


def main(dqn_steps: int = 4000, pqn_steps: int = 4096) -> str:
    line, fill_row = replay_memory()   # first: seconds, and the throughput runs never wait on it
    run_pixelpilot("atari-dqn.yaml", 64, [*SHARED, "agent.learning_starts=32"])   # warm-up: imports, first kernels
    torch.set_flush_denormal(False)   # pixelpilot's learners turn it on; SB3 runs as it does by default
    sb3, sb3_cpu = run_sb3(dqn_steps)
    dqn, dqn_cpu, dqn_updates = run_pixelpilot("atari-dqn.yaml", dqn_steps, SHARED)
    pqn_set = ["train.device=cpu", "train.torch_threads=1", "eval.interval=0", "train.checkpoint_interval=100000000"]
    pqn, pqn_cpu, pqn_updates = run_pixelpilot("atari-pqn.yaml", pqn_steps, pqn_set)
    pqn32, pqn32_cpu, _ = run_pixelpilot("atari-pqn.yaml", pqn_steps, [*pqn_set, "agent.precision=float32"])
    precision = "bfloat16" if native_bf16(torch.device("cpu")) else "float32 (no native bfloat16 on this CPU)"
    print(f"env steps/s (per CPU s): SB3 DQN {sb3:.1f} ({sb3_cpu:.1f}), pixelpilot DQN {dqn:.1f} ({dqn_cpu:.1f}), "
          f"PQN {pqn:.1f} ({pqn_cpu:.1f}), PQN float32 {pqn32:.1f} ({pqn32_cpu:.1f}); load {os.getloadavg()[0]:.1f}",
          file=sys.stderr, flush=True)
    lines = [
        f"### (a) Env steps per second on Breakout, updates included, one torch thread each ({describe()})", "",
        "| learner | env steps | updates | env steps/s | vs SB3 DQN | env steps per CPU s | vs SB3 DQN |",
        "|---|---|---|---|---|---|---|",
        f"| SB3 DQN (AtariWrapper, 4-frame stack, Nature CNN) | {dqn_steps:,} | {(dqn_steps - LEARNING_STARTS) // 4:,} | "
        f"{sb3:.1f} | 1.00x | {sb3_cpu:.1f} | 1.00x |",
        f"| pixelpilot DQN (configs/atari-dqn.yaml) | {dqn_steps:,} | {dqn_updates:,} | {dqn:.1f} | {dqn / sb3:.2f}x | "
        f"{dqn_cpu:.1f} | {dqn_cpu / sb3_cpu:.2f}x |",
        f"| pixelpilot PQN on EnvPool (configs/atari-pqn.yaml, 8 envs, 1 EnvPool thread; precision auto: {precision}) | "
        f"{pqn_steps:,} | {pqn_updates:,} | {pqn:.1f} | {pqn / sb3:.2f}x | {pqn_cpu:.1f} | {pqn_cpu / sb3_cpu:.2f}x |",
        f"| the same in float32 (`--set agent.precision=float32`, CleanRL's precision) | {pqn_steps:,} | {pqn_updates:,} | "
        f"{pqn32:.1f} | {pqn32 / sb3:.2f}x | {pqn32_cpu:.1f} | {pqn32_cpu / sb3_cpu:.2f}x |", "",
        f"Load average (1 min) at the end of the runs: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores.", "",
        f"Both DQNs: lr 1e-4, batch 32, train every 4, target sync 1000, epsilon 1 to 0.01 over 10 %, Huber loss and "
        f"gradient clipping at 10 (SB3's), learning starts {LEARNING_STARTS:,}, replay {REPLAY:,}; ALE/Breakout-v5 with "
        "frameskip 1 under each library's Atari wrappers (sticky actions 0.25). Goals (issue 42): DQN >= 1.3x SB3's "
        f"({'met' if dqn / sb3 >= 1.3 else 'NOT met'} in this run), PQN on EnvPool >= 5x (the config's row: "
        f"{'met' if pqn / sb3 >= 5 else 'NOT met'} in this run).", "",
        "### (b) Replay at Atari scale (84x84 frames, stacks of 4)", "",
        f"1M transitions allocate: {line}; filling measured by the process's resident memory:", "",
        "| buffer | resident growth | the frames' own bytes | ratio |", "|---|---|---|---|", fill_row,
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--dqn-steps", type=int, default=4000)
    ap.add_argument("--pqn-steps", type=int, default=4096)
    a = ap.parse_args()
    print(main(a.dqn_steps, a.pqn_steps))
