"""Local peers to try ``serve --send`` without hardware, and to test and time it: a daliserver bridge
and a MAVLink vehicle on 127.0.0.1 that record what arrives.

- :class:`DaliBridge`: speaks daliserver's protocol (4-byte requests ``[2, 0, frame]``, 4-byte replies
  ``[2, status, value, 0]``), decodes each forward frame with python-dali, answers ``QUERY CONTROL
  GEAR PRESENT`` for its ``present`` short addresses;
- :class:`Vehicle`: an ArduPilot-like copter (pymavlink ``udpin``) that sends a heartbeat in ``mode``
  (ArduCopter's custom mode: 4 GUIDED, 5 LOITER) ten times a second once a peer has written to it and
  records every ``SET_POSITION_TARGET_LOCAL_NED`` with its arrival time.
"""

from __future__ import annotations

import socket
import struct
import threading
import time

from dali.command import Command
from dali.frame import ForwardFrame
from dali.gear.general import QueryControlGearPresent
from pymavlink import mavutil

M = mavutil.mavlink


class DaliBridge:
    def __init__(self, present=(1, 2), host: str = "127.0.0.1", port: int = 0):
        self.present, self.commands = set(present), []
        self.arrivals: list[float] = []
        self.sock = socket.create_server((host, port))
        self.port = self.sock.getsockname()[1]
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        try:
            conn, _ = self.sock.accept()
        except OSError:  # closed before anyone connected
            return
        with conn:
            while len(data := conn.recv(4)) == 4:
                ver, _, hi, lo = struct.unpack("BBBB", data)
                cmd = Command.from_frame(ForwardFrame(16, [hi, lo]))
                self.arrivals.append(time.perf_counter())
                self.commands.append(cmd)
                yes = isinstance(cmd, QueryControlGearPresent) and cmd.destination.address in self.present
                conn.sendall(struct.pack("BBBB", ver, 1 if yes else 0, 0xFF if yes else 0, 0))

    def close(self) -> None:
        self.sock.close()


class Vehicle:
    def __init__(self, mode: int = 4, host: str = "127.0.0.1", port: int = 0):
        if not port:
            probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            probe.bind((host, 0))
            port = probe.getsockname()[1]
            probe.close()
        self.port = port
        self.conn = mavutil.mavlink_connection(f"udpin:{host}:{port}", source_system=1, source_component=1)
        self.mode, self.setpoints, self.heartbeats = mode, [], 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        last = 0.0
        while not self.stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is not None and msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.setpoints.append((time.monotonic(), msg))
            elif msg is not None and msg.get_type() == "HEARTBEAT":
                self.heartbeats += 1
            if self.conn.clients and time.monotonic() - last > 0.1:  # udpin: a peer has written to it
                self.conn.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED,
                                             self.mode, M.MAV_STATE_ACTIVE)
                last = time.monotonic()

    def close(self) -> None:
        time.sleep(0.1)  # the last setpoints in flight
        self.stop.set()
        self.thread.join(timeout=1.0)
        self.conn.close()


__all__ = ["DaliBridge", "Vehicle"]
