"""A minimal field loop: frames from a camera or a video file -> the exported Q-network -> actions.

``OnnxPolicy`` runs a model written by ``pixelpilot export`` in onnxruntime (one thread by default:
the controller's board is small). ``serve`` reads frames with OpenCV's ``VideoCapture`` (a device
index such as ``0``, or a video file), converts BGR to RGB, resizes to the model's input and
reorders to CHW uint8, and prints one line per frame: the frame index, the action's index and name,
the decision latency. Where the model carries its world's actuator (``pixelpilot.actuator``
metadata, :mod:`pixelpilot.core.actuators`), serve keeps the actuator's state (the current lamp
setting) and adds each decision's rig command to the line. ``send`` also delivers each decision
(:mod:`pixelpilot.deploy.send`): the JSON line over ``udp://`` or ``tcp://``, or the command on the
rig's bus (``dali://``, ``mavlink+udp://``); the line then says ``wire_ms``, the time from the frame
read to the bytes handed to the bus. Single-image models only (a dict of sensors needs its own
reader).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort

from pixelpilot.core.actuators import Actuator, LadderActuator, actuator_from_spec
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.deploy.onnx import read_metadata
from pixelpilot.deploy.send import check_target, open_sender


_ORT_TYPES = {"uint8": "tensor(uint8)", "float32": "tensor(float)", "float64": "tensor(double)",
              "int64": "tensor(int64)", "int32": "tensor(int32)"}
MAX_SIDE = 8192  # a camera frame's side: a larger declared input is no camera model


def _meta_error(path: Path, problem: str) -> PixelpilotError:
    return PixelpilotError(f"--model {path}: {problem}; the file's pixelpilot metadata does not match its graph "
                           "(edited or from elsewhere): export it again with pixelpilot export")


def check_metadata(meta: dict, session, path: Path) -> None:
    """The metadata serve reads (observation spec, action names) against the graph it will run, all
    before the first frame: names, shapes and dtypes of the inputs, the ``q`` output, one name per action."""
    spec = meta.get("observation")
    if not isinstance(spec, list) or not spec or not all(isinstance(s, dict) for s in spec):
        raise _meta_error(path, "'observation' is not a list of inputs")
    graph_inputs = {i.name: i for i in session.get_inputs()}
    if [s.get("name") for s in spec] != list(graph_inputs):
        raise _meta_error(path, f"'observation' names {[s.get('name') for s in spec]!r} but the graph's inputs are "
                                f"{list(graph_inputs)!r}")
    for s in spec:
        shape, dtype, node = s.get("shape"), s.get("dtype"), graph_inputs[s["name"]]
        if not isinstance(shape, list) or not all(type(d) is int and 1 <= d <= MAX_SIDE for d in shape):
            raise _meta_error(path, f"input {s['name']!r} has shape {shape!r}, not a list of sizes 1 to {MAX_SIDE}")
        graph_shape = list(node.shape)[1:]
        if len(graph_shape) != len(shape) or any(isinstance(g, int) and g != d for g, d in zip(graph_shape, shape)):
            raise _meta_error(path, f"input {s['name']!r} is declared {shape} but the graph takes {graph_shape}")
        if _ORT_TYPES.get(dtype) != node.type:
            raise _meta_error(path, f"input {s['name']!r} is declared {dtype!r} but the graph takes {node.type}")
    outputs = {o.name: o for o in session.get_outputs()}
    if "q" not in outputs:
        raise _meta_error(path, f"the graph has no output 'q' (it has {list(outputs)!r})")
    q_shape = list(outputs["q"].shape)
    names = meta.get("action_names")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) and len(n) <= 200 for n in names):
        raise _meta_error(path, "'action_names' is not a list of names")
    if len(q_shape) != 2 or (isinstance(q_shape[1], int) and q_shape[1] != len(names)):
        raise _meta_error(path, f"{len(names)} action names but the graph's q output is {q_shape}")


class OnnxPolicy:
    def __init__(self, path: str | Path, threads: int = 1):
        path = Path(path)
        if not path.is_file():
            raise PixelpilotError(f"--model {path}: no such file; pass a model written by pixelpilot export")
        try:
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = opts.inter_op_num_threads = threads
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnx/onnxruntime raise their own types for a damaged file
            raise PixelpilotError(f"--model {path}: not a loadable ONNX model ({type(exc).__name__}); "
                                  "export it again with pixelpilot export") from None
        try:
            self.meta = read_metadata(path)
        except Exception as exc:  # a metadata value that is not JSON, or a file onnx cannot parse
            raise _meta_error(path, f"its metadata does not read ({type(exc).__name__})") from None
        if "observation" not in self.meta:
            raise PixelpilotError(f"--model {path}: no pixelpilot metadata; export it with pixelpilot export")
        check_metadata(self.meta, self.session, path)
        self.inputs = [s["name"] for s in self.meta["observation"]]
        self.action_names = self.meta["action_names"]
        spec = self.meta.get("actuator")
        self.actuator: Actuator | None = actuator_from_spec(spec) if spec is not None else None

    def q_values(self, obs) -> np.ndarray:
        feeds = obs if isinstance(obs, dict) else {self.inputs[0]: obs}
        return self.session.run(["q"], {k: np.ascontiguousarray(feeds[k]) for k in self.inputs})[0]

    def act(self, obs) -> np.ndarray:
        return self.q_values(obs).argmax(axis=1)


def frame_to_obs(frame_bgr: np.ndarray, shape: list[int]) -> np.ndarray:
    """An OpenCV BGR frame -> the model's uint8 [1, C, H, W] input (RGB, resized; C=1: grey)."""
    c, h, w = shape
    img = cv2.resize(frame_bgr, (w, h), interpolation=cv2.INTER_AREA)
    if c == 1:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)[:, :, None]
    elif c == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    else:
        raise PixelpilotError(f"the model takes {c} channels; serve reads one camera image (1 or 3 channels)")
    return np.ascontiguousarray(img.transpose(2, 0, 1))[None]


