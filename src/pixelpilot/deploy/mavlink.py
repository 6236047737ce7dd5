"""``serve --send mavlink+udp://HOST:PORT``: each decision as a MAVLink body-frame setpoint (pymavlink).

Targets:

    mavlink+udp://HOST:PORT       send to a vehicle or router that listens there (pymavlink ``udpout``)
    mavlink+udpin://HOST:PORT     listen where the autopilot sends (PX4 SITL: 0.0.0.0:14540; ArduPilot
                                  SITL with ``--out=udp:127.0.0.1:14550``: 127.0.0.1:14550)
    mavlink+serial:///dev/ttyACM0?baud=57600   a telemetry radio or USB (needs pyserial)

A query ``?wait=S`` (any form) waits up to S seconds for the vehicle to enter a guided mode,
streaming hold setpoints meanwhile (PX4 enters OFFBOARD only while setpoints arrive); default 0.

On connecting, serve sends its own HEARTBEAT (then one a second), waits for the vehicle's, and
refuses with one line unless the vehicle is in ArduPilot's GUIDED (or GUIDED_NOGPS) or PX4's
OFFBOARD mode. Each decision is a ``SET_POSITION_TARGET_LOCAL_NED`` in ``MAV_FRAME_BODY_OFFSET_NED``:
a move is a position offset (x forward, y right, z down, metres; velocity, acceleration, yaw and
yaw rate ignored), a turn a yaw rate (rad/s, positive clockwise) at a zero offset (yaw ignored). A
stop holds position: a zero offset with yaw and yaw rate ignored; it is sent when no decision came
for ``stall_s`` (frames stopped arriving) and when serve ends or is interrupted.
"""

from __future__ import annotations

import math
import re
import threading
import time
from urllib.parse import parse_qs

from pymavlink import mavutil

from pixelpilot.core.actuators import BODY_CHANNELS
from pixelpilot.core.errors import PixelpilotError

M = mavutil.mavlink
_IGNORE_VEL_ACC = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                   | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                   | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
# a position offset; yaw and yaw rate ignored: the vehicle keeps its heading
MOVE_MASK = _IGNORE_VEL_ACC | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
# a yaw rate at a zero position offset (yaw ignored)
TURN_MASK = _IGNORE_VEL_ACC | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
GUIDED_MODES = ("GUIDED", "GUIDED_NOGPS", "OFFBOARD")
_FORM = ("write mavlink+udp://HOST:PORT, mavlink+udpin://HOST:PORT or mavlink+serial:///dev/PATH?baud=N, "
         "e.g. --send mavlink+udp://127.0.0.1:14550")


def parse_mavlink(target: str) -> tuple[str, dict]:
    """(pymavlink connection string, options {baud, wait}) of a ``mavlink+...`` target."""
    m = re.fullmatch(r"mavlink\+(udp|udpin|serial)://([^?]*)(?:\?(.*))?", target.strip())
    if not m:
        raise PixelpilotError(f"--send {target!r}: {_FORM}")
    kind, where, query = m.group(1), m.group(2), parse_qs(m.group(3) or "")
    try:
        opts = {"baud": int(query.get("baud", ["57600"])[0]), "wait": float(query.get("wait", ["0"])[0])}
    except ValueError:
        raise PixelpilotError(f"--send {target!r}: baud must be an integer and wait a number of seconds") from None
    if set(query) - {"baud", "wait"} or opts["wait"] < 0 or opts["baud"] <= 0:
        raise PixelpilotError(f"--send {target!r}: the options are baud=N (serial) and wait=S >= 0")
    if kind == "serial":
        if not where.startswith("/"):
            raise PixelpilotError(f"--send {target!r}: give the device's path, e.g. mavlink+serial:///dev/ttyACM0")
        return where, opts
    hp = re.fullmatch(r"(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})", where)
    if not hp or not 0 < int(hp.group(2)) < 65536:
        raise PixelpilotError(f"--send {target!r}: {_FORM}")
    return f"{'udpout' if kind == 'udp' else 'udpin'}:{hp.group(1).strip('[]')}:{hp.group(2)}", opts


def setpoint(command: dict[str, float]) -> tuple[int, tuple[float, float, float], float]:
    """(type mask, body offset x/y/z m, yaw rate rad/s) of a body-frame command (BODY_CHANNELS)."""
    rate = float(command["yaw_rate_deg_s"])
    xyz = (float(command["forward_m"]), float(command["right_m"]), float(command["down_m"]))
    return (TURN_MASK if rate != 0.0 else MOVE_MASK), xyz, math.radians(rate)


