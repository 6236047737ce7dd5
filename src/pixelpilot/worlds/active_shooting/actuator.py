"""The drone's actuator: each action as MAVLink's body frame sees it (x forward, y right, z down).

A move is the offset the world's step applies (paper 2.1: 0.3 m/s for 0.3 s = 0.09 m, down 0.045 m);
a turn is the world's yaw rate held for one decision (10 deg/s for 0.3 s = 3 degrees). The world's
yaw is counter-clockwise seen from above, MAVLink's clockwise: rotate_left is a negative yaw rate.
"""

from __future__ import annotations

from pixelpilot.core.actuators import BODY_CHANNELS, TableActuator


def body_frame(env) -> TableActuator:
    s = env.settings
    move, down, _ = s.step_lengths
    rate = float(s.yaw_rate)
    commands = [
        (move, 0.0, 0.0, 0.0),    # forward
        (-move, 0.0, 0.0, 0.0),   # backward
        (0.0, -move, 0.0, 0.0),   # left
        (0.0, move, 0.0, 0.0),    # right
        (0.0, 0.0, -move, 0.0),   # up
        (0.0, 0.0, down, 0.0),    # down
        (0.0, 0.0, 0.0, -rate),   # rotate_left
        (0.0, 0.0, 0.0, rate),    # rotate_right
        (0.0, 0.0, 0.0, 0.0),     # stay
    ]
    return TableActuator(BODY_CHANNELS, commands, period_s=float(s.action_duration), rest=8)


__all__ = ["body_frame"]
