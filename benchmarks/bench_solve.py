"""Time to solve (issue 11), side by side in one run: wall-clock until the greedy evaluation first
reaches the task's bar, for SB3 DQN, pixelpilot DQN and pixelpilot PQN on CartPole-v1 (bar 475,
10 greedy episodes every 5,000 env steps for all three; evaluation time is not counted), 3 seeds
each, with the final scores. Then PQN's env steps/s and updates/s against its floor: the same
rollout (gymnasium's batched CartPole, one forward per step), Q(lambda) and minibatch updates
written bare, with no collector, logging or checkpoints.

    .venv/bin/python benchmarks/bench_solve.py [--seeds 0 1 2]

And (``--navigation``; ``run_all.py --only solve-navigation``) the navigation world's time to
validation success 0.9 for the DQN config and PQN's, 3 seeds each; (``--illumination``; ``--only
solve-illumination``) the illumination task's time to in-zone 0.95, DQN and PQN.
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
from bench_core import greedy_return

from pixelpilot.agents.acting import make_adam
from pixelpilot.agents.losses import q_lambda_returns
from pixelpilot.agents.schedules import linear_schedule
from pixelpilot.config import load_config
from pixelpilot.evaluation.evaluate import evaluate_run
from pixelpilot.models import build_q_network
from pixelpilot.reporting.logger import read_progress
from pixelpilot.tasks.common import train_config
from pixelpilot.runs import load_counters

ROOT = Path(__file__).resolve().parents[1]
BAR, EVAL_EVERY, EVAL_EPISODES = 475.0, 5000, 10
SB3_THREADS = torch.get_num_threads()


def _greedy_return(act, episodes=EVAL_EPISODES) -> float:
    return greedy_return(act, episodes)


def solve_sb3(seed: int, steps: int = 50_000) -> dict:
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(SB3_THREADS)

    class Solve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.eval_s, self.t0, self.solved = 0.0, time.perf_counter(), None

        def _on_step(self) -> bool:
            if self.num_timesteps % EVAL_EVERY == 0 and self.solved is None:
                t = time.perf_counter()
                train_so_far = t - self.t0 - self.eval_s
                ret = _greedy_return(lambda o: self.model.predict(o, deterministic=True)[0])
                self.eval_s += time.perf_counter() - t
                if ret >= BAR:
                    self.solved = (self.num_timesteps, train_so_far)
            return True

    model = DQN("MlpPolicy", gym.make("CartPole-v1"), learning_rate=2.3e-3, batch_size=64, buffer_size=100_000,
                learning_starts=1000, gamma=0.99, target_update_interval=10, train_freq=256, gradient_steps=128,
                exploration_fraction=0.16, exploration_final_eps=0.04, policy_kwargs=dict(net_arch=[256, 256]),
                seed=seed, verbose=0, device="cpu")
    cb = Solve()
    t = time.perf_counter()
    model.learn(total_timesteps=steps, callback=cb)
    wall = time.perf_counter() - t - cb.eval_s
    final = _greedy_return(lambda o: model.predict(o, deterministic=True)[0], episodes=20)
    return {"solved_step": cb.solved[0] if cb.solved else None, "solved_s": cb.solved[1] if cb.solved else None,
            "train_s": wall, "final": final}


def solve_pixelpilot(config: str, seed: int, steps: int, metric: str = "mean_return", bar: float = BAR,
                     eval_every: int = EVAL_EVERY, episodes: int = EVAL_EPISODES, final_episodes: int | None = 20,
                     extra: tuple[str, ...] = ()) -> dict:
    """Train ``config`` for ``steps``; the periodic greedy evaluation's first ``metric >= bar`` (its
    training seconds, evaluations excluded) and the final score: ``metric`` of ``final_episodes``
    fresh greedy episodes after the budget (None: the last periodic evaluation's)."""
    over = [f"train.seed={seed}", f"train.total_timesteps={steps}", f"eval.interval={eval_every}",
            f"eval.episodes={episodes}", "train.checkpoint_interval=10000000", *extra]
    if config.startswith("illumination"):  # the task renders (or finds cached) its data and calibrates c
        from pixelpilot.tasks.registry import TaskOptions, get_task
        from pixelpilot.tasks.runner import load_task

        cfg = load_task(get_task("illumination"), TaskOptions(out=Path(tempfile.gettempdir()),
                                                              config=ROOT / "configs" / config, overrides=over,
                                                              quiet=True)).train_cfg
    else:
        cfg = load_config(ROOT / "configs" / config, over)
    tmp = Path(tempfile.mkdtemp())
    try:
        result = train_config(cfg, tmp / "run", quiet=True)
        evals = read_progress(tmp / "run" / "evaluations.jsonl")
        hit = next((r for r in evals if r[metric] >= bar), None)
        final = (evaluate_run(tmp / "run", episodes=final_episodes, write=False)[metric] if final_episodes
                 else evals[-1][metric])
        train_s = result.wall_clock_s - load_counters(tmp / "run")["eval_s"]
        return {"solved_step": hit["step"] if hit else None, "solved_s": hit["train_s"] if hit else None,
                "train_s": train_s, "final": final}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _fmt(r: dict, final: str = ".0f") -> str:
    s = f"{r['solved_s']:.1f} s at {r['solved_step']:,}" if r["solved_s"] is not None else "not solved"
    return f"{s} (final {r['final']:{final}})"


def _mean_solved_s(runs: list[dict]) -> float | None:
    v = [r["solved_s"] for r in runs]
    return float(np.mean(v)) if v and all(x is not None for x in v) else None


def bench_time_to_solve(seeds) -> list[str]:
    res: dict[str, list[dict]] = {"sb3": [], "dqn": [], "pqn": []}
    rows = []
    for seed in seeds:
        res["sb3"].append(solve_sb3(seed))
        res["dqn"].append(solve_pixelpilot("cartpole.yaml", seed, 50_000))
        res["pqn"].append(solve_pixelpilot("cartpole-pqn.yaml", seed, 100_000))
        rows.append(f"| {seed} | " + " | ".join(_fmt(res[k][-1]) for k in ("sb3", "dqn", "pqn")) + " |")
        print(rows[-1], flush=True)

    m = {k: _mean_solved_s(res[k]) for k in res}
    ratio = (m["sb3"] / m["pqn"]) if m["sb3"] and m["pqn"] else None
    ratio_dqn = (m["sb3"] / m["dqn"]) if m["sb3"] and m["dqn"] else None
    verdict = (f"**PQN solves {ratio:.2f}x sooner than SB3 DQN** (goal >= 5x: {'met' if ratio >= 5 else 'NOT met'})"
               if ratio else "PQN or SB3 did not solve on every seed: no ratio (goal >= 5x: NOT met)")
    return [
        f"### (c) Time to solve CartPole-v1 (greedy {EVAL_EPISODES}-episode evaluation >= {BAR:.0f}, every "
        f"{EVAL_EVERY:,} env steps; evaluation time not counted)", "",
        "| seed | SB3 DQN (rl-zoo, 50k steps) | pixelpilot DQN (configs/cartpole.yaml, 50k) | "
        "pixelpilot PQN (configs/cartpole-pqn.yaml, 100k) |", "|---|---|---|---|", *rows,
        "| mean | " + " | ".join(f"{m[k]:.1f} s" if m[k] else "-" for k in ("sb3", "dqn", "pqn")) + " |", "",
        verdict + (f"; pixelpilot DQN {ratio_dqn:.2f}x." if ratio_dqn else "."),
        "Final: mean of 20 greedy episodes after the whole budget. SB3 runs with torch's default threads "
        f"({SB3_THREADS}), pixelpilot with train.torch_threads 0 (half the cores).",
    ]


def pqn_floor(steps: int = 100_000) -> tuple[float, float]:
    """Bare PQN on CartPole: the config's envs, network and update schedule, nothing else."""
    cfg = load_config(ROOT / "configs" / "cartpole-pqn.yaml")
    ac, n = cfg.agent, cfg.env.num_envs
    envs = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
    q = build_q_network(envs.single_observation_space, envs.single_action_space, cfg.network)
    torch.set_flush_denormal(True)  # as the learner does on CPU
    opt = make_adam(q.parameters(), ac.learning_rate, ac.adam_eps)  # the learner's (fused) Adam
    rng = np.random.default_rng(0)
    obs, _ = envs.reset(seed=0)
    T, updates, done_steps = ac.num_steps, 0, 0
    t0 = time.perf_counter()
    explore_steps = int(ac.exploration_fraction * steps)
    while done_steps < steps:
        O, A, R, NO, TE, EN = [], [], [], [], [], []
        for _ in range(T):
            eps = linear_schedule(ac.exploration_initial_eps, ac.exploration_final_eps, explore_steps, done_steps)
            explore = rng.random(n) < eps
            a = rng.integers(0, 2, n)
            if not explore.all():  # as the learner: no forward pass when every env explores
                with torch.no_grad():
                    a = np.where(explore, a, q(torch.as_tensor(obs)).argmax(1).numpy())
            nxt, r, te, tr, _ = envs.step(a)
            O.append(obs); A.append(a); R.append(r); NO.append(nxt); TE.append(te); EN.append(te | tr)
            obs = nxt
            done_steps += n
        with torch.no_grad():
            v = q(torch.as_tensor(np.concatenate(NO))).max(1).values.view(T, n)
        g = q_lambda_returns(torch.as_tensor(np.stack(R), dtype=torch.float32), v, torch.as_tensor(np.stack(TE)),
                             torch.as_tensor(np.stack(EN)), ac.gamma, ac.q_lambda).view(-1)
        o, a_t = torch.as_tensor(np.concatenate(O)), torch.as_tensor(np.concatenate(A))
        mb = T * n // ac.num_minibatches
        for _ in range(ac.update_epochs):
            perm = torch.as_tensor(rng.permutation(T * n))
            for i in range(0, T * n, mb):
                idx = perm[i:i + mb]
                loss = (q(o[idx]).gather(1, a_t[idx, None]).squeeze(1) - g[idx]).pow(2).mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(q.parameters(), ac.max_grad_norm)
                opt.step()
                updates += 1
    wall = time.perf_counter() - t0
    return done_steps / wall, updates / wall


def pqn_measured(steps: int = 100_000) -> tuple[float, float]:
    return _throughput("cartpole-pqn.yaml", (), steps)


def bench_pqn_floor() -> list[str]:
    torch.set_num_threads(1)
    fs, fu = pqn_floor()
    ms, mu = pqn_measured()
    return [
        "### (d) PQN throughput against its floor (CartPole-v1, configs/cartpole-pqn.yaml, 100k env steps, "
        "1 torch thread)", "",
        "Both run the config's epsilon schedule and skip the forward pass while every env explores.", "",
        "| | env steps/s | updates/s |", "|---|---|---|",
        f"| bare PQN (rollout + Q(lambda) + minibatch updates) | {fs:,.0f} | {fu:,.0f} |",
        f"| pixelpilot PQN (train_config: collector, logs, checkpoints) | {ms:,.0f} | {mu:,.0f} |",
        f"| pixelpilot / bare | {ms / fs:.2f} | {mu / fu:.2f} |",
    ]


# Navigation (configs/navigation.yaml's world): validation success >= 0.9 on held-out layouts, as the
# issue's bar; 100 validation episodes per evaluation; per algo: (config, env steps, evaluate every).
NAV_BAR, NAV_EPISODES = 0.9, 100
NAV_RUNS = {"dqn": ("navigation.yaml", 20_000, 1_000), "pqn": ("navigation-pqn.yaml", 60_000, 2_000)}


def bench_time_to_solve_navigation(seeds) -> list[str]:
    """DQN (the committed config, which reaches 0.95 test success) and PQN to validation success 0.9."""
    torch.set_num_threads(1)
    res: dict[str, list[dict]] = {k: [] for k in NAV_RUNS}
    rows = []
    for seed in seeds:
        for k, (config, steps, every) in NAV_RUNS.items():
            res[k].append(solve_pixelpilot(config, seed, steps, "success_rate", NAV_BAR, every, NAV_EPISODES, None))
        rows.append(f"| {seed} | " + " | ".join(_fmt(res[k][-1], ".2f") for k in NAV_RUNS) + " |")
        print(rows[-1], flush=True)
    m = {k: _mean_solved_s(res[k]) for k in res}
    ratio = m["dqn"] / m["pqn"] if m["dqn"] and m["pqn"] else None
    verdict = (f"**PQN reaches validation success {NAV_BAR} {ratio:.2f}x sooner than the DQN config** (goal >= 5x: "
               f"{'met' if ratio >= 5 else 'NOT met'})" if ratio else
               f"DQN or PQN did not reach {NAV_BAR} on every seed: no ratio (goal >= 5x: NOT met)")
    (dc, ds, de), (pc, ps, pe) = NAV_RUNS["dqn"], NAV_RUNS["pqn"]
    return [
        f"### (e) Time to validation success {NAV_BAR} on navigation (held-out layouts, {NAV_EPISODES} greedy "
        "episodes per evaluation; evaluation time not counted; 1 torch thread)", "",
        f"| seed | pixelpilot DQN (configs/{dc}, {ds // 1000}k, evaluated every {de:,}) | "
        f"pixelpilot PQN (configs/{pc}, {ps // 1000}k, evaluated every {pe:,}) |", "|---|---|---|", *rows,
        "| mean | " + " | ".join(f"{m[k]:.1f} s" if m[k] else "-" for k in NAV_RUNS) + " |", "",
        verdict + ". Final: validation success of the last periodic evaluation (the budget's end).",
    ]


# PQN on the navigation world's torch batch (env.vectorization: torch, the rollout kept on the device)
# against the numpy batch, same config, same run: throughput without evaluations, and time to NAV_BAR
# with (e)'s budget (the config's epsilon and learning-rate schedules are stretched over the budget: a
# shorter one is another schedule, and (e)'s figures would not compare).
DEVICE_STEPS, DEVICE_SOLVE_STEPS = 20_480, NAV_RUNS["pqn"][1]


def _throughput(config: str, extra: tuple[str, ...], steps: int = DEVICE_STEPS) -> tuple[float, float]:
    cfg = load_config(ROOT / "configs" / config, [f"train.total_timesteps={steps}", "eval.interval=0",
                                                  "train.checkpoint_interval=10000000", *extra])
    tmp = Path(tempfile.mkdtemp())
    try:
        t = time.perf_counter()
        r = train_config(cfg, tmp / "run", quiet=True)
        wall = time.perf_counter() - t
        return r.env_steps / wall, r.learner.num_updates / wall
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def torch_batch_matches(device: str, n: int = 64, steps: int = 300) -> bool:
    """The torch batch on ``device`` steps as the numpy batch (frames, rewards, ends) under random
    actions, the navigation-pqn world: the CUDA correctness check of a GPU session."""
    from pixelpilot.worlds.navigation.env import NavigationVectorEnv
    from pixelpilot.worlds.navigation.torch_env import TorchNavigationBatch

    kw = load_config(ROOT / "configs" / "navigation-pqn.yaml").env.kwargs
    ref, tb = NavigationVectorEnv(n, **kw), TorchNavigationBatch(n, device=device, **kw)
    same = np.array_equal(ref.reset(seed=0)[0], tb.reset(seed=0)[0].cpu().numpy())
    rng = np.random.default_rng(0)
    for _ in range(steps):
        act = rng.integers(0, ref.single_action_space.n, n)
        xa, ra, ta, ua, _ = ref.step(act)
        xb, rb, tb_, ub, _ = tb.step(torch.as_tensor(act, device=device))
        same &= (np.array_equal(xa, xb.cpu().numpy()) and np.allclose(ra, rb.cpu().numpy(), atol=1e-4)
                 and np.array_equal(ta, tb_.cpu().numpy()) and np.array_equal(ua, ub.cpu().numpy()))
    return bool(same)


def bench_pqn_device(seeds) -> list[str]:
    torch.set_num_threads(1)
    variants = {"numpy batch, cpu": ("env.vectorization=native",), "torch batch, cpu": ("env.vectorization=torch",)}
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    if gpu:
        variants |= {"numpy batch, cuda": ("env.vectorization=native", "train.device=cuda"),
                     "torch batch, cuda": ("env.vectorization=torch", "train.device=cuda")}
    rows = ["| batch, device | env steps/s | updates/s |", "|---|---|---|"]
    for name, extra in variants.items():
        fs, fu = _throughput("navigation-pqn.yaml", extra)
        rows.append(f"| {name} | {fs:,.0f} | {fu:,.0f} |")
        print(rows[-1], flush=True)
    solve = {k: v for k, v in variants.items() if k.endswith("cpu")}
    res: dict[str, list[dict]] = {k: [] for k in solve}
    srows = []
    for seed in seeds:
        for k, extra in solve.items():
            res[k].append(solve_pixelpilot("navigation-pqn.yaml", seed, DEVICE_SOLVE_STEPS, "success_rate", NAV_BAR,
                                           2_000, NAV_EPISODES, None, extra))
        srows.append(f"| {seed} | " + " | ".join(_fmt(res[k][-1], ".2f") for k in solve) + " |")
        print(srows[-1], flush=True)
    m = {k: _mean_solved_s(res[k]) for k in res}
    return [
        f"### (g) PQN on the navigation world's torch batch (configs/navigation-pqn.yaml, {DEVICE_STEPS:,} env "
        "steps without evaluations, 1 torch thread)", "",
        "`env.vectorization: torch` keeps the rollout on `train.device` (actions, guide, episode counts, "
        "Q(lambda) targets); `native` is the numpy batch with a host rollout. "
        + (f"GPU: {gpu}." if gpu else "No GPU on this machine: CPU only (CUDA not measured)."), "",
        *rows, "",
        *([f"CUDA correctness: the torch batch on cuda steps as the numpy batch (frames, rewards, ends; 64 envs, "
           f"300 random steps): {'yes' if torch_batch_matches('cuda') else '**NO**'}.", ""] if gpu else []),
        f"Time to validation success {NAV_BAR} ({DEVICE_SOLVE_STEPS // 1000}k env steps, evaluated every 2,000, "
        f"{NAV_EPISODES} episodes, evaluation time not counted):", "",
        "| seed | " + " | ".join(f"PQN, {k}" for k in solve) + " |", "|---|" + "---|" * len(solve), *srows,
        "| mean | " + " | ".join(f"{m[k]:.1f} s" if m[k] else "-" for k in solve) + " |",
    ]


# Illumination (the task's rendered data): in-zone fraction >= 0.95 in the periodic greedy evaluation
# (the config's eval episodes on the test images), every ILL_EVERY env steps. Its episodes change the
# scene abruptly every 250 steps, as the task's protocol does (training's every 100 would cap in-zone
# at ~0.93 for any policy: the steps of each recovery are out of the zone).
ILL_BAR, ILL_EVERY = 0.95, 5_000
ILL_EVAL = ("env.eval_kwargs.abrupt_interval=250",)
ILL_RUNS = {"dqn": ("illumination.yaml", 80_000), "pqn": ("illumination-pqn.yaml", 200_000)}


def bench_time_to_solve_illumination(seeds) -> list[str]:
    torch.set_num_threads(1)
    res: dict[str, list[dict]] = {k: [] for k in ILL_RUNS}
    rows = []
    for seed in seeds:
        for k, (config, steps) in ILL_RUNS.items():
            episodes = load_config(ROOT / "configs" / config).eval.episodes
            res[k].append(solve_pixelpilot(config, seed, steps, "in_zone_fraction", ILL_BAR, ILL_EVERY, episodes, None,
                                           ILL_EVAL))
        rows.append(f"| {seed} | " + " | ".join(_fmt(res[k][-1], ".3f") for k in ILL_RUNS) + " |")
        print(rows[-1], flush=True)
    m = {k: _mean_solved_s(res[k]) for k in res}
    ratio = m["dqn"] / m["pqn"] if m["dqn"] and m["pqn"] else None
    (dc, ds), (pc, ps) = ILL_RUNS["dqn"], ILL_RUNS["pqn"]
    return [
        f"### (f) Time to in-zone {ILL_BAR} on illumination (periodic greedy evaluation on the test images, "
        f"every {ILL_EVERY:,} env steps, an abrupt change every 250 steps as in the task's protocol; evaluation "
        "time not counted; 1 torch thread)", "",
        f"| seed | pixelpilot DQN (configs/{dc}, {ds // 1000}k) | pixelpilot PQN (configs/{pc}, {ps // 1000}k) |",
        "|---|---|---|", *rows,
        "| mean | " + " | ".join(f"{m[k]:.1f} s" if m[k] else "-" for k in ILL_RUNS) + " |", "",
        (f"PQN / DQN time to {ILL_BAR}: PQN {ratio:.2f}x sooner." if ratio else
         f"DQN or PQN did not reach {ILL_BAR} on every seed: no ratio.")
        + " Final: in-zone of the last periodic evaluation.",
    ]


def main(seeds=(0, 1, 2)) -> str:
    return "\n".join(bench_time_to_solve(seeds) + [""] + bench_pqn_floor())


def main_navigation(seeds=(0, 1, 2)) -> str:
    return "\n".join(bench_time_to_solve_navigation(seeds))


def main_device(seeds=(0, 1, 2)) -> str:
    return "\n".join(bench_pqn_device(seeds))


def main_illumination(seeds=(0, 1, 2)) -> str:
    return "\n".join(bench_time_to_solve_illumination(seeds))


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--navigation", action="store_true", help="section (e) only: navigation DQN vs PQN")
    ap.add_argument("--illumination", action="store_true", help="section (f) only: illumination DQN vs PQN")
    ap.add_argument("--device", action="store_true", help="section (g) only: PQN on the torch batch vs numpy")
    args = ap.parse_args()
    fn = (main_navigation if args.navigation else main_illumination if args.illumination else
          main_device if args.device else main)
    print(fn(args.seeds))