class MavlinkSender:
    """Guided-mode body-frame setpoints to one vehicle, with heartbeats and a hold on stall (module doc)."""

    channels = BODY_CHANNELS

    def __init__(self, target: str, timeout: float = 3.0, stall_s: float = 0.5):
        self.target, self.stall_s = target, stall_s
        where, opts = parse_mavlink(target)
        self.lock = threading.Lock()
        try:
            self.conn = mavutil.mavlink_connection(where, baud=opts["baud"], source_system=255,
                                                   source_component=M.MAV_COMP_ID_ONBOARD_COMPUTER)
        except (OSError, ImportError) as exc:
            raise PixelpilotError(f"--send {target}: cannot open it ({getattr(exc, 'strerror', None) or exc}); "
                                  "fix the address or the device path (serial needs pyserial)") from None
        self.t0 = time.monotonic()
        self.last_beat = self.last_sent = 0.0
        self.held = True
        try:
            self._heartbeat()
            self.vehicle = self._wait_vehicle(timeout)
            self._wait_guided(opts["wait"])
        except BaseException:
            self.conn.close()
            raise
        self.stop = threading.Event()
        self.watchdog = threading.Thread(target=self._watch, daemon=True)
        self.watchdog.start()

    def _heartbeat(self) -> None:
        with self.lock:
            self.conn.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE)
        self.last_beat = time.monotonic()

    def _wait_vehicle(self, timeout: float):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if time.monotonic() - self.last_beat >= 1.0:
                self._heartbeat()
            try:
                hb = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            except OSError:  # udpout: the port is closed (ICMP refused); keep trying until the timeout
                hb = None
            if hb is not None and hb.autopilot != M.MAV_AUTOPILOT_INVALID:  # not a GCS or companion
                return hb
        raise PixelpilotError(f"--send {self.target}: no vehicle heartbeat in {timeout:g} s; start the autopilot "
                              "(or SITL) and check the address and port")

    def mode(self, hb) -> str:
        return mavutil.mode_string_v10(hb)

    def _wait_guided(self, wait: float) -> None:
        hb, end = self.vehicle, time.monotonic() + wait
        while self.mode(hb) not in GUIDED_MODES and time.monotonic() < end:
            self.hold()  # PX4 enters OFFBOARD only while setpoints stream in
            if time.monotonic() - self.last_beat >= 1.0:
                self._heartbeat()
            hb = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1) or hb
        if self.mode(hb) not in GUIDED_MODES:
            raise PixelpilotError(f"--send {self.target}: the vehicle is in {self.mode(hb)} mode, not GUIDED "
                                  "(ArduPilot) or OFFBOARD (PX4); switch it and serve again (or add ?wait=S)")
        self.vehicle = hb

    def _setpoint(self, mask: int, xyz: tuple[float, float, float], yaw_rate: float) -> None:
        ms = int((time.monotonic() - self.t0) * 1e3) & 0xFFFFFFFF
        with self.lock:
            self.conn.mav.set_position_target_local_ned_send(
                ms, self.vehicle.get_srcSystem(), self.vehicle.get_srcComponent(), M.MAV_FRAME_BODY_OFFSET_NED,
                mask, *xyz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, yaw_rate)
        self.last_sent = time.monotonic()

    def send(self, command: dict[str, float]) -> int:
        self._setpoint(*setpoint(command))
        self.held = False
        return 1

    def hold(self) -> None:
        """Hold position: a zero body offset, heading kept."""
        self._setpoint(MOVE_MASK, (0.0, 0.0, 0.0), 0.0)
        self.held = True

    def _watch(self) -> None:
        while not self.stop.wait(0.05):
            now = time.monotonic()
            if now - self.last_beat >= 1.0:
                self._heartbeat()
            if not self.held and now - self.last_sent > self.stall_s:
                self.hold()

    def close(self) -> None:
        self.stop.set()
        self.watchdog.join(timeout=1.0)
        try:
            self.hold()
        finally:
            self.conn.close()


__all__ = ["GUIDED_MODES", "MOVE_MASK", "MavlinkSender", "TURN_MASK", "parse_mavlink", "setpoint"]