MAX_CAMERA = 1023  # V4L2 numbers its devices /dev/video0..; OpenCV takes a C int


def check_source(source: str) -> None:
    """A camera index in range or an existing video file (or a stream URL), before anything is opened."""
    if source.isdigit() and int(source) > MAX_CAMERA:
        raise PixelpilotError(f"--source {source}: a camera index is 0 to {MAX_CAMERA} (0 is the first camera); "
                              "pass an index or a video file")
    if not source.isdigit() and "://" not in source and not Path(source).is_file():
        raise PixelpilotError(f"--source {source}: cannot open it: no such video file, nor a camera index; pass 0 for the "
                              "first camera or an existing video file")


def _open(source: str) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(int(source)) if source.isdigit() else cv2.VideoCapture(source)
    if not cap.isOpened():
        raise PixelpilotError(f"--source {source}: cannot open it as a camera index or a video file")
    return cap


def _rig_actuator(policy: OnnxPolicy, model, send: str | None, channels) -> Actuator | None:
    """The model's actuator; a bus target needs one whose command has the channels it carries."""
    act = policy.actuator
    if channels is None:
        return act
    if act is None or tuple(act.channels) != tuple(channels):
        has = ", ".join(act.channels) if act is not None else "no actuator"
        raise PixelpilotError(f"--send {send}: this bus carries {', '.join(channels)}; the model's world declares "
                              f"{has} (export it again, or send udp:// JSON lines)")
    return act


def _check_model(policy: OnnxPolicy, model) -> list[int]:
    spec = policy.meta["observation"]
    if len(spec) != 1 or len(spec[0]["shape"]) != 3 or spec[0]["dtype"] != "uint8":
        raise PixelpilotError(f"--model {model}: serve drives single-camera models (uint8 CHW); this one takes "
                              f"{[s['name'] for s in spec]}")
    if policy.actuator is not None and policy.actuator.n_actions != len(policy.action_names):
        raise PixelpilotError(f"--model {model}: its actuator has {policy.actuator.n_actions} actions and the "
                              f"network {len(policy.action_names)}; export it again")
    return spec[0]["shape"]


def serve(model: str | Path, source: str, max_frames: int | None = None, say: Callable[[str], None] = print,
          send: str | None = None, lamps: str | None = None) -> int:
    """Run the loop until the source ends (or ``max_frames``); returns the frames decided. ``send``: also
    deliver each decision (JSON line or rig command); ``lamps``: the two DALI addresses of ``dali://``."""
    # a malformed target is refused before the model or the camera is opened
    channels = check_target(send, lamps) if send is not None else None
    check_source(source)
    policy = OnnxPolicy(model)
    shape = _check_model(policy, model)
    actuator = _rig_actuator(policy, model, send, channels)
    cap = _open(source)
    sender = None
    n = 0
    try:
        sender = open_sender(send, lamps) if send is not None else None
        if actuator is not None:
            start = actuator.reset()
            if sender is not None and isinstance(actuator, LadderActuator):
                sender.deliver({"frame": None, "command": start})  # the rig starts where serve assumes it is
        while max_frames is None or n < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            t = time.perf_counter()
            a = int(policy.act(frame_to_obs(frame, shape))[0])
            ms = (time.perf_counter() - t) * 1e3
            name = policy.action_names[a] if a < len(policy.action_names) else str(a)
            decision = {"frame": n, "action": a, "name": name, "ms": round(ms, 3)}
            if actuator is not None:
                decision["command"] = actuator.command(a)
            if sender is not None:
                sender.deliver(decision)
                decision["wire_ms"] = round((time.perf_counter() - t) * 1e3, 3)
            say(json.dumps(decision))
            n += 1
    finally:
        cap.release()
        if sender is not None:
            sender.close()  # a MAVLink vehicle is told to hold position, also on Ctrl-C
    if n == 0:
        raise PixelpilotError(f"--source {source}: no frame could be read")
    return n


__all__ = ["OnnxPolicy", "check_metadata", "check_source", "frame_to_obs", "serve"]
