"""serve drives the rig: DALI frames to a daliserver-protocol socket, MAVLink setpoints to a vehicle.

All traffic stays on 127.0.0.1. The models are small torch nets exported with pixelpilot's own
exporter and the worlds' own actuator specs; their actions vary with the frame's colour, so a
recorded clip of random colours gives a varied action sequence. Each test then plays the same
actions through the world's own step and checks that every command on the wire decodes (with the
protocol library's decoder) to what the world reached.
"""

from __future__ import annotations

import json
import math
import time
from types import SimpleNamespace

import cv2
import numpy as np
import onnx
import pytest
import torch
from dali.gear.general import DAPC, QueryControlGearPresent
from pymavlink import mavutil
from torch import nn

from pixelpilot.cli import main
from pixelpilot.core.actuators import ACTUATOR_KEY, LadderActuator, actuator_from_spec, declared_actuator
from pixelpilot.deploy.mavlink import MOVE_MASK, TURN_MASK
from pixelpilot.deploy.onnx import _export
from pixelpilot.deploy.peers import DaliBridge, Vehicle
from pixelpilot.deploy.serve import serve
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv
from pixelpilot.worlds.active_shooting.kinematics import apply_action
from pixelpilot.worlds.active_shooting.settings import ActiveShootingConfig
from pixelpilot.worlds.driving.env import DrivingConfig, DrivingEnv
from pixelpilot.worlds.driving.vehicle import ACTIONS
from pixelpilot.worlds.illumination.dataset import VehicleImages
from pixelpilot.worlds.illumination.env import IlluminationEnv
from pixelpilot.worlds.robot.env import RobotConfig, RobotEnv

M = mavutil.mavlink
LEVELS = (0, 80, 160, 254)


class ColourQ(nn.Module):
    """Q_a = -(red - centre_a)^2: the greedy action is the one whose centre is nearest the frame's mean
    red, so frames of random colours use every action."""

    def __init__(self, n_actions: int):
        super().__init__()
        self.register_buffer("centres", (torch.arange(n_actions) + 0.5) / n_actions)

    def forward(self, x):
        red = (x[:, 0].float() / 255.0).mean(dim=(1, 2))
        return -(red[:, None] - self.centres[None]) ** 2


def write_model(path, shape, names, actuator):
    sample = (torch.zeros([1, *shape], dtype=torch.uint8),)
    proto = onnx.load_from_string(_export(ColourQ(len(names)).eval(), sample, ["obs"],
                                          {"obs": {0: "batch"}, "q": {0: "batch"}}))
    meta = {"observation": [{"name": "obs", "shape": list(shape), "dtype": "uint8"}], "action_names": names,
            "actuator": actuator.spec()}
    for k, v in meta.items():
        e = proto.metadata_props.add()
        e.key, e.value = f"pixelpilot.{k}", json.dumps(v)
    path.write_bytes(proto.SerializeToString())
    return path


def clip(path, frames=40, seed=0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 64))
    rng = np.random.default_rng(seed)
    for _ in range(frames):
        writer.write(np.full((64, 64, 3), rng.integers(0, 256, 3), np.uint8))
    writer.release()
    return path


# ------------------------------------------------------------------------------------------ DALI
def lamp_grid_env() -> IlluminationEnv:
    """16 settings (4 levels per lamp), sorted by combined level as the dataset loader sorts them."""
    lamps = np.array([(a, b) for a in LEVELS for b in LEVELS])
    level = lamps.mean(1)
    order = np.lexsort((lamps[:, 1], lamps[:, 0], level))
    lamps, level = lamps[order], level[order]
    images = np.zeros((16, 2, 3, 8, 8), np.uint8)
    images[:, :, :, :4] = (level[:, None, None, None, None]).astype(np.uint8)
    vehicle = VehicleImages("grid", lamps, level.astype(float), images)
    return IlluminationEnv(vehicle_data=[vehicle], quality={"w1": 0.0, "w2": 1.0, "c": -0.3, "sigma": 1e9},
                           step_size=3, episode_length=100)


