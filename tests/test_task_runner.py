"""The one task runner on a probe task: train, resume after a kill, re-evaluate a finished run; the
--out rules and one-line errors; ``pixelpilot run --help`` lists every registered task."""

import ast
import importlib
import inspect
import json
import os
import pkgutil
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pixelpilot.cli import main
from pixelpilot.config.loader import ConfigError
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.runs.checkpoints import Checkpointer
from pixelpilot.tasks.registry import TASKS, TaskOptions, get_task, task_summaries
from pixelpilot.runs.checkpoints import saved_config
from pixelpilot.tasks.pick import PICK_FILE, confirm_best, confirmed, kept_record
from pixelpilot.tasks.runner import run_task

sys.path.insert(0, str(Path(__file__).resolve().parent))
from kill_runs import kill_after_checkpoint  # noqa: E402
from probe_task import PROBE, write_probe_config  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def steps_logged(run_dir: Path) -> list[int]:
    return [json.loads(x)["step"] for x in (run_dir / "progress.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("probe")
    cfg = write_probe_config(tmp / "probe.yaml")
    out = tmp / "out"
    return out, cfg, run_task(PROBE, TaskOptions(out=out, config=cfg, quiet=True))


def test_a_task_trains_evaluates_and_writes_its_metrics_and_report(finished):
    out, _, m = finished
    assert json.loads((out / "metrics.json").read_text()) == m
    task_part, videos_part = (out / "report.md").read_text().split("\n\n## Videos\n\n")
    assert task_part == f"# probe\n\nmean return {m['mean_return']:.2f}"  # what the task wrote, then the runner's videos
    # eval.video_episodes (2): the first evaluation seeds of the chosen checkpoint, one frame a step
    assert [(v["seed"], v["frames"]) for v in m["videos"]] == [(1_000_000, 20), (1_000_001, 20)]
    for v in m["videos"]:
        assert (out / "videos" / v["mp4"]).is_file() and (out / "videos" / v["gif"]).is_file()
        assert f"[![seed {v['seed']}: return {v['return']:.3g}, 20 steps](videos/{v['gif']})](videos/{v['mp4']})" \
            in videos_part
    assert m["train_env_steps"] == 1500 and m["episodes"] == 10
    # the config it trained has no task: section (evaluation settings are not the run's identity)
    assert "eval_episodes" not in (out / "run" / "config.yaml").read_text()
    # the checkpoint the task asks for (the best periodic evaluation's, where the run has one)
    assert m["checkpoint"] == "best" and m["checkpoint_step"] == Checkpointer(out / "run").load_best()[1]
    assert m["mean_return"] >= 15.0  # 20-step episodes; a random policy scores 5


def test_a_rerun_re_evaluates_a_finished_run_without_training(finished):
    out, cfg, first = finished
    before = (out / "run" / "progress.jsonl").read_text()
    again = run_task(PROBE, TaskOptions(out=out, config=cfg, overrides=["task.eval_episodes=3"], quiet=True))
    assert (out / "run" / "progress.jsonl").read_text() == before
    assert again["episodes"] == 3 and again["checkpoint_step"] == first["checkpoint_step"]
    assert json.loads((out / "metrics.json").read_text())["episodes"] == 3


def test_confirm_episodes_re_picks_a_finished_run_on_fresh_episodes(finished):
    out, cfg, first = finished
    best_step = Checkpointer(out / "run").load_best()[1]
    assert best_step < first["train_env_steps"]  # the probe's best is an earlier checkpoint: there is a choice
    before = (out / "run" / "progress.jsonl").read_text()
    m = run_task(PROBE, TaskOptions(out=out, config=cfg, overrides=["eval.confirm_episodes=6"], quiet=True))
    assert (out / "run" / "progress.jsonl").read_text() == before  # not part of the run's identity: no training
    pick = m["checkpoint_pick"]
    assert pick["episodes"] == 6 and pick["seed"] == 1_000_000 + 5  # after the periodic evaluation's 5 seeds
    assert (pick["best"]["step"], pick["latest"]["step"]) == (best_step, first["train_env_steps"])
    ahead = pick["best"]["mean_return"] > pick["latest"]["mean_return"]  # the probe's best_metric
    assert pick["chosen"] == ("best" if ahead else "latest") == m["checkpoint"]
    assert m["checkpoint_step"] == pick[pick["chosen"]]["step"]
    assert "## Checkpoint choice" in (out / "report.md").read_text()
    # kept in the run folder and read back by a rerun; a record whose choice does not follow from its
    # figures (an edited file) is played again
    kept = out / "run" / PICK_FILE
    assert json.loads(kept.read_text()) == pick
    assert run_task(PROBE, TaskOptions(out=out, config=cfg, overrides=["eval.confirm_episodes=6"],
                                       quiet=True))["checkpoint_pick"] == pick
    steps = {c: pick[c]["step"] for c in ("best", "latest")}
    expect = {k: pick[k] for k in ("metric", "episodes", "seed")}
    assert kept_record(kept, expect, steps) == pick
    kept.write_text(json.dumps({**pick, "chosen": "best" if pick["chosen"] == "latest" else "latest"}))
    assert kept_record(kept, expect, steps) is None
    assert kept_record(kept, {**expect, "episodes": 7}, steps) is None
    kept.write_text("[1, 2")
    assert kept_record(kept, expect, steps) is None
    assert run_task(PROBE, TaskOptions(out=out, config=cfg, overrides=["eval.confirm_episodes=6"],
                                       quiet=True))["checkpoint_pick"] == pick  # played again: the same figures


def test_nothing_to_confirm_where_the_best_is_the_last_checkpoint(finished, tmp_path):
    out, _, first = finished
    run_dir = tmp_path / "run"
    shutil.copytree(out / "run", run_dir)
    (run_dir / PICK_FILE).unlink(missing_ok=True)  # an earlier test's record
    best = run_dir / "checkpoints" / "best" / "best.json"
    best.write_text(json.dumps({**json.loads(best.read_text()), "step": first["train_env_steps"]}))
    cfg = saved_config(run_dir)
    cfg = cfg.model_copy(update={"eval": cfg.eval.model_copy(update={"confirm_episodes": 3})})
    assert confirm_best(run_dir, cfg) is None and not (run_dir / PICK_FILE).exists()


def test_confirmation_keeps_the_best_only_where_it_is_ahead():
    assert confirmed(2.0, 1.0, higher=True) and not confirmed(1.0, 1.0, higher=True)
    assert confirmed(0.1, 0.2, higher=False) and not confirmed(0.3, 0.2, higher=False)
    assert not confirmed(float("nan"), 0.2, higher=False) and confirmed(0.1, float("nan"), higher=False)


def test_a_killed_task_resumes_from_its_last_checkpoint(tmp_path):
    cfg = write_probe_config(tmp_path / "probe.yaml", total=1500, checkpoint_interval=500)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "probe_task.py"), str(out), str(cfg)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    killed = kill_after_checkpoint(proc, out / "run", 500, timeout=300)
    assert killed is not None and killed < 1500 and not (out / "metrics.json").exists()
    m = run_task(PROBE, TaskOptions(out=out, config=cfg, quiet=True))
    state = json.loads(next((out / "run" / "checkpoints").glob("step_*1500/state.json")).read_text())
    assert state["counters"]["resumes"] == 1 and m["train_env_steps"] == 1500
    steps = steps_logged(out / "run")
    assert steps == sorted(set(steps)) and steps[-1] == 1500   # each step logged once: resumed, not restarted


def test_bad_task_values_are_one_line_and_write_nothing(tmp_path):
    cfg = write_probe_config(tmp_path / "probe.yaml")
    for override, match in (("task.eval_episodes=0", "task.eval_episodes"), ("task.eval_episods=3", "eval_episods"),
                            ("env.id=CartPole-v1", "env.id must be pixelpilot/PixelProbe-v0")):
        out = tmp_path / override.split("=")[0]
        with pytest.raises((ConfigError, PixelpilotError)) as exc:
            run_task(PROBE, TaskOptions(out=out, config=cfg, overrides=[override], quiet=True))
        assert match in str(exc.value) and "\n" not in str(exc.value)
        assert not out.exists()


def test_a_flag_of_another_task_is_refused(tmp_path, capsys):
    assert main(["run", "cartpole", "--dream", "--out", str(tmp_path / "cp")]) == 2
    assert capsys.readouterr().err.strip() == "pixelpilot: error: --dream is not a flag of the cartpole task; drop it"
    assert not (tmp_path / "cp").exists()


def test_train_false_needs_a_trained_run(tmp_path):
    cfg = write_probe_config(tmp_path / "probe.yaml")
    with pytest.raises(PixelpilotError, match="task.train=false evaluates the run in .* but it has no checkpoint"):
        run_task(PROBE, TaskOptions(out=tmp_path / "out", config=cfg, overrides=["task.train=false"], quiet=True))


def test_out_must_be_new_empty_or_the_tasks_own(finished, tmp_path):
    out, cfg, _ = finished
    with pytest.raises(PixelpilotError, match="already holds a run, not the output of pixelpilot run"):
        run_task(PROBE, TaskOptions(out=out / "run", config=cfg, quiet=True))
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(PixelpilotError, match="files pixelpilot did not write"):
        run_task(PROBE, TaskOptions(out=mine, config=cfg, quiet=True))
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_run_help_lists_every_task_with_its_line(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    listed = text[text.index("tasks:"):].splitlines()[1:]
    summaries = task_summaries()
    assert [line.split()[0] for line in listed] == sorted(TASKS)
    for line in listed:
        name = line.split()[0]
        assert line.strip() == f"{name:20s}{summaries[name]}".strip() and len(summaries[name]) > 20


def test_every_registered_task_is_a_task_of_its_name():
    for name in TASKS:
        task = get_task(name)
        assert task.name == name and task.mode in ("max", "min")
        assert (ROOT / "src" / "pixelpilot" / "configs" / task.config).is_file()


def test_no_task_module_hides_a_submodule_of_its_package():
    """``import pixelpilot.tasks.driving.evaluate as ev`` must give the module, not a function of that name,
    and no name a task module imports is replaced by a submodule of the same name (robot's ``folds``)."""
    for module in TASKS.values():
        pkg = importlib.import_module(module)
        for sub in pkgutil.iter_modules(getattr(pkg, "__path__", [])):
            importlib.import_module(f"{module}.{sub.name}")
            assert inspect.ismodule(getattr(pkg, sub.name)), f"{module}.{sub.name}"
            tree = ast.parse(Path(pkg.__file__).read_text())
            imported = {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names
                        if n.module != f"{module}.{sub.name}"}
            assert sub.name not in imported, f"{module} imports a name {sub.name!r} that its submodule replaces"
