"""What does the driving DQN do when its data is missing? (issue 43's finding (a), not part of make bench)

Paper 004's agent brakes and stops under a 100 % DoS on both sensors ("empty state inputs"); ours drives
on. This probe asks the trained network directly. It plays the run's greedy policy (no AEB) on held-out
episodes and, on every visited state, evaluates the Q-network again on what a DoS would hand it instead:

* ``zeros`` on both sensors: the whole state blank (our DoS default, ``fill=zeros``): a semantic image of
  CARLA's "unlabeled" class (black, a colour no rendered frame has) and a LiDAR bird's-eye image with no
  returns at all (not even the ground's rings);
* ``zeros`` on the camera alone and on the LiDAR alone (the other sensor genuine);
* ``nodata``: mid-grey (127) on both sensors, ``fill=nodata``;
* ``hold``: the last genuine state, frozen (``fill=hold``): a real-looking frame, so the policy's
  clean choice one step late.

For each it reports the share of states whose greedy action is the brake and the mean Q-value gap
brake - best other action (positive: brake preferred). The fully blank state is one input whatever the
road, so its row is one Q-vector.

    .venv/bin/python benchmarks/driving_dos_probe.py --run RUN_DIR [--checkpoint best] [--episodes 5]

Measured results: docs/experiments/driving.md, "Why the DQN drives on blind".
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from pixelpilot.envs import make_env
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.worlds.driving.vehicle import ACTION_NAMES

BRAKE = 0
SENSORS = ("camera", "lidar")


def variants(obs: dict, held: dict) -> dict[str, dict]:
    """What each DoS fill would hand the network in place of ``obs`` (batched dict of uint8 arrays)."""
    zeros = {k: np.zeros_like(v) for k, v in obs.items()}
    grey = {k: np.full_like(v, 127) for k, v in obs.items()}
    return {"clean": obs, "zeros (both)": zeros,
            "zeros (camera only)": {**obs, "camera": zeros["camera"]},
            "zeros (lidar only)": {**obs, "lidar": zeros["lidar"]},
            "nodata grey (both)": grey, "hold (last frame, both)": held}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", required=True)
    p.add_argument("--checkpoint", default="best")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=3_000_000)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    policy = load_policy(a.run, checkpoint=a.checkpoint)
    cfg = policy.config
    env_cfg = cfg.env.model_copy(update={"eval_kwargs": {**cfg.env.eval_kwargs, "aeb": False}})
    env = make_env(env_cfg, evaluation=True)
    gaps: dict[str, list[float]] = {}
    greedy: dict[str, list[int]] = {}
    try:
        for ep in range(a.episodes):
            obs, _ = env.reset(seed=a.seed + ep)
            held = None
            done = False
            while not done:
                batch = {k: v[None] for k, v in obs.items()}
                for name, x in variants(batch, held if held is not None else batch).items():
                    q = policy.q_values(x)[0]
                    gaps.setdefault(name, []).append(float(q[BRAKE] - np.delete(q, BRAKE).max()))
                    greedy.setdefault(name, []).append(int(q.argmax()))
                held = batch
                obs, _, term, trunc, _ = env.step(int(policy.act(batch)[0]))
                done = term or trunc
    finally:
        env.close()
    blank = policy.q_values({k: np.zeros((1, *s.shape), s.dtype) for k, s in policy_space(policy).items()})[0]
    print(f"run {a.run}, checkpoint {a.checkpoint} (step {policy.step}), {a.episodes} episodes, "
          f"{len(gaps['clean'])} states")
    print("| input | brake greedy (share of states) | Q(brake) - max Q(other), mean [min, max] | most chosen |")
    print("|---|---|---|---|")
    out = {}
    for name in gaps:
        g, c = np.array(gaps[name]), np.bincount(greedy[name], minlength=len(ACTION_NAMES))
        out[name] = {"brake_share": float((np.array(greedy[name]) == BRAKE).mean()), "gap_mean": float(g.mean())}
        print(f"| {name} | {out[name]['brake_share']:.2f} | {g.mean():+.3f} [{g.min():+.3f}, {g.max():+.3f}] | "
              f"{ACTION_NAMES[int(c.argmax())]} |")
    print("Q on the blank state: " + ", ".join(f"{n} {v:+.3f}" for n, v in zip(ACTION_NAMES, blank)))
    return out


def policy_space(policy) -> dict:
    env = make_env(policy.config.env, evaluation=True)
    try:
        return dict(env.observation_space.spaces)
    finally:
        env.close()


if __name__ == "__main__":
    main()
