"""Core benchmarks (issue 2, item 10), measured side by side in one run.

(a) pixelpilot DQN vs Stable-Baselines3 DQN on CartPole-v1, rl-zoo hyperparameters, 50k steps:
    wall-clock ratio and final evaluation return (20 episodes, greedy), over the same seeds.
(b) learner update throughput vs the floor: the same network, batch and DQN math written bare
    (preallocated tensors, no replay, no bookkeeping), for `nature` at 84x84 and `illumination` at
    its default resolution.

    .venv/bin/python benchmarks/bench_core.py [--seeds 0 1] [--steps 50000]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from pixelpilot.config import AgentConfig, NetworkConfig, load_config
from pixelpilot.core.machine import describe
from pixelpilot.evaluation.evaluate import evaluate_run
from pixelpilot.runs import auto_threads
from pixelpilot.training.loop import train
from pixelpilot.training.step import training_round

ROOT = Path(__file__).resolve().parents[1]
SB3_THREADS = torch.get_num_threads()  # torch's default, read before anything changes it


def machine() -> str:
    return describe()


def greedy_return(act, episodes=20, seed=1_000_000) -> float:
    """Mean return of ``act(obs) -> action`` on CartPole-v1 episodes seeded seed, seed+1, ..."""
    env = gym.make("CartPole-v1")
    rets = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, total = False, 0.0
        while not done:
            obs, r, te, tr, _ = env.step(int(act(obs)))
            total += r
            done = te or tr
        rets.append(total)
    return float(np.mean(rets))


def eval_sb3(model, episodes=20, seed=1_000_000) -> float:
    return greedy_return(lambda o: model.predict(o, deterministic=True)[0], episodes, seed)


def run_sb3(seed: int, steps: int) -> tuple[float, float]:
    from stable_baselines3 import DQN
    torch.set_num_threads(SB3_THREADS)  # what a user of SB3 gets: torch's default, one per core
    env = gym.make("CartPole-v1")
    model = DQN("MlpPolicy", env, learning_rate=2.3e-3, batch_size=64, buffer_size=100_000,
                learning_starts=1000, gamma=0.99, target_update_interval=10, train_freq=256,
                gradient_steps=128, exploration_fraction=0.16, exploration_final_eps=0.04,
                policy_kwargs=dict(net_arch=[256, 256]), seed=seed, verbose=0, device="cpu")
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t
    return wall, eval_sb3(model)


def run_pixelpilot(seed: int, steps: int) -> tuple[float, float]:
    cfg = load_config(ROOT / "configs" / "cartpole.yaml",
                      [f"train.seed={seed}", f"train.total_timesteps={steps}", "train.checkpoint_interval=1000000"])
    tmp = Path(tempfile.mkdtemp())
    try:
        t = time.perf_counter()
        train(cfg, tmp / "run", quiet=True)
        wall = time.perf_counter() - t
        ret = evaluate_run(tmp / "run", episodes=20, write=False)["mean_return"]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return wall, ret


def bench_cartpole(seeds, steps) -> str:
    rows, pp_w, sb_w, pp_r, sb_r = [], [], [], [], []
    for seed in seeds:
        w1, r1 = run_sb3(seed, steps)
        w2, r2 = run_pixelpilot(seed, steps)
        sb_w.append(w1); sb_r.append(r1); pp_w.append(w2); pp_r.append(r2)
        rows.append(f"| {seed} | {w1:.1f} s ({steps / w1:,.0f} steps/s) | {r1:.1f} | "
                    f"{w2:.1f} s ({steps / w2:,.0f} steps/s) | {r2:.1f} | {w1 / w2:.2f}x |")
        print(rows[-1], flush=True)
    ratio = np.mean(sb_w) / np.mean(pp_w)
    return "\n".join([
        f"### (a) CartPole-v1, {steps:,} steps, rl-zoo hyperparameters (SB3 vs pixelpilot)",
        "",
        "| seed | SB3 wall-clock | SB3 return | pixelpilot wall-clock | pixelpilot return | speed-up |",
        "|---|---|---|---|---|---|",
        *rows,
        f"| mean | {np.mean(sb_w):.1f} s | {np.mean(sb_r):.1f} | {np.mean(pp_w):.1f} s | {np.mean(pp_r):.1f} | "
        f"**{ratio:.2f}x** |",
        "",
        "Return: mean of 20 greedy evaluation episodes (seeds 1,000,000+) after training. "
        f"Each library runs with its default torch threads: SB3 {SB3_THREADS} (torch's default), pixelpilot "
        f"{auto_threads()} (train.torch_threads: 0 = half the cores). Target: >= 3x faster at an equal return.",
    ])


def _floor_step(q, q_t, opt, obs, nxt, act, rew, disc, double):
    with torch.no_grad():
        nq_t = q_t(nxt)
        sel = q(nxt).argmax(1, keepdim=True) if double else nq_t.argmax(1, keepdim=True)
        y = rew + disc * nq_t.gather(1, sel).squeeze(1)
    qa = q(obs).gather(1, act[:, None]).squeeze(1)
    loss = torch.nn.functional.huber_loss(qa, y)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(q.parameters(), 10.0)
    opt.step()


def bench_update(net_name: str, res: int, batch: int = 32, n: int = 30, double: bool = True,
                 round_steps: int = 1) -> str:
    """``res`` is the image side, or for ``mlp`` the length of the observation vector. With
    ``round_steps`` > 1 the learner runs whole training rounds as the training loop does (batches drawn
    together, target net evaluated once) and the floor runs as many bare updates."""
    from pixelpilot.agents.dqn import DQNLearner
    from pixelpilot.replay import ReplayBuffer, ReplaySettings
    if net_name == "mlp":
        space = gym.spaces.Box(-np.inf, np.inf, (res,), np.float32)
        frames = np.random.default_rng(1).standard_normal((64, 1, res)).astype(np.float32)
        shown = f"{res} floats"
    else:
        space = gym.spaces.Box(0, 255, (3, res, res), np.uint8)
        frames = np.random.default_rng(1).integers(0, 256, (64, 1, 3, res, res), dtype=np.uint8)
        shown = f"{res}x{res}"
    acts = gym.spaces.Discrete(3)
    agent = AgentConfig(double=double)
    learner = DQNLearner(space, acts, agent, NetworkConfig(name=net_name), "cpu")
    buf = ReplayBuffer(space, ReplaySettings(2000), verbose=False)
    rng = np.random.default_rng(0)
    for i in range(600):
        buf.add(frames[i % 64], rng.integers(0, 3, 1), rng.random(1), frames[(i + 1) % 64],
                np.array([False]), np.array([i % 100 == 99]))
    # the floor: the same networks and math on preallocated tensors
    q, q_t, opt = learner.q, learner.q_target, learner.optimizer
    b = buf.sample(batch)
    obs, nxt = torch.from_numpy(b.obs), torch.from_numpy(b.next_obs)
    act, rew, disc = torch.from_numpy(b.actions), torch.from_numpy(b.rewards), torch.from_numpy(b.discounts)

    def floor():
        for _ in range(round_steps):
            _floor_step(q, q_t, opt, obs, nxt, act, rew, disc, double)

    def full():
        if round_steps == 1:
            learner.update(buf.sample(batch))
        else:
            for _ in training_round(learner, buf, round_steps, batch, 1.0):
                pass

    def bare():  # a single forward + backward + step, for reference
        for _ in range(round_steps):
            loss = q(obs).sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

    for fn in (floor, full, bare):
        for _ in range(3):
            fn()
    times = {"floor": [], "full": [], "bare": []}
    for _ in range(n):  # interleaved, so drift hits all three alike
        for name, fn in (("floor", floor), ("full", full), ("bare", bare)):
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) / round_steps for k, v in times.items()}
    over = med["full"] / med["floor"] - 1
    return (f"| {net_name}{'' if double else ' (vanilla DQN)'} | {shown} | {batch} | {1 / med['full']:.1f} | {1 / med['floor']:.1f} | "
            f"**{over * 100:+.1f}%** | {1 / med['bare']:.1f} |")


def illumination_default_resolution() -> int:
    """The resolution configs/illumination.yaml trains at (task.resolution), 224 (the paper's) if unset."""
    from pixelpilot.config import parse_yaml
    path = ROOT / "configs" / "illumination.yaml"
    data = parse_yaml(path.read_text(), str(path)) if path.is_file() else {}
    return int((data.get("task") or {}).get("resolution") or 224)


def main(seeds=(0, 1, 2, 3, 4), steps=50_000, update_resolutions=None) -> str:
    parts = [f"Machine: {machine()}.", "", bench_cartpole(seeds, steps), ""]
    torch.set_num_threads(auto_threads())
    rows = [bench_update("nature", 84)]
    print(rows[-1], flush=True)
    res = (update_resolutions or {}).get("illumination", illumination_default_resolution())
    rows.append(bench_update("illumination", res))
    print(rows[-1], flush=True)
    # the CartPole network of (a): 256x256 MLP, batch 64, vanilla DQN as in SB3
    rows.append(bench_update("mlp", 4, batch=64, n=10, double=False, round_steps=128))
    print(rows[-1], flush=True)
    parts += [
        "### (b) learner update throughput vs the floor",
        "",
        "The floor is the same DQN update (Double DQN target, Huber loss, gradient clipping, Adam) "
        "written bare on preallocated tensors; the learner adds replay sampling, uint8 transfer and "
        "bookkeeping. Target: overhead under 15%. Medians of 30 interleaved updates, "
        f"{auto_threads()} torch thread(s). The last column is a single forward + backward + Adam step "
        "of the online network alone, which a DQN update cannot match: it also evaluates the target "
        "network (and, for Double DQN, the online network) on the next observations. The mlp row is (a)'s "
        "CartPole network, timed over whole 128-step training rounds as in (a): its floor is what bounds the "
        "CartPole speed-up, since SB3 runs the same kernels.",
        "",
        "| network | input | batch | learner updates/s | floor updates/s | overhead | single fwd+bwd+step/s |",
        "|---|---|---|---|---|---|---|",
        *rows,
    ]
    return "\n".join(parts)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--steps", type=int, default=50_000)
    a = ap.parse_args()
    print(main(a.seeds, a.steps))
