"""Per-decision latency of each world's default network, exported to ONNX, in onnxruntime against
torch, on one core, batch 1 (issue 15): what a controller's board pays per frame.

    .venv/bin/python benchmarks/bench_deploy.py
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnxruntime as ort
import torch

from pixelpilot.config import load_config
from pixelpilot.deploy.onnx import _export, _Positional, observation_spec
from pixelpilot.models import build_q_network

ROOT = Path(__file__).resolve().parents[1]


def img(c, s):
    return gym.spaces.Box(0, 255, (c, s, s), np.uint8)


def worlds():
    """(config, observation space, actions) of each world's default config, without building its env."""
    cfg = lambda name: load_config(ROOT / "configs" / name)  # noqa: E731
    ill, nav, drone, drv = (cfg(n) for n in ("illumination.yaml", "navigation.yaml", "active-shooting.yaml",
                                             "driving.yaml"))
    s = drv.env.kwargs.get("size", 64)
    return [
        ("cartpole", cfg("cartpole.yaml"), gym.spaces.Box(-np.inf, np.inf, (4,), np.float32), 2),
        ("illumination", ill, img(3, ill.task.get("resolution", 32)), 3),
        ("navigation", nav, img(3, nav.env.kwargs["size"]), 4),
        ("active-shooting", drone, img(3, drone.env.kwargs.get("size", 84)), 9),
        ("driving", drv, gym.spaces.Dict({"lidar": img(3, s), "camera": img(9, s)}), 6),
    ]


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
        f"each world's default config (random weights: latency does not depend on them). torch {torch.__version__}, "
        f"onnxruntime {ort.__version__}. Command: `.venv/bin/python benchmarks/bench_deploy.py`.", "",
        "| world | network | input | torch ms | onnxruntime ms | onnxruntime speed-up |", "|---|---|---|---|---|---|",
        *rows,
    ])


if __name__ == "__main__":
    print(main())
