"""Where ``pixelpilot serve --send`` delivers each decision: one JSON line per frame over UDP or TCP,
or the rig's own bus: DALI lamps (``dali://``, :mod:`pixelpilot.deploy.dali`) or a MAVLink vehicle
(``mavlink+udp://``, :mod:`pixelpilot.deploy.mavlink`). :func:`open_sender` picks by the scheme.

``udp://HOST:PORT`` sends each line as one datagram (a rig's controller reads one datagram per
decision; nothing waits for it); ``tcp://HOST:PORT`` connects once and writes newline-terminated
lines to the stream. A TCP peer that is not listening, or that goes away, stops serve with one line.
"""

from __future__ import annotations

import json
import re
import socket

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.deploy.dali import DaliSender, parse_dali, parse_lamps
from pixelpilot.deploy.mavlink import MavlinkSender, parse_mavlink

_FORM = "write udp://HOST:PORT or tcp://HOST:PORT, e.g. --send udp://127.0.0.1:9000"


def parse_target(target: str) -> tuple[str, str, int]:
    m = re.fullmatch(r"(udp|tcp)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})", target.strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        raise PixelpilotError(f"--send {target!r}: {_FORM}")
    host = m.group(2)
    # a DNS name is at most 253 characters in labels of 1 to 63 (a longer one fails deep in the resolver)
    if not host.startswith("[") and (len(host) > 253 or any(not 0 < len(label) <= 63 for label in host.split("."))):
        raise PixelpilotError(f"--send {target!r}: {host[:40]!r}... is not a host name (at most 253 characters, "
                              f"labels of 1 to 63); {_FORM}")
    return m.group(1), m.group(2).strip("[]"), int(m.group(3))


class ActionSender:
    """Sends lines to ``udp://`` or ``tcp://`` HOST:PORT (see the module docstring)."""

    def __init__(self, target: str, timeout: float = 5.0):
        self.target = target
        self.proto, host, port = parse_target(target)
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM if self.proto == "udp" else socket.SOCK_STREAM)
            family, kind, proto, _, addr = infos[0]
            self.addr = addr
            self.sock = socket.socket(family, kind, proto)
            if self.proto == "tcp":
                self.sock.settimeout(timeout)
                self.sock.connect(addr)
        except OSError as exc:
            raise PixelpilotError(f"--send {target}: cannot reach it ({exc.strerror or type(exc).__name__}); start the "
                                  "rig's listener first or fix the address") from None

    def send(self, line: str) -> None:
        data = (line.rstrip("\n") + "\n").encode("utf-8")
        try:
            if self.proto == "udp":
                self.sock.sendto(data, self.addr)
            else:
                self.sock.sendall(data)
        except OSError as exc:
            raise PixelpilotError(f"--send {self.target}: the connection failed ({exc.strerror or type(exc).__name__}); "
                                  "check the rig's listener and serve again") from None

    def deliver(self, decision: dict) -> None:
        self.send(json.dumps(decision))

    def hold(self) -> None:
        """Nothing to hold: the rig's listener decides what a missing line means."""

    def close(self) -> None:
        self.sock.close()


class _RigSender:
    """A bus sender (DALI, MAVLink) fed the actuator's command of each decision."""

    def __init__(self, bus):
        self.bus = bus
        self.channels = bus.channels

    def deliver(self, decision: dict) -> None:
        self.bus.send(decision["command"])

    def hold(self) -> None:
        self.bus.hold()

    def close(self) -> None:
        self.bus.close()


# scheme -> (channels of the command it carries or None for any JSON line, check, open)
_KINDS = {
    "udp": (None, parse_target, lambda t, lamps: ActionSender(t)),
    "tcp": (None, parse_target, lambda t, lamps: ActionSender(t)),
    "dali": (DaliSender.channels, parse_dali, lambda t, lamps: _RigSender(DaliSender(t, lamps))),
    "mavlink": (MavlinkSender.channels, parse_mavlink, lambda t, lamps: _RigSender(MavlinkSender(t))),
}


def _kind(target: str) -> str:
    scheme = target.strip().split("://", 1)[0].split("+", 1)[0].lower() if "://" in target else ""
    if scheme not in _KINDS:
        raise PixelpilotError(f"--send {target!r}: write udp://HOST:PORT, tcp://HOST:PORT, dali://HOST:PORT "
                              "(see docs/rigs.md for USB and serial) or mavlink+udp://HOST:PORT")
    return scheme


def check_target(target: str, lamps: str | None = None) -> tuple[str, ...] | None:
    """Refuse a malformed ``--send`` (and ``--lamps``) before anything opens; returns the command
    channels the target needs from the model's actuator (None: any JSON line)."""
    kind = _kind(target)
    channels, check, _ = _KINDS[kind]
    check(target)
    if kind == "dali":
        parse_lamps(lamps)
    elif lamps is not None:
        raise PixelpilotError(f"--lamps {lamps}: only a dali:// target drives lamps; drop --lamps")
    return channels


def open_sender(target: str, lamps: str | None = None):
    """The sender for ``target``: ``deliver(decision)``, ``hold()``, ``close()``."""
    return _KINDS[_kind(target)][2](target, lamps)


__all__ = ["ActionSender", "check_target", "open_sender", "parse_target"]
