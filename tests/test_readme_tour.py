"""The README works as written: every `pixelpilot` and `make` command of its shell blocks runs, in
order, in a fresh folder, with small budgets that this test appends as `--set` overrides (and
`--episodes` for attacks); the first command that does not exit 0 fails the test with its README
line. The fast tier runs the quick commands; `-m slow` runs them all."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

from pixelpilot.cli import main

ROOT = Path(__file__).resolve().parent.parent
SHELL_LANGS = {"bash", "sh", "shell", "console"}
SKIP = {("make", "test"), ("make", "test-slow")}  # the tests themselves
SLOW = {("make", "bench"), ("run", "navigation-compare")}


@dataclass
class Command:
    line: int          # 1-based line in README.md
    text: str          # as written
    argv: list[str]

    @property
    def key(self) -> tuple[str, str | None]:
        a = self.argv
        if a[0] == "make":
            return ("make", a[1] if len(a) > 1 else None)
        sub = a[1] if len(a) > 1 else None
        return (sub, a[2] if sub == "run" and len(a) > 2 else None)


def readme_commands(text: str) -> list[Command]:
    """The pixelpilot/make commands of the shell blocks, with their line numbers."""
    out: list[Command] = []
    lang = None
    pending, start = "", 0
    for n, raw in enumerate(text.splitlines(), 1):
        fence = re.match(r"^```(\w*)", raw.strip())
        if fence:
            lang = None if lang is not None else (fence.group(1) or "text")
            continue
        if lang not in SHELL_LANGS:
            continue
        line = raw.rstrip()
        if not pending:
            start = n
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        full, pending = pending + line, ""
        argv = shlex.split(full, comments=True)
        if not argv:
            continue
        prog = argv[0].removeprefix(".venv/bin/")
        if prog in ("pixelpilot", "make"):
            out.append(Command(start, full.strip(), [prog, *argv[1:]]))
    return out


def sets(**values) -> list[str]:
    out = []
    for k, v in values.items():
        out += ["--set", f"{k.replace('__', '.')}={v if isinstance(v, str) else json.dumps(v)}"]
    return out


def budgets(tmp: Path) -> dict[tuple[str, str | None], list[str]]:
    tiny_train = dict(train__total_timesteps=600, train__log_interval=200, train__checkpoint_interval=600,
                      eval__episodes=2, agent__learning_starts=100, replay__capacity=2000)
    illumination = sets(task__cache_dir=str(tmp / "cache"), task__resolution=16, task__levels=[0, 160, 254],
                        task__train_vehicles=["white_sedan"], task__unseen_vehicles=["black_suv"], task__step_size=3,
                        task__eval_iterations=60, task__eval_abrupt_interval=20, task__train_abrupt_interval=20,
                        task__feedback_tune_iterations=20, env__num_envs=2, env__kwargs__episode_length=50,
                        agent__target_update_interval=100, **tiny_train)
    navigation = sets(eval__interval=300, task__eval_episodes=4, env__kwargs__size=16, env__kwargs__grid=8,
                      env__kwargs__max_steps=20, task__table2_block=10, task__compare_seeds=[0],
                      task__dream="{wake_steps: 300, start_steps: 300, fit_steps: 4, refresh_steps: 2, frames: 64, "
                                  "pool_size: 8, min_layouts: 1, diffusion: {image_size: 16, block_out_channels: "
                                  "[8, 16], norm_num_groups: 4, batch_size: 8, sample_steps: 3}}", **tiny_train)
    robot = dict(task__scenario_seeds=5, task__steps_per_seed=4, task__every=2, task__detector__iterations=2,
                 task__detector__arch="tiny", env__kwargs__cameras=2)
    return {
        ("run", "cartpole"): sets(eval__interval=300, **tiny_train),
        ("run", "active-shooting"): sets(env__kwargs__size=32, network__conv_padding=[0, 1, 1],
                                         env__kwargs__max_steps=20, env__num_envs=2, eval__interval=300,
                                         task__eval_episodes=4, task__eval_num_envs=2, env__kwargs__face_view=16,
                                         env__kwargs__face_view_source=64, task__face_detector__arch="tiny",
                                         task__face_detector__frames=32, task__face_detector__test_frames=16,
                                         task__face_detector__iterations=4, task__face_detector__batch_size=4,
                                         task__face_detector__refine_frames=16, task__face_detector__refine_steps=4,
                                         task__eval_workers=1,
                                         **tiny_train),
        ("run", "driving"): sets(env__kwargs__size=32, network__conv_padding=[0, 1, 1], network__filters=[8, 8, 8],
                                 network__fc_size=32, env__kwargs__max_frames=30, env__kwargs__lidar_channels=2,
                                 env__kwargs__lidar_azimuth=16, env__kwargs__vehicles=3, env__kwargs__pedestrians=1,
                                 env__kwargs__num_roads=2, train__total_timesteps=150, train__log_interval=50,
                                 train__checkpoint_interval=150, agent__learning_starts=50, agent__batch_size=8,
                                 replay__capacity=500, eval__interval=75, eval__episodes=1, eval__confirm_episodes=2,
                                 task__eval_episodes=2,
                                 task__eval_num_roads=3, task__attack_episodes=1, task__trajectory_episodes=2,
                                 task__strip_frames=2),
        ("run", "illumination"): illumination,
        ("run", "robot"): sets(**robot, train__total_timesteps=64, train__log_interval=32, train__checkpoint_interval=64,
                               agent__learning_starts=32, agent__batch_size=8, replay__capacity=200,
                               task__eval_episodes_per_fold=1, env__kwargs__max_frames=20),
        ("detect", None): sets(**robot),
        ("make", "demo"): ["ARGS=" + shlex.join(illumination)],
        ("run", "navigation"): navigation,
        ("run", "navigation-compare"): navigation,
        ("train", None): sets(eval__interval=300, **tiny_train),
        ("attack", None): ["--episodes", "2"],
    }


def _run_pixelpilot(argv: list[str], cwd: Path, env: dict) -> tuple[int, str]:
    """A pixelpilot command in this process (the console script's own entry point, main), in ``cwd``."""
    old_cwd, old_env = os.getcwd(), dict(os.environ)
    err = io.StringIO()
    try:
        os.chdir(cwd)
        os.environ.update(env)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                rc = main(argv)
            except SystemExit as exc:  # argparse errors
                rc = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(old_cwd)
        os.environ.clear()
        os.environ.update(old_env)
    return rc, err.getvalue()


def run_tour(commands: list[Command], tmp: Path, include_slow: bool, timeout: int = 600) -> list[str]:
    """Run the commands in ``tmp``; returns what ran. Fails on the first non-zero exit."""
    tmp.mkdir(parents=True, exist_ok=True)
    if not (tmp / "configs").exists():
        (tmp / "configs").symlink_to(ROOT / "src" / "pixelpilot" / "configs")
    env = {"PIXELPILOT_CACHE": str(tmp / "cache")}
    extra = budgets(tmp)
    ran = []
    for cmd in commands:
        if cmd.key in SKIP or (cmd.key in SLOW and not include_slow):
            continue
        add = [] if "--resume" in cmd.argv else extra.get(cmd.key, extra.get((cmd.key[0], None), []))
        if cmd.argv[0] == "make":
            # -o: the venv this test runs in is the one to use; never let make reinstall pixelpilot into
            # it (a worktree's newer pyproject.toml would re-point a shared venv's editable install)
            argv = ["make", "-C", str(ROOT), "-o", ".venv/.installed", "-o", ".venv/.apt", *cmd.argv[1:],
                    f"OUT={tmp / 'runs' / 'demo'}", *add]
            proc = subprocess.run(argv, cwd=tmp, env={**os.environ, **env}, capture_output=True, text=True,
                                  timeout=timeout)
            rc, err = proc.returncode, proc.stderr or proc.stdout
        else:
            quiet = ["--quiet"] if cmd.key[0] in ("run", "train", "defend") else []
            rc, err = _run_pixelpilot([*cmd.argv[1:], *add, *quiet], tmp, env)
        if rc != 0:
            tail = err.strip().splitlines()[-3:]
            pytest.fail(f"README.md line {cmd.line}: `{cmd.text}` exited {rc}: " + " | ".join(tail), pytrace=False)
        ran.append(cmd.text)
    return ran


def test_readme_commands_are_found_with_their_lines():
    cmds = readme_commands((ROOT / "README.md").read_text())
    keys = {c.key for c in cmds}
    assert ("make", "demo") in keys and ("make", "test") in keys and ("run", "illumination") in keys
    lines = (ROOT / "README.md").read_text().splitlines()
    for c in cmds:
        assert c.argv[0] in lines[c.line - 1] or c.argv[0] == "pixelpilot", c


def test_a_broken_readme_command_fails_naming_its_line(tmp_path):
    text = "intro\n\n```bash\n.venv/bin/pixelpilot envs\n.venv/bin/pixelpilot evaluate --runn runs/x  # typo\n```\n"
    cmds = readme_commands(text)
    assert [c.line for c in cmds] == [4, 5]
    with pytest.raises(pytest.fail.Exception, match=r"README.md line 5: `.venv/bin/pixelpilot evaluate --runn"):
        run_tour(cmds, tmp_path / "t", include_slow=False)
    # a text block is not a shell block: its commands are syntax, not run
    assert readme_commands("```text\npixelpilot attack --run DIR\n```\n") == []


def test_the_readme_tour_runs(tmp_path):
    ran = run_tour(readme_commands((ROOT / "README.md").read_text()), tmp_path / "tour", include_slow=False)
    assert any("run illumination" in c for c in ran) and any("attack" in c for c in ran)


@pytest.mark.slow
def test_the_whole_readme_tour_runs(tmp_path):
    run_tour(readme_commands((ROOT / "README.md").read_text()), tmp_path / "tour", include_slow=True, timeout=3000)
