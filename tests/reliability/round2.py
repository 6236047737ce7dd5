"""Shared pieces of issue 41's reliability tests: a trained tiny run to copy, and the one-line check."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from helpers import snapshot
from pixelpilot.cli import main


def copy_run(trained: Path, dst: Path) -> Path:
    shutil.copytree(trained, dst)
    return dst


def refused(argv, capsys, *words, folder: Path | None = None) -> str:
    """``main(argv)`` exits 2 with one ``pixelpilot: error:`` line holding ``words``; ``folder`` unchanged."""
    before = snapshot(folder) if folder is not None else None
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pixelpilot: error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, err
    if folder is not None:
        assert snapshot(folder) == before, "the refused command wrote into the folder"
    return err


def leftovers(folder: Path) -> list[str]:
    """Staging or temporary folders a command left beside or inside ``folder``."""
    found = []
    for p in [*folder.parent.iterdir(), *(folder.rglob("*") if folder.is_dir() else [])]:
        if ".staging-" in p.name or p.name.startswith(".tmp-") or "-vanilla-" in p.name:
            found.append(str(p))
    return found


@pytest.fixture(scope="session")
def trained(trained_tiny):
    """The session's tiny run (conftest.trained_tiny) under the name these tests use."""
    return trained_tiny
