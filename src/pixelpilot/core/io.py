"""Files in and out. Writes are atomic: a temporary file in the same folder, fsynced, renamed over
the target, then the folder fsynced, so a run killed at any moment leaves the old file or the new
one, never half of one; the file gets the mode the user's umask gives (not the temp file's 0600).

Reads are of untrusted files (a user's config, a hand-edited or damaged run folder): ``read_text``
and ``read_json`` bound the size, decode UTF-8 and check the top-level type, and answer anything
else with one :class:`PixelpilotError` line naming the file and the fix.
"""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.faults import fault

MIB = 2**20


def current_umask() -> int:
    """The process umask, read without changing it (``os.umask`` would race other threads)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def follow_umask(path: str | Path) -> None:
    """Give ``path`` the mode a new file gets under the user's umask (libraries such as safetensors
    create theirs 0600)."""
    os.chmod(path, 0o666 & ~current_umask())


def refuse_link(path: str | Path, what: str, fix: str) -> None:
    """A run never follows a symbolic link it did not make: one line if ``path`` is one."""
    path = Path(path)
    if path.is_symlink():
        try:
            target = os.readlink(path)
        except OSError:
            target = "?"
        raise PixelpilotError(f"{what} {path} is a symbolic link (to {target}); pixelpilot does not follow links "
                              f"inside a run it did not make: {fix}")


def open_regular(path: str | Path, what: str, fix: str, follow: bool = True, flags: int = os.O_RDONLY) -> int:
    """A descriptor on ``path`` if it is a regular file: a FIFO or a device (which would block or never
    end) is refused, and with ``follow=False`` so is a symbolic link (``O_NOFOLLOW``)."""
    path = Path(path)
    nofollow = 0 if follow else os.O_NOFOLLOW
    try:
        fd = os.open(path, flags | os.O_NONBLOCK | nofollow | getattr(os, "O_CLOEXEC", 0), 0o666)
    except IsADirectoryError:
        raise PixelpilotError(f"{what} {path} is a folder, not a file; {fix}") from None
    except FileNotFoundError:
        raise PixelpilotError(f"{what} {path} not found; {fix}") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP and not follow:
            refuse_link(path, what, fix)
        raise PixelpilotError(f"{what} {path} cannot be read ({exc.strerror}); {fix}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = ("a folder" if stat.S_ISDIR(mode) else "a FIFO (named pipe)" if stat.S_ISFIFO(mode)
                else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "not a regular file")
        raise PixelpilotError(f"{what} {path} is {kind}, not a regular file; {fix}")
    os.set_blocking(fd, True)
    return fd


def read_bytes(path: str | Path, what: str, fix: str, max_bytes: int, follow: bool = True) -> bytes:
    """At most ``max_bytes`` of a regular file (one line if it is larger, or not a regular file)."""
    fd = open_regular(path, what, fix, follow)
    size = os.fstat(fd).st_size
    try:
        with os.fdopen(fd, "rb") as fh:
            data = fh.read(min(size, max_bytes) + 1)  # not max_bytes + 1: read() allocates what it is asked
    except OSError as exc:
        raise PixelpilotError(f"{what} {path} cannot be read ({exc.strerror}); {fix}") from None
    if len(data) > max_bytes:
        raise PixelpilotError(f"{what} {path} is larger than {max_bytes // 1024:,} KiB; {fix}")
    return data


def fsync_dir(path: str | Path) -> None:
    """Make a rename or unlink inside ``path`` durable."""
    fd = os.open(str(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(path: str | Path) -> None:
    """fsync every file and folder under ``path`` (a checkpoint folder, before it is renamed in)."""
    for root, _dirs, files in os.walk(path):
        for name in files:
            fd = os.open(os.path.join(root, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(root)


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` then atomically move tmp_path onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, 0o666 & ~current_umask())  # after: some writers replace the file (safetensors: 0600)
        with open(tmp_path, "rb") as fh:
            os.fsync(fh.fileno())
        fault("io.before_replace")
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n")


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    return atomic_write(path, lambda p: p.write_bytes(data))


# --------------------------------------------------------------------------- untrusted reads
def read_text(path: str | Path, what: str, fix: str, max_bytes: int = 4 * MIB, follow: bool = True) -> str:
    """The UTF-8 text of ``path`` (a ``what``: 'config', 'manifest', ...); one-line errors with ``fix``.
    ``follow=False``: a file inside a run, where a symbolic link is refused rather than followed."""
    path = Path(path)
    data = read_bytes(path, what, fix, max_bytes, follow)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PixelpilotError(f"{what} {path} is not UTF-8 text (byte {exc.start}); {fix}") from None
    if "\x00" in text:
        raise PixelpilotError(f"{what} {path} holds NUL bytes (a binary file?); {fix}")
    return text


def read_json(path: str | Path, what: str, fix: str, expect: type = dict, max_bytes: int = 16 * MIB,
              follow: bool = True) -> Any:
    """A JSON file whose top level is an ``expect`` (dict or list); NaN/Infinity are refused."""
    text = read_text(path, what, fix, max_bytes, follow)

    def no_constants(name: str) -> Any:
        raise ValueError(f"{name} is not JSON")

    try:
        obj = json.loads(text, parse_constant=no_constants)
    except (ValueError, RecursionError) as exc:
        raise PixelpilotError(f"{what} {path} is not valid JSON ({str(exc).splitlines()[0][:80]}); {fix}") from None
    if not isinstance(obj, expect):
        raise PixelpilotError(f"{what} {path} holds a JSON {type(obj).__name__}, not a {expect.__name__}; {fix}")
    return obj
