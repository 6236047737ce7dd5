"""Per-decision latency of each world's default network, exported to ONNX, in onnxruntime against
torch, on one core, batch 1 (issue 15): what a controller's board pays per frame.

    .venv/bin/python benchmarks/bench_deploy.py
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnxruntime as ort
import torch

import pixelpilot.core.gl  # noqa: F401  (sets MUJOCO_GL before mujoco's first import, so the script runs alone)
from pixelpilot.config import load_config
from pixelpilot.deploy.onnx import _export, _Positional, observation_spec
from pixelpilot.envs import make_env
from pixelpilot.models import build_q_network

ROOT = Path(__file__).resolve().parents[1]


# (world, config, env kwargs the task sets): illumination's task renders its camera at the task's resolution
WORLDS = [("cartpole", "cartpole.yaml"), ("illumination", "illumination.yaml"), ("navigation", "navigation.yaml"),
          ("active-shooting", "active-shooting.yaml"), ("driving", "driving.yaml"), ("robot", "robot.yaml")]


def worlds():
    """(name, config, observation space, actions) of each world's default config: the spaces of its
    evaluation env, as ``pixelpilot export`` sees them (a space written by hand here drifted from the
    world: the drone's rangefinder and face view came in and its ``network.encoders`` no longer fit)."""
    out = []
    for name, file in WORLDS:
        cfg = load_config(ROOT / "configs" / file)
        if "resolution" in cfg.task:
            res = {"resolution": cfg.task["resolution"]}
            cfg = cfg.model_copy(update={"env": cfg.env.model_copy(update={
                "kwargs": {**cfg.env.kwargs, **res}, "eval_kwargs": {**cfg.env.eval_kwargs, **res}})})
        env = make_env(cfg.env, evaluation=True)
        try:
            out.append((name, cfg, env.observation_space, int(env.action_space.n)))
        finally:
            env.close()
    return out


def median_ms(fn, n=200) -> float:
    for _ in range(20):
        fn()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def main() -> str:
    torch.set_num_threads(1)
    rows = []
    for name, cfg, space, n in worlds():
        net = build_q_network(space, gym.spaces.Discrete(n), cfg.network, dueling=cfg.agent.dueling).eval()
        spec = observation_spec(space)
        keys = [x["name"] for x in spec] if isinstance(space, gym.spaces.Dict) else None
        model = _Positional(net, keys).eval()
        sample = tuple(torch.as_tensor(np.zeros([1, *x["shape"]], dtype=x["dtype"])) for x in spec)
        buf = _export(model, sample, [x["name"] for x in spec], {x["name"]: {0: "batch"} for x in spec})
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        sess = ort.InferenceSession(buf, opts, providers=["CPUExecutionProvider"])
        feeds = {x["name"]: s.numpy() for x, s in zip(spec, sample)}

        def torch_call():
            with torch.inference_mode():
                model(*sample).argmax(1)

        t_ms = median_ms(torch_call)
        o_ms = median_ms(lambda: sess.run(["q"], feeds)[0].argmax(1))
        shape = " + ".join("x".join(map(str, x["shape"])) for x in spec)
        rows.append(f"| {name} | `{cfg.network.name}` | {shape} | {t_ms:.3f} | {o_ms:.3f} | {t_ms / o_ms:.2f}x |")
        print(rows[-1], flush=True)
    return "\n".join([
        "Per-decision latency, batch 1, one thread each, median of 200 calls after 20 warm-ups; the network of "
        "each world's default config on its evaluation env's observations, every sensor (random weights: latency "
        f"does not depend on them). torch {torch.__version__}, "
        f"onnxruntime {ort.__version__}; load average {os.getloadavg()[0]:.0f} when the section was written (a shared "
        "machine: the timings are not a quiet core's). Command: `.venv/bin/python benchmarks/bench_deploy.py`.", "",
        "| world | network | input | torch ms | onnxruntime ms | onnxruntime speed-up |", "|---|---|---|---|---|---|",
        *rows,
    ])


if __name__ == "__main__":
    import argparse

    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()   # --help, and no stray arguments
    print(main())
