"""The robot's actuator: paper 003's actions are set-point changes, not pedals (section 2.4).

Each action is the command its motion rule gives the robot's own speed and lane controller: a set
speed step in km/h (forward +5, decelerate -5), a lane change (-1 left, +1 right) or a stop (brake
at the robot's limit until standing). The controller on the robot keeps the set speed and the lane,
as the world's :mod:`pixelpilot.worlds.robot.motion` does.
"""

from __future__ import annotations

from pixelpilot.core.actuators import TableActuator
from pixelpilot.worlds.robot.motion import MotionParams

CHANNELS = ("set_speed_step_kmh", "lane_change", "stop")


def setpoints(env) -> TableActuator:
    c = env.cfg
    step = float(MotionParams().step_kmh)  # the env keeps paper 003's 5 km/h step
    commands = [(step, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, 1), (-step, 0, 0)]
    return TableActuator(CHANNELS, commands, period_s=c.frames_per_step / c.fps, rest=3)


__all__ = ["CHANNELS", "setpoints"]
