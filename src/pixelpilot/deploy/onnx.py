"""Export a run's greedy Q-network to ONNX, with its observation spec and action names as metadata.

The graph takes the observation exactly as the env emits it, batch first: uint8 ``[B, C, H, W]``
images (the network scales them by 1/255 inside the graph) or float vectors; a dict observation
becomes one input per sensor key, in the space's key order. The output ``q`` is ``[B, n_actions]``;
the greedy action is its argmax. Metadata (``pixelpilot.*`` keys, JSON values): env id, observation
spec (per input: name, shape, dtype), action names, checkpoint step, the run's network config, and
the actuator the world declares (``actuator``: its JSON spec, :mod:`pixelpilot.core.actuators`; null
for a world without one).
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import onnx
import torch
from torch import nn

import pixelpilot
from pixelpilot.core.actuators import action_names, declared_actuator
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_bytes
from pixelpilot.envs import make_env
from pixelpilot.envs.wrappers import applied
from pixelpilot.evaluation.policy import Policy, load_policy
from pixelpilot.runs.folder import find_run

OPSET = 17


class _Positional(nn.Module):
    """The Q-network with one positional tensor per sensor key (ONNX inputs are flat)."""

    def __init__(self, net: nn.Module, keys: list[str] | None):
        super().__init__()
        self.net, self.keys = net, keys

    def forward(self, *xs: torch.Tensor) -> torch.Tensor:
        return self.net(dict(zip(self.keys, xs)) if self.keys else xs[0])


def observation_spec(space: gym.Space) -> list[dict]:
    spaces = dict(space.spaces) if isinstance(space, gym.spaces.Dict) else {"obs": space}
    return [{"name": k, "shape": list(s.shape), "dtype": str(s.dtype)} for k, s in spaces.items()]


def export_onnx(run_dir: str | Path, out: str | Path, checkpoint: str = "latest") -> dict:
    """Write ``out`` (an .onnx file) from the run's ``checkpoint``; returns the metadata written."""
    run_dir, out = find_run(run_dir), Path(out)
    if out.suffix != ".onnx":
        raise PixelpilotError(f"--out {out}: give a file name ending in .onnx")
    if out.is_dir():
        raise PixelpilotError(f"--out {out} is a folder; give a file name ending in .onnx")
    policy: Policy = load_policy(run_dir, "cpu", checkpoint)
    env = make_env(policy.config.env, evaluation=True)
    try:
        space, names = env.observation_space, action_names(env)
        actuator = declared_actuator(env)
    finally:
        env.close()
    spec = observation_spec(space)
    keys = [s["name"] for s in spec] if isinstance(space, gym.spaces.Dict) else None
    model = _Positional(policy.network, keys).eval()
    sample = tuple(torch.as_tensor(np.zeros([1, *s["shape"]], dtype=s["dtype"])) for s in spec)
    inputs = [s["name"] for s in spec]
    axes = {**{n: {0: "batch"} for n in inputs}, "q": {0: "batch"}}
    buf = _export(model, sample, inputs, axes)
    proto = onnx.load_from_string(buf)
    meta = {"env_id": policy.config.env.id, "observation": spec, "action_names": names,
            "checkpoint": checkpoint, "checkpoint_step": policy.step, "run": str(run_dir),
            # what made the model's input from the env's frames (env.wrappers, then the frame stack)
            "wrappers": applied(policy.config.env),
            "network": policy.config.network.model_dump(mode="json"), "pixelpilot_version": pixelpilot.__version__,
            "actuator": actuator.spec() if actuator is not None else None}
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = f"pixelpilot.{key}", json.dumps(value)
    atomic_write_bytes(out, proto.SerializeToString())
    return meta


def _export(model: nn.Module, sample: tuple, inputs: list[str], axes: dict) -> bytes:
    f = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        # the TorchScript exporter: the torch.export one needs onnxscript, which pixelpilot does not ship
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(model, sample, f, input_names=inputs, output_names=["q"], dynamic_axes=axes,
                          opset_version=OPSET, dynamo=False)
    return f.getvalue()


def read_metadata(path: str | Path) -> dict:
    """The ``pixelpilot.*`` metadata of an exported model (JSON values decoded)."""
    proto = onnx.load(str(path), load_external_data=False)
    return {p.key.removeprefix("pixelpilot."): json.loads(p.value) for p in proto.metadata_props
            if p.key.startswith("pixelpilot.")}


__all__ = ["action_names", "export_onnx", "observation_spec", "read_metadata"]
