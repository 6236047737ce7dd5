"""Where a sweep runs: a local Ray (the default) or a cluster by address, checked before any work.

``ray.init(address=...)`` on an address nobody answers retries for a long time; a plain TCP connect
with a short timeout says it in seconds, as one line naming the address and the fix.
"""

from __future__ import annotations

import re
import socket
from contextlib import contextmanager

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.envs.ray_vector import SYSTEM_CONFIG

CONNECT_TIMEOUT_S = 5.0
_FIX = "start one there with `ray start --head`, fix the address, or drop --address to run on this machine"


def parse_address(address: str) -> tuple[str, int] | None:
    """'host:port' or 'ray://host:port' -> (host, port); 'auto' and 'local' -> None (no TCP check)."""
    if address in ("auto", "local"):
        return None
    m = re.fullmatch(r"(?:ray://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})", address.strip())
    if not m or not 0 < int(m.group(2)) < 65536:
        raise PixelpilotError(f"--address {address!r}: write HOST:PORT (the head node's GCS port, e.g. "
                              "10.0.0.5:6379), ray://HOST:10001 for Ray Client, or auto")
    return m.group(1).strip("[]"), int(m.group(2))


def check_address(address: str | None) -> None:
    """A quick TCP connect to the cluster's head: one line, exit 2, if nothing answers."""
    if address is None:
        return
    hp = parse_address(address)
    if hp is None:
        return
    try:
        socket.create_connection(hp, timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        why = "timed out" if isinstance(exc, socket.timeout) else (exc.strerror or type(exc).__name__)
        raise PixelpilotError(f"--address {address}: no Ray cluster answers there ({why}); {_FIX}") from None


@contextmanager
def ray_session(address: str | None, quiet: bool = True):
    """Ray for the sweep: the running one (a test's, a notebook's), a cluster by address, or a local one
    started here (and shut down after)."""
    import ray  # slow to import: only where a sweep runs

    if ray.is_initialized():
        yield ray
        return
    check_address(address)
    try:
        if address is None or address == "local":  # trials at the driver's priority (Ray's default is nice 15)
            ray.init(log_to_driver=not quiet, _system_config=SYSTEM_CONFIG)
        else:
            ray.init(address=address, log_to_driver=not quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        msg = " ".join(str(exc).split())[:200]
        raise PixelpilotError(f"--address {address or 'local'}: Ray did not start or connect ({msg}); {_FIX}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


__all__ = ["check_address", "parse_address", "ray_session"]
