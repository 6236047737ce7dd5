"""Can a CNN read the shot's geometry from the drone's frames? (issue 12's diagnosis, not part of make bench)

The DQN of configs/active-shooting.yaml ends near its start pose. This probe asks whether the
information it needs is in its pixels at all, for the network the config trains: it collects frames
of ``ActiveShooting-v0`` along the scripted controller's paths (each step a random action with
probability ``--random``, episodes cut at ``--max-steps`` so that approaches dominate), labels each
frame with the ground truth, and trains the config's encoder with a linear head by supervised
regression (smooth L1 on standardised targets, Adam, cosine decay) on the training people; then it reports, on the
four test people:

* RMSE and R^2 per quantity: the target viewpoint fp in the camera's frame (forward, lateral, up, m),
  the face's horizontal bearing from the optical axis (rad), and the face normal's direction in the
  camera's frame (sin, cos): the lateral offset is what says which way to fly round the person;
* ``--bc``: the same network trained to predict the scripted controller's action (behaviour cloning)
  and played greedily: mean final distance error against "stay" on the same episodes;
* the scripted controller acting on the *predicted* pose instead of the true one, same episodes.

    .venv/bin/python benchmarks/drone_pose_probe.py [--frames 60000] [--epochs 8] [--size 84] [--crop 0] [--bc]

Measured results: BENCHMARKS.md, "Drone: can the pixels tell the pose?".
"""

from __future__ import annotations

import argparse
import math
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn

from pixelpilot.config import load_config
from pixelpilot.models.q_network import QNetwork
from pixelpilot.worlds.active_shooting.baselines import ScriptedController, ground_truths
from pixelpilot.worlds.active_shooting.env import ActiveShootingVectorEnv
from pixelpilot.worlds.active_shooting.kinematics import STAY
from pixelpilot.worlds.active_shooting.settings import ActiveShootingConfig
from pixelpilot.worlds.active_shooting.world import GroundTruth

NAMES = ("fp forward", "fp lateral", "fp up", "face bearing", "normal sin", "normal cos")


def pose_labels(t: GroundTruth) -> list[float]:
    """The ground truth in the camera's (level) frame: fp's offset, the face's bearing, the face normal."""
    c, s = math.cos(t.yaw), math.sin(t.yaw)
    v, w = t.target - t.position, t.face - t.position
    bearing = math.atan2(-w[0] * s + w[1] * c, w[0] * c + w[1] * s)
    normal = math.atan2(-t.normal[0] * s + t.normal[1] * c, t.normal[0] * c + t.normal[1] * s)
    return [v[0] * c + v[1] * s, -v[0] * s + v[1] * c, v[2], bearing, math.sin(normal), math.cos(normal)]


def face_pixel(t: GroundTruth, size: int, fovy_deg: float, cam_ahead: float = 0.08) -> tuple[float, float]:
    """Where the face is in a size x size frame of the level drone camera (column, row; pinhole
    model): the centre of ``--face-crop``, as a face detector would give it."""
    c, s = math.cos(t.yaw), math.sin(t.yaw)
    w = t.face - t.position
    fwd, right = w[0] * c + w[1] * s - cam_ahead, w[0] * s - w[1] * c
    f = (size / 2) / math.tan(math.radians(fovy_deg) / 2)
    fwd = max(fwd, 1e-3)
    return size / 2 + f * right / fwd, size / 2 - f * w[2] / fwd


def crop_at(frames: np.ndarray, centres: np.ndarray, side: int) -> np.ndarray:
    """side x side crops of [N, 3, S, S] frames around each (column, row), kept inside the frame."""
    size = frames.shape[-1]
    out = np.empty((len(frames), 3, side, side), np.uint8)
    for k, (u, v) in enumerate(centres):
        c0 = int(np.clip(round(u - side / 2), 0, size - side))
        r0 = int(np.clip(round(v - side / 2), 0, size - side))
        out[k] = frames[k, :, r0:r0 + side, c0:c0 + side]
    return out


