"""The robot's five actions and speed rules (paper 003 section 2.4), as pure functions.

Actions (``ACTION_NAMES``): 0 forward (set speed +5 km/h), 1 left (one lane left), 2 right (one lane
right), 3 stop (brake at the robot's limit ``a_max`` until standing), 4 decelerate (set speed
-5 km/h). The set speed stays in [30, 80] km/h ("the range of the actor's acceleration is between 30
and 80 kph"). The robot's speed follows the set speed within ``accel`` / ``decel`` and, behind a robot
ahead in its lane, the Intelligent Driver Model's gap keeping ("the actor automatically modifies the
acceleration ... in a certain separation"), bounded by the braking limit. While stopped (after
``stop``) the robot stands until the agent chooses forward or decelerate, which release it at the
set speed. Lane changes move the robot sideways at ``lateral_speed``, no steeper than
``max_heading_deg`` to the lane (:func:`lateral_step`): a standing robot does not slide sideways.
A lane change is made only where it is safe (:func:`lane_change_safe`, MOBIL's safety criterion, on by
default with ``lane_change_check``): the paper is silent on lane changes, and a robot that keeps its
gap and stops by itself is taken to check its blind spot too; a change asked for into a robot passing
alongside, or one that turns unsafe before the robot's centre is in the new lane, is called off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pixelpilot.worlds.driving.traffic import IDMParams, idm_acceleration

ACTION_NAMES = ("forward", "left", "right", "stop", "decelerate")
FORWARD, LEFT, RIGHT, STOP, DECELERATE = range(5)


@dataclass(frozen=True)
class MotionParams:
    min_kmh: float = 30.0           # paper 003: 30-80 kph
    max_kmh: float = 80.0
    step_kmh: float = 5.0           # paper 003: 5 kph per forward / decelerate
    accel: float = 2.0              # m/s^2 towards a higher set speed (not in the paper)
    decel: float = 3.0              # m/s^2 towards a lower set speed (not in the paper)
    a_max: float = 6.0              # m/s^2, the hardest braking (stop); 6.5 m from 30 km/h is 5.3 m/s^2
    lateral_speed: float = 1.5      # m/s sideways during a lane change
    max_heading_deg: float = 15.0   # the steepest angle to the lane while changing (not in the paper): a
                                    # wheeled robot cannot slide sideways, so a standing one waits and a slow
                                    # one changes lanes slower (lateral speed <= v tan(max_heading))
    idm: IDMParams = IDMParams(a_max=2.0, b_comf=3.0, time_gap=1.2, s0=3.0, b_max=6.0)
    lane_change_check: bool = True  # change lanes only where MOBIL's safety criterion holds (not in the paper)
    b_safe: float = 3.0             # m/s^2: the most the new follower (and the robot itself) may have to brake
    min_gap: float = 2.0            # m bumper to bumper to the new leader and follower


@dataclass
class MotionState:
    v: float                # m/s
    v_set: float            # m/s, in [min_kmh, max_kmh]
    lane: int               # target lane (index into the road's lane_d)
    stopping: bool = False


def apply_action(st: MotionState, action: int, lanes: int, p: MotionParams) -> MotionState:
    """The state after the agent's action (before the speed update); lanes: forward lanes 0..lanes-1."""
    step, lo, hi = p.step_kmh / 3.6, p.min_kmh / 3.6, p.max_kmh / 3.6
    v_set, lane, stopping = st.v_set, st.lane, st.stopping
    standing = st.v <= 0.0
    if action == FORWARD:
        v_set, stopping = v_set + step, stopping and not standing
    elif action == DECELERATE:
        v_set, stopping = v_set - step, stopping and not standing
    elif action == LEFT:
        lane = min(lane + 1, lanes - 1)
    elif action == RIGHT:
        lane = max(lane - 1, 0)
    elif action == STOP:
        stopping = True
    return MotionState(v=st.v, v_set=float(np.clip(v_set, lo, hi)), lane=lane, stopping=stopping)


def longitudinal_accel(st: MotionState, gap: float, v_lead: float, p: MotionParams) -> float:
    """The robot's acceleration: full braking while stopping, else the set-speed tracker capped by
    IDM gap keeping behind the robot ahead (``gap`` bumper to bumper, inf if none)."""
    if st.stopping:
        return -p.a_max if st.v > 0 else 0.0
    track = float(np.clip((st.v_set - st.v) / 0.5, -p.decel, p.accel))   # reach the set speed in ~0.5 s
    if np.isfinite(gap):
        keep = float(idm_acceleration(np.array([st.v]), np.array([st.v_set]), np.array([max(gap, 0.01)]),
                                      np.array([v_lead]), p.idm)[0])
        track = min(track, keep)
    return float(max(track, -p.a_max))


def speed_step(st: MotionState, accel: float, dt: float) -> float:
    return max(0.0, st.v + accel * dt)


def lateral_step(d: float, target: float, v: float, dt: float, p: MotionParams) -> float:
    """The sideways move of one frame towards the target lane's offset: at most ``lateral_speed`` and at
    most what the heading limit allows at speed ``v`` (none while standing)."""
    rate = min(p.lateral_speed, max(v, 0.0) * float(np.tan(np.radians(p.max_heading_deg))))
    return float(np.clip(target - d, -rate * dt, rate * dt))


def lane_change_safe(ds, v_other, v0_other, v: float, v_set: float, length: float, p: MotionParams,
                     other_idm: IDMParams) -> bool:
    """MOBIL's safety criterion (Kesting et al. 2007) for the robot entering a lane whose robots are at
    along-road offsets ``ds`` (centre to centre, + ahead; all same-direction robots in that lane) with
    speeds ``v_other`` and desired speeds ``v0_other``: bumper gaps to the new leader and follower of
    at least ``min_gap``, and neither the new follower (its IDM behind the robot at ``v``) nor the
    robot (its IDM behind the new leader) has to brake harder than ``b_safe``."""
    ds, v_other, v0_other = (np.asarray(x, dtype=np.float64).reshape(-1) for x in (ds, v_other, v0_other))
    gap = np.abs(ds) - length
    if np.any(gap < p.min_gap):
        return False
    ahead, behind = np.flatnonzero(ds > 0), np.flatnonzero(ds <= 0)
    if len(behind):
        f = behind[np.argmax(ds[behind])]
        if idm_acceleration(v_other[f], v0_other[f], gap[f], v, other_idm) < -p.b_safe:
            return False
    if len(ahead):
        lead = ahead[np.argmin(ds[ahead])]
        if idm_acceleration(v, max(v_set, 0.1), gap[lead], v_other[lead], p.idm) < -p.b_safe:
            return False
    return True


def min_stopping_distance(v: float | np.ndarray, a_max: float) -> np.ndarray:
    """The physical minimum braking distance v^2 / (2 a_max) (m) from speed v (m/s)."""
    v = np.asarray(v, dtype=np.float64)
    return v * v / (2.0 * a_max)


__all__ = ["ACTION_NAMES", "DECELERATE", "FORWARD", "LEFT", "MotionParams", "MotionState", "RIGHT", "STOP",
           "apply_action", "lane_change_safe", "lateral_step", "longitudinal_accel", "min_stopping_distance", "speed_step"]
