"""Files in and out. Writes are atomic: a temporary file in the same folder, fsynced, renamed over
the target, then the folder fsynced, so a run killed at any moment leaves the old file or the new
one, never half of one; the file gets the mode the user's umask gives (not the temp file's 0600).

Reads are of untrusted files (a user's config, a hand-edited or damaged run folder): ``read_text``
and ``read_json`` bound the size, decode UTF-8 and check the top-level type, and answer anything
else with one :class:`PixelpilotError` line naming the file and the fix.
"""

from __future__ import annotations

import ctypes
import errno
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Callable
from contextlib import contextmanager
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


@contextmanager
def naming(path: str | Path):
    """An OSError from writing ``path`` names it: Python's file objects raise a full disk or a file-size
    limit without a file name, and "cannot write a file" does not say which."""
    try:
        yield
    except OSError as exc:
        if exc.filename is None and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(path)) from None
        raise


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
        with naming(path):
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


# --------------------------------------------------------------------------- folders that commit whole
RENAME_EXCHANGE = 2  # linux/fs.h: swap two paths in one step


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` atomically (Linux renameat2); False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    ok = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), RENAME_EXCHANGE) == 0
    if not ok and ctypes.get_errno() not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()), str(b))
    return ok


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sweep_stale(out: Path) -> None:
    """Staging folders beside ``out`` whose process is gone (killed before it committed or cleaned up)."""
    for p in out.parent.glob(f".{out.name}.staging-*"):
        pid = p.name.removeprefix(f".{out.name}.staging-").split("-")[0]
        if pid.isdigit() and not _alive(int(pid)) and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)


class StagedFolder:
    """``with StagedFolder(out) as stage:`` write a command's files into ``stage`` (a folder beside
    ``out``); when the block ends without an error, ``stage`` becomes ``out`` in one rename (an
    existing ``out`` swapped out atomically, then removed), so ``out`` holds the old set of files or
    the new set, never a mix. On an error nothing is left: no staging folder, and no ``out`` or parent
    folder that was not there before. ``keep=True`` starts the stage with (hard links to) ``out``'s
    files, for writing into a folder that holds other files too."""

    def __init__(self, out: str | Path, keep: bool = False):
        self.out, self.keep = Path(out), keep
        self.stage: Path | None = None
        self.made: Path | None = None  # the outermost parent folder this created

    def __enter__(self) -> Path:
        parent = self.out.parent
        while not parent.exists():
            self.made, parent = parent, parent.parent
        self.out.parent.mkdir(parents=True, exist_ok=True)
        _sweep_stale(self.out)
        self.stage = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.staging-{os.getpid()}-", dir=self.out.parent))
        os.chmod(self.stage, 0o777 & ~current_umask())
        if self.keep and self.out.is_dir():
            shutil.copytree(self.out, self.stage, symlinks=True, dirs_exist_ok=True, copy_function=_link_or_copy)
        return self.stage

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._commit()
        finally:
            if self.stage is not None and self.stage.exists():
                shutil.rmtree(self.stage, ignore_errors=True)
            if exc_type is not None and self.made is not None and not self.out.exists():
                shutil.rmtree(self.made, ignore_errors=True)

    def _commit(self) -> None:
        fsync_tree(self.stage)
        fault("staged.before_swap")
        if self.out.is_dir() and not self.out.is_symlink():
            if not _exchange(self.stage, self.out):  # no renameat2: two renames (a kill between leaves the old set)
                old = self.out.parent / f".{self.out.name}.staging-{os.getpid()}-old"
                os.rename(self.out, old)
                os.rename(self.stage, self.out)
                self.stage = old
        else:
            os.rename(self.stage, self.out)
            self.stage = None
        fsync_dir(self.out.parent)
        fault("staged.swapped")


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