def collect(n: int, size: int, split: str, seed: int, p_random: float, max_steps: int):
    env = ActiveShootingVectorEnv(num_envs=8, size=size, split=split, max_steps=max_steps)
    ctrl, rng = ScriptedController(env.settings), np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    frames = np.empty((n, 3, size, size), np.uint8)
    poses, actions = np.empty((n, 6), np.float32), np.empty(n, np.int64)
    centres = np.empty((n, 2), np.float64)
    i = 0
    while i < n:
        truths = ground_truths(env)
        acts = np.array([ctrl(t) for t in truths])
        k = min(8, n - i)
        frames[i:i + k], actions[i:i + k] = obs[:k], acts[:k]
        poses[i:i + k] = np.array([pose_labels(t) for t in truths])[:k]
        centres[i:i + k] = np.array([face_pixel(t, size, env.settings.fovy) for t in truths])[:k]
        i += k
        explore = rng.random(8) < p_random
        acts[explore] = rng.integers(0, 9, int(explore.sum()))
        obs, *_ = env.step(acts)
    env.close()
    return frames, poses, actions, centres


def fit(net: nn.Module, x: np.ndarray, y: np.ndarray, loss_fn, epochs: int, seed: int, label: str) -> None:
    opt, rng, batch = torch.optim.Adam(net.parameters(), lr=3e-4), np.random.default_rng(seed), 64
    # cosine decay to 0: the last weights are a settled fit, not one noisy minibatch step's
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs * (len(x) // batch))
    t0 = time.perf_counter()
    for epoch in range(epochs):
        order = rng.permutation(len(x))
        for j in range(0, len(x) - batch + 1, batch):
            idx = order[j:j + batch]
            loss = loss_fn(net(torch.from_numpy(x[idx])), torch.from_numpy(y[idx]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
        print(f"  {label} epoch {epoch + 1}/{epochs}: loss {loss.item():.3f} ({time.perf_counter() - t0:.0f} s)",
              flush=True)


@torch.no_grad()
def predict(net: nn.Module, x: np.ndarray) -> np.ndarray:
    net.eval()
    out = np.concatenate([net(torch.from_numpy(x[j:j + 500])).numpy() for j in range(0, len(x), 500)])
    net.train()
    return out


def play(size: int, split: str, policy, episodes: int, seed: int) -> tuple[float, float]:
    """Mean final distance error and success rate of ``policy(obs, truths) -> actions``."""
    env = ActiveShootingVectorEnv(num_envs=8, size=size, split=split)
    obs, _ = env.reset(seed=seed)
    finals, wins, resetting = [], [], np.zeros(8, dtype=bool)
    while len(finals) < episodes:
        obs, _, term, trunc, info = env.step(policy(obs, ground_truths(env)))
        ended = (term | trunc) & ~resetting      # next-step autoreset: the step after an end is a reset
        finals += [float(info["distance_error"][i]) for i in np.flatnonzero(ended)]
        wins += [bool(info["is_success"][i]) for i in np.flatnonzero(ended)]
        resetting = ended
    env.close()
    return float(np.mean(finals[:episodes])), float(np.mean(wins[:episodes]))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/active-shooting.yaml", help="whose network to probe")
    p.add_argument("--frames", type=int, default=60000)
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--size", type=int, default=84)
    p.add_argument("--face-crop", type=int, default=0,
                   help="train and act on FACExFACE pixels around the face's true place in the frame (what a "
                        "perfect face detector would hand over); 0: off")
    p.add_argument("--crop", type=int, default=0,
                   help="train and act on the central CROPxCROP pixels of each frame (a zoom: the face covers "
                        "size / crop times more pixels); 0: the whole frame")
    p.add_argument("--random", type=float, default=0.5, help="share of random actions on the scripted paths")
    p.add_argument("--max-steps", type=int, default=40)
    p.add_argument("--episodes", type=int, default=80, help="test-people episodes per policy")
    p.add_argument("--bc", action="store_true", help="also clone the scripted controller's actions")
    args = p.parse_args(argv)
    torch.manual_seed(0)
    torch.set_num_threads(1)
    cfg = load_config(args.config)
    t0 = time.perf_counter()
    side = args.face_crop or args.crop or args.size
    if not 0 < side <= args.size:
        p.error(f"--crop / --face-crop {side} must be between 1 and --size {args.size} "
                "(or 0 for the whole frame)")
    o = (args.size - side) // 2
    fovy = ActiveShootingConfig.from_kwargs({"size": args.size}).fovy

    def view(frames: np.ndarray, centres: np.ndarray) -> np.ndarray:
        if args.face_crop:
            return crop_at(frames, centres, side)
        return np.ascontiguousarray(frames[..., o:o + side, o:o + side])

    def view_now(obs: np.ndarray, truths) -> np.ndarray:
        return view(obs, np.array([face_pixel(t, args.size, fovy) for t in truths]))

    x, y, a, cx = collect(args.frames, args.size, "train", 1, args.random, args.max_steps)
    xt, yt, _, cxt = collect(4000, args.size, "test", 99, args.random, args.max_steps)
    x, xt = view(x, cx), view(xt, cxt)
    print(f"{args.frames} training frames and 4000 test-people frames in {time.perf_counter() - t0:.0f} s",
          flush=True)
    space = gym.spaces.Box(0, 255, (3, side, side), np.uint8)
    scale = y.std(0) + 1e-3
    net = QNetwork(space, 6, cfg.network)
    fit(net, x, y / scale, nn.functional.smooth_l1_loss, args.epochs, 0, "pose")
    err = predict(net, xt) * scale - yt
    rmse = np.sqrt((err ** 2).mean(0))
    seen = slice(0, min(4000, len(x)))  # frames it trained on: underfit (low) or does not carry (high)?
    rmse_seen = np.sqrt(((predict(net, x[seen]) * scale - y[seen]) ** 2).mean(0))
    where = "around the face" if args.face_crop else "central"
    part = f" ({side}x{side} {where})" if side < args.size else ""
    print(f"\nnetwork {cfg.network.name} of {args.config}, {args.size}x{args.size}{part}, {args.frames} frames, "
          f"{args.epochs} epochs; test people (and {seen.stop} of its own training frames):")
    print("| quantity | std | RMSE | R^2 | training frames: R^2 |\n|---|---|---|---|---|")
    for name, sd, r, sd_seen, r_seen in zip(NAMES, yt.std(0), rmse, y[seen].std(0), rmse_seen):
        print(f"| {name} | {sd:.3f} | {r:.3f} | {1 - (r / sd) ** 2:.2f} | {1 - (r_seen / sd_seen) ** 2:.2f} |")

    settings = ActiveShootingConfig.from_kwargs({"size": args.size})
    ctrl = ScriptedController(settings)

    def on_predicted_pose(obs, truths):
        out = []
        for f, lat, up, _bearing, sn, cs in predict(net, view_now(obs, truths)) * scale:
            normal = np.array([cs, sn, 0.0]) / max(math.hypot(cs, sn), 1e-6)
            target = np.array([f, lat, up])          # the camera at the origin looking along +x
            out.append(ctrl(GroundTruth(np.zeros(3), 0.0, target - settings.shot_distance * normal, normal, target, "?")))
        return np.array(out)

    stay = play(args.size, "test", lambda o, t: np.full(8, STAY), args.episodes, 12345)
    pred = play(args.size, "test", on_predicted_pose, args.episodes, 12345)
    print(f"\ntest people, {args.episodes} episodes: stay {stay[0]:.3f} m; scripted controller on the predicted "
          f"pose {pred[0]:.3f} m ({pred[0] / stay[0]:.2f}x stay, success {pred[1]:.2f})")
    if args.bc:
        bc = QNetwork(space, 9, cfg.network)
        fit(bc, x, a, nn.functional.cross_entropy, args.epochs, 1, "bc")
        cloned = play(args.size, "test", lambda o, t: predict(bc, view_now(o, t)).argmax(1), args.episodes,
                      12345)
        print(f"behaviour cloning: {cloned[0]:.3f} m ({cloned[0] / stay[0]:.2f}x stay, success {cloned[1]:.2f})")


if __name__ == "__main__":
    main()
