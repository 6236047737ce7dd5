"""``serve --send dali://...``: the two lamps' levels as DALI DAPC frames, through python-dali.

The interface is named by the target's scheme:

    dali://HOST:PORT                    a daliserver bridge (TCP, default port 55825)
    dali+tridonic:///dev/dali/daliusb-000   a Tridonic DALI USB interface (HID)
    dali+hasseb:///dev/hidraw0          a hasseb DALI master (HID)
    dali+luba232:///dev/ttyUSB0         a Lunatone LUBA RS232 interface (serial)
    dali+scirs232:///dev/ttyUSB0        a Lunatone SCI RS232 interface (serial)

``--lamps A,B`` gives the two lamps' addresses: short addresses ``0``-``63`` or groups ``g0``-``g15``
(paper 000's rig has two luminaires, ``lamp1`` and ``lamp2`` of the illumination world). Before the
first command every short address is asked ``QUERY CONTROL GEAR PRESENT``: a bus that does not answer
stops serve with one line, before a level is sent. Each decision sends ``DAPC(address, level)`` for
each lamp whose level changed (both at the start), so an idle controller leaves the bus quiet.
"""

from __future__ import annotations

import asyncio
import re
import socket
import threading
from urllib.parse import urlparse

from dali.address import GearGroup, GearShort
from dali.driver import hid
from dali.driver.daliserver import DaliServer
from dali.gear.general import DAPC, QueryControlGearPresent

from pixelpilot.core.actuators import LAMP_CHANNELS
from pixelpilot.core.errors import PixelpilotError

DALISERVER_PORT = 55825
INTERFACES = ("daliserver", "tridonic", "hasseb", "luba232", "scirs232")
_FORM = ("write dali://HOST:PORT (a daliserver bridge) or dali+tridonic|hasseb|luba232|scirs232:///dev/PATH, "
         "e.g. --send dali://127.0.0.1:55825 --lamps 1,2")


def parse_dali(target: str) -> tuple[str, str, int | None]:
    """(interface, host or device path, port or None) of a ``dali`` target."""
    m = re.fullmatch(r"dali(?:\+([a-z0-9]+))?://(.*)", target.strip())
    if not m:
        raise PixelpilotError(f"--send {target!r}: {_FORM}")
    kind, rest = m.group(1) or "daliserver", m.group(2)
    if kind not in INTERFACES:
        raise PixelpilotError(f"--send {target!r}: DALI interface {kind!r} is not one of {', '.join(INTERFACES)}")
    if kind != "daliserver":
        if not rest.startswith("/"):
            raise PixelpilotError(f"--send {target!r}: give the device's path, e.g. dali+{kind}:///dev/ttyUSB0")
        return kind, rest, None
    u = urlparse(f"//{rest}")
    try:
        port = u.port or DALISERVER_PORT
    except ValueError:
        port = 0
    if not u.hostname or u.path or not 0 < port < 65536:
        raise PixelpilotError(f"--send {target!r}: {_FORM}")
    return kind, u.hostname, port


def parse_lamps(text: str | None) -> list[GearShort | GearGroup]:
    """``--lamps A,B``: two short addresses 0..63 or groups g0..g15."""
    parts = [p.strip().lower() for p in (text or "").split(",")]
    fix = "give two DALI addresses, short 0-63 or groups g0-g15, e.g. --lamps 1,2"
    if len(parts) != 2:
        raise PixelpilotError(f"--lamps {text!r}: {fix}")
    out: list[GearShort | GearGroup] = []
    for p in parts:
        group = p.startswith("g")
        digits = p[1:] if group else p
        top = 15 if group else 63
        if not digits.isdigit() or not 0 <= int(digits) <= top:
            raise PixelpilotError(f"--lamps {text!r}: {p!r} is out of range; {fix}")
        out.append(GearGroup(int(digits)) if group else GearShort(int(digits)))
    return out


