"""The ego car: paper 004 Table I's six actions and a kinematic bicycle model.

Controls are CARLA's ``VehicleControl`` ranges: throttle and brake in [0, 1], steer in [-1, 1]
(negative = left, as in CARLA). The model (centre of gravity reference, Rajamani 2012, eq. 2.28):

    beta  = atan(l_r / L * tan(delta))
    x'    = v cos(yaw + beta),  y' = v sin(yaw + beta),  yaw' = v / l_r * sin(beta)
    v'    = throttle_accel * throttle - brake_decel * brake - rolling - drag * v^2   (v >= 0)
    delta' = (steer * max_steer - delta) / steer_time_constant

integrated with explicit Euler at the simulation rate (20 Hz in the paper), speed first: each frame
uses the new speed to move. Choices where the paper says nothing (CARLA's Tesla Model 3 physics are
not published in the paper): wheelbase 2.875 m, l_r = L / 2, max steer 35 degrees (CARLA's model has
70 degrees for the front wheels, which makes 25 % steer a 9 m circle; with 35 degrees 25 % steer is
an 18.7 m circle and 50 % a 9.1 m circle), 3.5 m/s^2 at full throttle, 8 m/s^2 at full brake,
0.1 m/s^2 rolling resistance and drag 0.0022 1/m: 60 % throttle alone reaches about 108 km/h, so
holding the 34 km/h that r_speed favours takes braking. Steering follows the command with a 0.1 s lag.
In CARLA y points right and positive steer turns right; here y points left (MuJoCo), so positive steer
turns the car clockwise (to the right), as in CARLA.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Paper 004 Table I: (throttle, brake, steer) per action.
ACTIONS: tuple[tuple[float, float, float], ...] = (
    (0.0, 1.0, 0.0),     # 0 slow down with 100 % brake, zero steer
    (0.6, 0.0, 0.0),     # 1 drive forward with 60 % throttle
    (0.6, 0.0, -0.25),   # 2 ... and 25 % left steer
    (0.6, 0.0, 0.25),    # 3 ... and 25 % right steer
    (0.6, 0.0, -0.5),    # 4 ... and 50 % left steer
    (0.6, 0.0, 0.5),     # 5 ... and 50 % right steer
)
ACTION_NAMES = ("brake", "forward", "forward_left_25", "forward_right_25", "forward_left_50", "forward_right_50")
EGO_DIMENSIONS = (4.7, 1.85, 1.5)   # length, width, height in metres (about a Tesla Model 3)


@dataclass(frozen=True)
class BicycleParams:
    wheelbase: float = 2.875
    rear_fraction: float = 0.5          # l_r / L
    max_steer_deg: float = 35.0
    steer_time_constant: float = 0.1    # s
    throttle_accel: float = 3.5         # m/s^2 at full throttle
    brake_decel: float = 8.0            # m/s^2 at full brake
    rolling: float = 0.1                # m/s^2 while moving
    drag: float = 0.0022                # 1/m: v' -= drag * v^2


@dataclass
class EgoState:
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    v: float = 0.0          # m/s, >= 0
    delta: float = 0.0      # front wheel angle, rad (positive = left, the MuJoCo sense)


def longitudinal_accel(v: float | np.ndarray, throttle, brake, p: BicycleParams):
    """v' of the model for speed v (m/s); rolling resistance only while moving."""
    v = np.asarray(v, dtype=np.float64)
    return (p.throttle_accel * throttle - p.brake_decel * brake - p.rolling * (v > 0) - p.drag * v * v)


def slip_angle(delta: float, p: BicycleParams) -> float:
    """beta: the angle between the car's heading and its velocity for a front wheel angle ``delta`` (rad)."""
    return float(np.arctan(p.rear_fraction * np.tan(delta)))


def path_curvature(delta: float, p: BicycleParams) -> float:
    """Curvature (1/m, positive to the left) of the path the car drives at a front wheel angle ``delta``:
    yaw rate / speed = sin(beta) / l_r."""
    return float(np.sin(slip_angle(delta, p)) / (p.rear_fraction * p.wheelbase))


def bicycle_step(st: EgoState, throttle: float, brake: float, steer: float, dt: float,
                 p: BicycleParams) -> EgoState:
    """One Euler step of the kinematic bicycle; returns the new state."""
    v = max(0.0, st.v + float(longitudinal_accel(st.v, throttle, brake, p)) * dt)
    target = -float(steer) * np.deg2rad(p.max_steer_deg)          # CARLA: +steer = right = clockwise
    delta = st.delta + (target - st.delta) * min(1.0, dt / p.steer_time_constant)
    lr = p.rear_fraction * p.wheelbase
    beta = slip_angle(delta, p)
    x = st.x + v * np.cos(st.yaw + beta) * dt
    y = st.y + v * np.sin(st.yaw + beta) * dt
    yaw = st.yaw + v / lr * np.sin(beta) * dt
    return EgoState(x=float(x), y=float(y), yaw=float(yaw), v=float(v), delta=float(delta))


__all__ = ["ACTIONS", "ACTION_NAMES", "BicycleParams", "EGO_DIMENSIONS", "EgoState", "bicycle_step",
           "longitudinal_accel", "path_curvature", "slip_angle"]
