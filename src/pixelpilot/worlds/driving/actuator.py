"""The car's actuator: paper 004 Table I's throttle, brake and steer per action (CARLA's ranges)."""

from __future__ import annotations

from pixelpilot.core.actuators import TableActuator
from pixelpilot.worlds.driving.vehicle import ACTIONS

CHANNELS = ("throttle", "brake", "steer")


def vehicle_control(env) -> TableActuator:
    c = env.cfg
    return TableActuator(CHANNELS, [list(a) for a in ACTIONS], period_s=c.frames_per_step / c.fps, rest=0)


__all__ = ["CHANNELS", "vehicle_control"]