class _Bridge(DaliServer):
    """python-dali's daliserver client on one connection, with a timeout (a bridge that does not answer
    must not hang serve)."""

    def __init__(self, host: str, port: int, timeout: float):
        super().__init__(host, port, multiple_frames_per_connection=True)
        self.timeout = timeout

    def __enter__(self):
        self._s = socket.create_connection(self._target, timeout=self.timeout)
        self._s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return self


class _AsyncDriver:
    """python-dali's asyncio drivers (USB HID, serial) run on a loop in a background thread."""

    def __init__(self, kind: str, path: str, timeout: float):
        if kind in ("luba232", "scirs232"):
            try:  # python-dali's serial drivers need serialx, which pixelpilot does not ship
                from dali.driver import serial  # noqa: PLC0415
            except ImportError:
                raise PixelpilotError(f"--send dali+{kind}: python-dali's serial drivers need the serialx package; "
                                      "pip install serialx, or use a daliserver bridge or a USB interface") from None
        self.timeout = timeout
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        make = {"tridonic": lambda: hid.tridonic(path), "hasseb": lambda: hid.hasseb(path),
                "luba232": lambda: serial.DriverLubaRs232(f"luba232:{path}"),
                "scirs232": lambda: serial.DriverSCIRS232(f"scirs232:{path}")}[kind]
        self.driver = self._run(self._open(make))

    async def _open(self, make):
        driver = make()
        if asyncio.iscoroutine(opened := driver.connect()):
            await opened
        await (driver.wait_connected() if hasattr(driver, "wait_connected") else driver.connected.wait())
        return driver

    def _run(self, coro):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(self.timeout)

    def send(self, cmd):
        return self._run(self.driver.send(cmd))

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=1.0)


class DaliSender:
    """Sends the lamp command ``{"lamp1": level, "lamp2": level}`` as DAPC frames (module docstring)."""

    channels = LAMP_CHANNELS

    def __init__(self, target: str, lamps: str | None, timeout: float = 2.0):
        self.target = target
        self.kind, where, port = parse_dali(target)
        self.addresses = parse_lamps(lamps)
        self.last: dict[str, int] = {}
        try:
            if self.kind == "daliserver":
                self.bus = _Bridge(where, port, timeout).__enter__()
            else:
                self.bus = _AsyncDriver(self.kind, where, timeout)
        except (OSError, TimeoutError, asyncio.TimeoutError) as exc:
            raise PixelpilotError(f"--send {target}: the DALI interface does not answer "
                                  f"({getattr(exc, 'strerror', None) or type(exc).__name__}); start the bridge or "
                                  "plug in the interface, and check the address") from None
        self._check_present()

    def _transmit(self, cmd):
        try:
            return self.bus.send(cmd)
        except (OSError, TimeoutError, asyncio.TimeoutError, Exception) as exc:  # drivers raise their own types
            raise PixelpilotError(f"--send {self.target}: the DALI bus did not answer {cmd} "
                                  f"({type(exc).__name__}); check the interface and the bus power") from None

    def _check_present(self) -> None:
        for addr in self.addresses:
            if isinstance(addr, GearGroup):
                continue  # a group answers with many ballasts at once (a collision), nothing to check
            reply = self._transmit(QueryControlGearPresent(addr))
            if reply is None or not reply.value:
                raise PixelpilotError(f"--send {self.target}: no control gear answers at short address "
                                      f"{addr.address}; check --lamps and the lamp's DALI address")

    def send(self, command: dict[str, int]) -> int:
        """DAPC for each lamp whose level changed; returns the frames sent."""
        sent = 0
        for channel, addr in zip(self.channels, self.addresses):
            level = int(command[channel])
            if self.last.get(channel) != level:
                self._transmit(DAPC(addr, level))
                self.last[channel] = level
                sent += 1
        return sent

    def hold(self) -> None:
        """Nothing to do: DALI ballasts keep their last level."""

    def close(self) -> None:
        if isinstance(self.bus, _Bridge):
            self.bus.__exit__(None, None, None)
        else:
            self.bus.close()


__all__ = ["DALISERVER_PORT", "DaliSender", "parse_dali", "parse_lamps"]
