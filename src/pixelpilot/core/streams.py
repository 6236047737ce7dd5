"""The standard streams as the process found them: a closed stdin, stdout or stderr (``2>&-``).

When descriptor 2 is closed, the next file the process opens gets it (a checkpoint, the run's lock),
and whatever then writes to stderr (a library's warning, an error line) writes into that file. So
before anything else opens a file, each closed standard descriptor is pointed at /dev/null; the
exit status still tells the caller what happened.
"""

from __future__ import annotations

import os
import sys


def ensure_standard_streams() -> None:
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
    if sys.stderr is None:
        sys.stderr = open(2, "w", closefd=False)
    if sys.stdout is None:
        sys.stdout = open(1, "w", closefd=False)


ensure_standard_streams()  # on import: pixelpilot/__init__.py imports this first, before torch opens files

__all__ = ["ensure_standard_streams"]
