"""Where ``pixelpilot serve --send`` delivers each decision: one JSON line per frame over UDP or TCP.

``udp://HOST:PORT`` sends each line as one datagram (a rig's controller reads one datagram per
decision; nothing waits for it); ``tcp://HOST:PORT`` connects once and writes newline-terminated
lines to the stream. A TCP peer that is not listening, or that goes away, stops serve with one line.
"""

from __future__ import annotations

import re
import socket

from pixelpilot.core.errors import PixelpilotError

_FORM = "write udp://HOST:PORT or tcp://HOST:PORT, e.g. --send udp://127.0.0.1:9000"


def parse_target(target: str) -> tuple[str, str, int]:
    m = re.fullmatch(r"(udp|tcp)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})", target.strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        raise PixelpilotError(f"--send {target!r}: {_FORM}")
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

    def close(self) -> None:
        self.sock.close()


__all__ = ["ActionSender", "parse_target"]