def test_dali_frames_decode_to_the_lamp_levels_the_world_steps_to(tmp_path):
    env = lamp_grid_env()
    act = declared_actuator(env)
    assert isinstance(act, LadderActuator) and act.channels == ("lamp1", "lamp2") and act.moves == [-3, 0, 3]
    model = write_model(tmp_path / "lamps.onnx", (3, 8, 8), ["decrease", "no action", "increase"], act)
    bridge = DaliBridge(present=(5, 9))
    lines: list[str] = []
    try:
        n = serve(model, str(clip(tmp_path / "clip.avi")), send=f"dali://127.0.0.1:{bridge.port}", lamps="5,9",
                  say=lines.append)
    finally:
        time.sleep(0.05)
        bridge.close()
    assert n == 40
    frames = bridge.commands
    # both lamps asked whether they are there, then DAPC only
    assert [type(c) for c in frames[:2]] == [QueryControlGearPresent] * 2
    assert all(isinstance(c, DAPC) for c in frames[2:])
    # the world's own step from the middle of the ladder, on the actions serve decided
    actions = [json.loads(x)["action"] for x in lines]
    env.reset(seed=0)
    env._index = 16 // 2  # serve's start: the ladder's middle
    levels = {5: int(env.data.lamps[0, env._index, 0]), 9: int(env.data.lamps[0, env._index, 1])}
    expected = [(5, levels[5]), (9, levels[9])]
    assert len(set(actions)) == 3  # the clip makes the model use all three actions
    for a in actions:
        _, _, _, _, info = env.step(a)
        for addr, key in ((5, "lamp1"), (9, "lamp2")):
            if info[key] != levels[addr]:
                levels[addr] = info[key]
                expected.append((addr, info[key]))
    assert [(c.destination.address, c.power) for c in frames[2:]] == expected


def test_lamp_commands_in_the_printed_line_follow_the_ladder(tmp_path):
    env = lamp_grid_env()
    model = write_model(tmp_path / "lamps.onnx", (3, 8, 8), ["decrease", "no action", "increase"],
                        declared_actuator(env))
    lines: list[str] = []
    serve(model, str(clip(tmp_path / "clip.avi", 12)), say=lines.append)
    ladder = actuator_from_spec(declared_actuator(env).spec())
    for d in map(json.loads, lines):
        assert d["command"] == ladder.command(d["action"])


@pytest.mark.parametrize("argv, match", [
    (["--send", "dali://127.0.0.1:PORT", "--lamps", "5,64"], "'64' is out of range"),
    (["--send", "dali://127.0.0.1:PORT", "--lamps", "5"], "give two DALI addresses"),
    (["--send", "dali://127.0.0.1:PORT", "--lamps", "g16,1"], "'g16' is out of range"),
    (["--send", "dali://127.0.0.1:PORT", "--lamps", "5,7"], "no control gear answers at short address 7"),
    (["--send", "dali://127.0.0.1:1", "--lamps", "5,9"], "the DALI interface does not answer"),
    (["--send", "dali+usb:///dev/x", "--lamps", "5,9"], "is not one of daliserver"),
    (["--send", "udp://127.0.0.1:9000", "--lamps", "5,9"], "only a dali:// target drives lamps"),
    (["--send", "mavlink+udp://127.0.0.1:PORT"], "this bus carries forward_m"),
    (["--send", "mavlink+tcp://127.0.0.1:5760"], "write mavlink+udp://HOST:PORT"),
    (["--send", "mavlink+udp://127.0.0.1:99999"], "write mavlink+udp://HOST:PORT"),
    (["--send", "can://bus0"], "write udp://HOST:PORT"),
])
def test_bad_rig_targets_are_one_line_and_exit_2(tmp_path, capsys, argv, match):
    model = write_model(tmp_path / "lamps.onnx", (3, 8, 8), ["decrease", "no action", "increase"],
                        declared_actuator(lamp_grid_env()))
    bridge = DaliBridge(present=(5, 9))
    argv = [a.replace("PORT", str(bridge.port)) for a in argv]
    try:
        code = main(["serve", "--model", str(model), "--source", str(clip(tmp_path / "c.avi", 3)), *argv])
    finally:
        bridge.close()
    err = capsys.readouterr().err.strip()
    assert code == 2 and match in err and err.count("\n") == 0, err


# --------------------------------------------------------------------------------------- MAVLink
DRONE_NAMES = ["forward", "backward", "left", "right", "up", "down", "rotate_left", "rotate_right", "stay"]


@pytest.fixture(scope="module")
def drone_model(tmp_path_factory):
    assert ActiveShootingEnv.metadata[ACTUATOR_KEY] is not None
    act = declared_actuator(SimpleNamespace(metadata=ActiveShootingEnv.metadata,
                                            settings=ActiveShootingConfig.from_kwargs({})))
    root = tmp_path_factory.mktemp("drone-model")
    return write_model(root / "drone.onnx", (3, 16, 16), DRONE_NAMES, act), clip(root / "clip.avi", 60, seed=4)


