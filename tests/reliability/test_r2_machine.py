"""Issue 41, the machine as it is: a closed stderr, a broken pipe, a full disk (a real small tmpfs
where this machine lets the test mount one), a file-size limit, a FIFO or device given as a config,
non-UTF-8 paths, ``render_mode=human`` without a display. One line each (exit 2), no traceback,
nothing half-made. On main at f07335d: a traceback, a hang, or a process killed by SIGXFSZ."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import tiny_config, write_config
from pixelpilot.cli import main
from pixelpilot.core.streams import ensure_standard_streams
from pixelpilot.runs.lock import RunLock
from round2 import refused


def _cli(args, **kw):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    return subprocess.run([sys.executable, "-m", "pixelpilot.cli", *map(str, args)], env=env, capture_output=True,
                          timeout=600, **kw)


def test_a_closed_stderr_gets_dev_null_before_a_file_can_take_its_descriptor(tmp_path):
    """In this process: close descriptor 2, let pixelpilot's stream check run, open a run's lock: the
    lock gets another descriptor and stderr goes to /dev/null (restored afterwards)."""
    saved = os.dup(2)
    try:
        os.close(2)
        ensure_standard_streams()
        same = os.path.samestat(os.fstat(2), os.stat(os.devnull))
        with RunLock(tmp_path / "run") as lock:
            fd = lock.fd
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    assert same and fd != 2


@pytest.mark.slow
def test_a_closed_stderr_is_neither_a_traceback_nor_written_into_a_run(tmp_path):
    """``2>&-``: descriptor 2 would go to the next file opened (here the run's lock) and whatever is then
    written to stderr would land in it; pixelpilot points it at /dev/null first, and says its status."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.yaml").write_text("name: mine\n")
    code = ("import os, sys; os.close(2); from pixelpilot.cli import main; from pixelpilot.runs.lock import RunLock\n"
            f"with RunLock({str(out)!r}):\n    print('a library warning', file=sys.stderr, flush=True)\n"
            f"sys.argv = ['pixelpilot', 'evaluate', '--run', {str(tmp_path / 'nope')!r}]; sys.exit(main())")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and "Traceback" not in proc.stdout, proc.stdout[-2000:]
    assert (out / ".lock").read_text().strip().isdigit()  # the lock holds its pid, not the warning
    assert all(b"library warning" not in p.read_bytes() for p in out.rglob("*") if p.is_file())


class GoneReader:
    """stdout whose reader went away (``| head``)."""

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")


def test_a_broken_pipe_is_exit_141_without_a_traceback(capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdout", GoneReader())
    assert main(["envs"]) == 141
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_a_broken_pipe_ends_quietly(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "pixelpilot.cli", "envs"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    proc.stdout.close()  # the reader (| head) went away before the first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=600) == 141, err
    assert "Traceback" not in err and "Exception ignored" not in err, err


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (not root, or no mount namespace)")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_names_the_file_and_enospc_and_leaves_nothing_half_made(small_disk, tmp_path, capsys):
    cfg = write_config(tmp_path / "c.yaml", tiny_config(save_replay="always"))
    out = small_disk / "run"
    err = refused(["train", "--config", cfg, "--out", out, "--quiet"], capsys, "ENOSPC", str(small_disk))
    assert "free disk space" in err
    ckpts = out / "checkpoints"
    assert not ckpts.exists() or [p.name for p in ckpts.iterdir() if p.name.startswith(".tmp-")] == []


@pytest.mark.slow
def test_a_file_size_limit_is_one_line_not_sigxfsz(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", tiny_config(save_replay="always"))
    out = tmp_path / "run"
    proc = _cli(["train", "--config", cfg, "--out", out, "--quiet"], text=True,
                preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (16 * 1024, resource.RLIM_INFINITY)))
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    line = proc.stderr.strip().splitlines()
    assert len(line) == 1 and "EFBIG" in line[0] and "ulimit -f" in line[0], proc.stderr
    assert [p for p in out.rglob(".tmp-*")] == []


@pytest.mark.parametrize("kind", ["fifo", "device", "folder"])
def test_a_fifo_device_or_folder_as_the_config_is_one_line_and_no_hang(tmp_path, capsys, kind):
    path = {"fifo": tmp_path / "pipe.yaml", "device": Path("/dev/zero"), "folder": tmp_path}[kind]
    if kind == "fifo":
        os.mkfifo(path)  # nobody writes it: a blocking open would wait forever
    words = {"fifo": "FIFO", "device": "device", "folder": "folder"}[kind]
    refused(["train", "--config", path, "--out", tmp_path / "run"], capsys, words)
    assert not (tmp_path / "run").exists()


def test_a_non_utf8_out_path_is_refused_before_any_work(tmp_path, capsys):
    out = os.fsdecode(os.fsencode(str(tmp_path)) + b"/r\xffun")
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    refused(["train", "--config", cfg, "--out", out, "--quiet"], capsys, "not UTF-8 text (byte 0xff")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]


def test_render_mode_human_without_a_display_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    refused(["train", "--config", cfg, "--out", tmp_path / "run", "--set", "env.eval_kwargs={render_mode: human}"],
            capsys, "env.eval_kwargs.render_mode=human needs a display")
    assert not (tmp_path / "run").exists()


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.binary(min_size=1, max_size=8).filter(lambda b: b"/" not in b and b"\x00" not in b))
def test_any_run_path_that_is_not_utf8_is_refused_by_its_first_bad_byte(capsys, name):
    """Whatever bytes a folder name holds: one line, exit 2 (no run there), nothing made; a name that is
    not UTF-8 is refused by its first bad byte before anything else is looked at."""
    with tempfile.TemporaryDirectory() as d:
        path = os.fsdecode(os.fsencode(d) + b"/" + name)
        assert main(["evaluate", "--run", path]) == 2
        err = capsys.readouterr().err
        assert err.startswith("pixelpilot: error: ") and err.count("\n") == 1, err
        try:
            name.decode("utf-8")
            assert "not UTF-8" not in err
        except UnicodeDecodeError as exc:
            assert f"the path is not UTF-8 text (byte 0x{name[exc.start]:02x}" in err, err
        assert os.listdir(d) == []
