"""Issue 41, outputs that commit whole: attack's metrics, report and figures are staged beside --out
and swapped in at once, so a kill between files leaves the old set or the new set, never a mix; no
staging folder is left behind, and a refused command leaves no empty --out. On main at f07335d the
files were moved in one by one (a kill left a new report beside the old metrics)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st


from pixelpilot.cli import main
from pixelpilot.core import faults
from pixelpilot.core.io import StagedFolder, atomic_write_text
from round2 import leftovers, refused, trained  # noqa: F401  (trained: a fixture)

ATTACK = ["--attack", "dos:schedule=duty,duty=0.5", "--no-sensor-table"]


def contents(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_a_real_kill_between_an_attacks_files_leaves_the_old_set(trained, tmp_path, capsys):
    out = tmp_path / "attack"
    assert main(["attack", "--run", str(trained), "--out", str(out), "--episodes", "1", *ATTACK]) == 0
    old = contents(out)
    env = {**os.environ, faults.ENV: "staged.before_swap", "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-m", "pixelpilot.cli", "attack", "--run", str(trained), "--out", str(out),
                           "--episodes", "2", *ATTACK], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == faults.EXIT_STATUS, proc.stderr[-2000:]
    assert contents(out) == old  # every file of the first attack, none of the second
    assert [p for p in leftovers(out) if ".staging-" in p]  # the kill left its stage (no cleanup ran)
    assert main(["attack", "--run", str(trained), "--out", str(out), "--episodes", "2", *ATTACK]) == 0
    assert leftovers(out) == []  # the next attack removed the dead process's stage
    new = contents(out)
    assert new != old and '"episodes": 2' in new["metrics.json"].decode()


def test_a_kill_or_failure_between_an_attacks_files_keeps_the_old_set_and_leaves_nothing(trained, tmp_path, capsys, monkeypatch):
    out = tmp_path / "attack"
    assert main(["attack", "--run", str(trained), "--out", str(out), "--episodes", "1", *ATTACK]) == 0
    old = contents(out)

    def full(point):
        raise OSError(28, "No space left on device", str(out / "report.md"))

    faults.reset()
    monkeypatch.setenv(faults.ENV, "staged.before_swap")
    monkeypatch.setattr(faults, "action", full)
    refused(["attack", "--run", trained, "--out", out, "--episodes", "2", *ATTACK], capsys, "ENOSPC")
    assert contents(out) == old and leftovers(out) == []


def test_a_refused_attack_leaves_no_out_and_no_parents(trained, tmp_path, capsys):
    out = tmp_path / "new" / "deeper" / "attack"
    refused(["attack", "--run", trained, "--out", out, "--episodes", "1", "--attack", "nosuch:x=1"], capsys,
            "nosuch")
    assert not (tmp_path / "new").exists() and leftovers(tmp_path / "x") == []


def test_a_refused_train_leaves_no_out_and_no_parents(tmp_path, capsys):
    out = tmp_path / "a" / "b" / "run"
    refused(["train", "--out", out, "--set", "agent.batch_size=5000", "--set", "replay.capacity=100"], capsys,
            "agent.batch_size=5000")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- generated cases
names = st.sampled_from(["metrics.json", "report.md", "rewards.png", "actions.png", "vanilla/metrics.json",
                         "comparison.md"])


class Boom(Exception):
    pass


@settings(max_examples=40, deadline=None)
@given(old=st.dictionaries(names, st.binary(max_size=20), max_size=5),
       new=st.dictionaries(names, st.binary(max_size=20), min_size=1, max_size=5),
       fail_after=st.one_of(st.none(), st.integers(0, 5)), keep=st.booleans())
def test_a_staged_folder_holds_the_old_set_or_the_new_one(old, new, fail_after, keep):
    """Whatever the old and new sets and wherever the writer fails: afterwards the folder holds exactly
    the old set (failure) or the new set (success; over the old files with ``keep``), and nothing is left
    beside it."""
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "out"
        for name, data in old.items():
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            (out / name).write_bytes(data)
        before = contents(out) if out.exists() else None
        try:
            with StagedFolder(out, keep=keep) as stage:
                for i, (name, data) in enumerate(new.items()):
                    if fail_after is not None and i >= fail_after:
                        raise Boom
                    (stage / name).parent.mkdir(parents=True, exist_ok=True)
                    atomic_write_text(stage / name, data.hex())
                if fail_after is not None:
                    raise Boom
        except Boom:
            assert (contents(out) if out.exists() else None) == before
        else:
            kept = (before or {}) if keep else {}
            expect = {**kept, **{k: v.hex().encode() for k, v in new.items()}}
            assert contents(out) == expect
        assert sorted(p.name for p in Path(d).iterdir()) == (["out"] if out.exists() else [])
        if out.exists() and before is None and fail_after is not None:
            raise AssertionError("a failed first write left an --out folder")