def world_delta(msg, yaw: float, period: float) -> tuple[np.ndarray, float]:
    """A body-frame setpoint in the world's frame: (x, y, z offset, yaw change counter-clockwise)."""
    assert msg.coordinate_frame == M.MAV_FRAME_BODY_OFFSET_NED
    c, s = math.cos(yaw), math.sin(yaw)
    xy = msg.x * np.array([c, s]) + msg.y * np.array([s, -c])  # forward, right (world y points left)
    turn = -msg.yaw_rate * period if msg.type_mask == TURN_MASK else 0.0
    return np.array([xy[0], xy[1], -msg.z]), turn


def test_mavlink_setpoints_decode_to_the_drone_worlds_step(drone_model):
    model, video = drone_model
    vehicle = Vehicle(mode=4)  # GUIDED
    lines: list[str] = []
    try:
        serve(model, str(video), send=f"mavlink+udp://127.0.0.1:{vehicle.port}", say=lines.append)
    finally:
        vehicle.close()
    actions = [json.loads(x)["action"] for x in lines]
    assert len(actions) == 60 and len(set(actions)) == 9, actions
    sent = [m for _, m in vehicle.setpoints]
    assert len(sent) == 61 and vehicle.heartbeats >= 1  # one per decision, then the hold at the end
    s = ActiveShootingConfig.from_kwargs({})
    pos, yaw = np.array([0.0, 0.0, 1.5]), 0.4
    for a, msg in zip(actions, sent):
        assert msg.type_mask in (MOVE_MASK, TURN_MASK)
        new_pos, new_yaw = apply_action(pos, yaw, a, s)
        d, turn = world_delta(msg, yaw, s.action_duration)
        np.testing.assert_allclose(d, new_pos - pos, atol=1e-6)
        assert math.isclose(math.remainder(yaw + turn - new_yaw, 2 * math.pi), 0.0, abs_tol=1e-6)
        pos, yaw = new_pos, new_yaw
    hold = sent[-1]
    assert hold.type_mask == MOVE_MASK and (hold.x, hold.y, hold.z) == (0.0, 0.0, 0.0)


def test_a_vehicle_not_in_guided_mode_is_refused(drone_model, capsys):
    model, video = drone_model
    vehicle = Vehicle(mode=5)  # LOITER
    try:
        code = main(["serve", "--model", str(model), "--source", str(video),
                     "--send", f"mavlink+udp://127.0.0.1:{vehicle.port}"])
    finally:
        vehicle.close()
    err = capsys.readouterr().err.strip()
    assert code == 2 and "in LOITER mode, not GUIDED" in err and err.count("\n") == 0
    assert vehicle.setpoints == []  # nothing was commanded


def test_interruption_and_a_stalled_camera_send_the_hold(drone_model):
    model, video = drone_model
    vehicle = Vehicle(mode=4)
    said: list[float] = []

    def say(line):
        said.append(time.monotonic())
        if len(said) == 3:
            time.sleep(0.8)  # the camera stalls longer than stall_s (0.5 s)
        if len(said) == 5:
            raise KeyboardInterrupt

    try:
        with pytest.raises(KeyboardInterrupt):
            serve(model, str(video), send=f"mavlink+udp://127.0.0.1:{vehicle.port}", say=say)
    finally:
        vehicle.close()
    def is_hold(m):
        return m.type_mask == MOVE_MASK and (m.x, m.y, m.z) == (0.0, 0.0, 0.0)

    # decisions 1-3, the watchdog's hold during the stall, decisions 4-5, the hold on interrupt
    assert len(vehicle.setpoints) == 7
    (t_stall, stall_hold), (_, last) = vehicle.setpoints[3], vehicle.setpoints[-1]
    assert is_hold(stall_hold) and is_hold(last)
    assert said[2] + 0.4 < t_stall < said[2] + 0.8  # after stall_s without a decision, before the next frame


def test_the_car_and_the_robot_declare_their_commands():
    car = declared_actuator(SimpleNamespace(metadata=DrivingEnv.metadata, cfg=DrivingConfig.from_kwargs({})))
    assert car.channels == ("throttle", "brake", "steer") and car.period_s == pytest.approx(3 / 20)
    assert [tuple(car.command(a).values()) for a in range(6)] == list(ACTIONS)  # paper 004 Table I
    assert car.reset() == {"throttle": 0.0, "brake": 1.0, "steer": 0.0}
    robot = declared_actuator(SimpleNamespace(metadata=RobotEnv.metadata, cfg=RobotConfig.from_kwargs({})))
    assert robot.command(0) == {"set_speed_step_kmh": 5.0, "lane_change": 0.0, "stop": 0.0}
    assert robot.command(2)["lane_change"] == 1.0 and robot.command(4)["set_speed_step_kmh"] == -5.0
    # a spec survives the JSON of the ONNX metadata
    assert actuator_from_spec(json.loads(json.dumps(car.spec()))).spec() == car.spec()
