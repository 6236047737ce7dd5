"""pixelpilot sweep: grid x seeds on Ray Tune, each trial a run folder, the table's numbers from them,
a rerun resumes, and bad input is one line with nothing written."""

import ast
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pixelpilot.cli import main
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.evaluation.stats import t_ci95
from pixelpilot.runs.folder import is_run
from pixelpilot.sweeps.spec import parse_grid, parse_seeds, plan_sweep, read_sweep_section

tune = pytest.importorskip("ray.tune")

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--set", "train.total_timesteps=600", "--set", "agent.learning_starts=200", "--set", "eval.episodes=2",
        "--set", "train.log_interval=200", "--set", "train.checkpoint_interval=300", "--set", "agent.batch_size=16"]


def sweep_argv(out, *extra):
    return ["sweep", "--config", str(ROOT / "configs" / "cartpole.yaml"), "--grid", "agent.learning_rate=[1e-4,1e-3]",
            "--seeds", "0-1", "--out", str(out), "--quiet", *TINY, *extra]


def test_seed_and_grid_specs():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4] and parse_seeds("0,3,7") == [0, 3, 7] and parse_seeds("2") == [2]
    assert parse_seeds([1, 5]) == [1, 5] and parse_seeds(3) == [3]
    for bad in ("4-0", "a-b", "0,,1", "", "-1", "1,1", "0-99999999"):
        with pytest.raises(PixelpilotError, match="--seeds"):
            parse_seeds(bad)
    assert parse_grid(["agent.learning_rate=[1e-4,5e-4]", "agent.double=[true,false]"]) == {
        "agent.learning_rate": [1e-4, 5e-4], "agent.double": [True, False]}
    for bad in ("agent.learning_rate", "agent.learning_rate=1e-4", "=[1]", "agent.gamma=[]", "agent.gamma=[0.9"):
        with pytest.raises(PixelpilotError, match="--grid"):
            parse_grid([bad])
    assert t_ci95([1.0, 2.0, 3.0]) == pytest.approx((2 - 4.303 / np.sqrt(3), 2 + 4.303 / np.sqrt(3)))


@pytest.mark.parametrize("extra, match", [
    (["--grid", "agent.learnin_rate=[1,2]"], "learnin_rate"),
    (["--grid", "agent.learning_rate=[-1,1e-3]"], "learning_rate"),
    (["--grid", "agent.learning_rate=0.1"], "non-empty YAML list"),
    (["--seeds", "3-1"], "--seeds 3-1"),
    (["--address", "127.0.0.1:PORT"], "no Ray cluster answers there"),
    (["--address", "not an address"], "write HOST:PORT"),
    (["--task", "navigatoin"], "unknown task 'navigatoin'; choose one of: active-shooting, atari, cartpole"),
])
def test_bad_sweep_input_is_one_line_and_writes_nothing(tmp_path, capsys, extra, match):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))  # bound, not listening: refused at once
    out = tmp_path / "sweep"
    argv = sweep_argv(out)
    if "--grid" in extra:  # replace the grid
        i = argv.index("--grid")
        argv[i + 1] = extra[1]
        extra = extra[2:]
    argv += [e.replace("PORT", str(s.getsockname()[1])) for e in extra]
    assert main(argv) == 2
    s.close()
    err = capsys.readouterr().err.strip()
    assert match in err and err.count("\n") == 0, err
    assert not out.exists()


def test_a_task_config_needs_the_task_flag(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sweep", "--config", str(ROOT / "configs" / "illumination.yaml"), "--grid", "agent.gamma=[0.9]",
                 "--out", str(out)]) == 2
    assert "pass --task NAME" in capsys.readouterr().err and not out.exists()


def test_a_sweep_writes_run_folders_a_table_and_rays_results_and_resumes(ray_local, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(sweep_argv(out)) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["trials"] == 4 and summary["finished"] == 4 and summary["errored"] == 0
    plan = json.loads((out / "sweep.json").read_text())
    finals = {}
    for t in plan["trials"]:
        run = out / t["folder"]
        assert is_run(run) and (run / "progress.jsonl").is_file() and (run / "checkpoints" / "latest.json").is_file()
        assert t["config"]["train"]["seed"] == t["seed"]
        m = json.loads((run / "metrics.json").read_text())
        finals[(t["setting"], t["seed"])] = m["mean_return"]
    res = json.loads((out / "results.json").read_text())["settings"]
    for i, row in enumerate(res):
        vals = [finals[(i, s)] for s in (0, 1)]
        assert row["mean"] == pytest.approx(np.mean(vals)) and row["metric"] == "mean_return"
        assert (row["ci95_low"], row["ci95_high"]) == pytest.approx(t_ci95(vals))
        assert row["agent.learning_rate"] == [1e-4, 1e-3][i] and row["seeds_finished"] == 2
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [float(r["mean"]) for r in rows] == pytest.approx([r["mean"] for r in res])
    assert "| `00_agent.learning_rate=0.0001` |" in (out / "results.md").read_text()
    assert (out / "final_metric.png").stat().st_size > 1000
    # Ray's own results: the experiment restores, every trial's final report carries the final metric
    analysis = tune.ExperimentAnalysis(str(out / "ray" / "tune"))
    assert sorted(t.last_result["final_mean_return"] for t in analysis.trials) == pytest.approx(sorted(finals.values()))
    # the same command again: nothing retrains (each run's log is unchanged), the table is rewritten
    logs = {t["folder"]: (out / t["folder"] / "progress.jsonl").read_text() for t in plan["trials"]}
    assert main(sweep_argv(out)) == 0
    assert {f: (out / f / "progress.jsonl").read_text() for f in logs} == logs
    # another grid on the same folder is refused
    capsys.readouterr()
    argv = sweep_argv(out)
    argv[argv.index("--seeds") + 1] = "0-2"
    assert main(argv) == 2 and "holds a different sweep" in capsys.readouterr().err


@pytest.mark.slow
def test_a_sweep_killed_halfway_resumes_its_unfinished_trials(tmp_path):
    out = tmp_path / "sweep"
    argv = [sys.executable, "-m", "pixelpilot.cli", *sweep_argv(out)]
    argv[argv.index("train.total_timesteps=600")] = "train.total_timesteps=4000"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    p = subprocess.Popen(argv, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and not list(out.glob("trials/*/seed_*/checkpoints/step_*")):
        time.sleep(0.5)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    killed = {f.parent.parent for f in out.glob("trials/*/seed_*/checkpoints/step_*")}
    assert killed and not list(out.glob("trials/*/seed_*/metrics.json"))
    subprocess.run(argv, env=env, check=True, timeout=600, capture_output=True)
    for run in killed:  # resumed from its checkpoint, not started over: each step logged once
        state = json.loads(next((run / "checkpoints").glob("step_*4000/state.json")).read_text())
        assert state["counters"]["resumes"] >= 1
        steps = [json.loads(x)["step"] for x in (run / "progress.jsonl").read_text().splitlines()]
        assert steps == sorted(set(steps))
    res = json.loads((out / "results.json").read_text())["settings"]
    assert [r["seeds_finished"] for r in res] == [2, 2]


@pytest.mark.slow
def test_asha_stops_trials_early_and_the_table_says_so(ray_local, tmp_path, capsys):
    out = tmp_path / "asha"
    argv = sweep_argv(out, "--scheduler", "asha")
    argv[argv.index("--grid") + 1] = "agent.learning_rate=[1e-5,1e-4,1e-3,3e-3]"
    argv[argv.index("train.total_timesteps=600")] = "train.total_timesteps=2000"
    assert main(argv) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["scheduler"] == "asha"
    assert 0 < sum(r["seeds_finished"] for r in res["settings"]) < 8  # some trials stopped before the end
    assert any(r["unfinished_at_step"] for r in res["settings"])


def test_a_sweep_section_in_the_config_gives_the_grid_and_seeds(tmp_path):
    cfg = tmp_path / "cp.yaml"
    cfg.write_text((ROOT / "configs" / "cartpole.yaml").read_text()
                   + "\nsweep:\n  grid: {agent.gamma: [0.9, 0.99]}\n  seeds: 3-4\n  scheduler: median\n")
    section = read_sweep_section(cfg)
    assert section.grid == {"agent.gamma": [0.9, 0.99]} and section.scheduler == "median"
    for task in (None, "cartpole"):  # as pixelpilot train reads it, and as the task trains it
        plan = plan_sweep(cfg, task, section.grid, parse_seeds(section.seeds), ["train.total_timesteps=500"])
        got = [(t.config["agent"]["gamma"], t.config["train"]["seed"], t.config["train"]["total_timesteps"])
               for t in plan.trials]
        assert got == [(0.9, 3, 500), (0.9, 4, 500), (0.99, 3, 500), (0.99, 4, 500)]
        assert all("sweep" not in t.config for t in plan.trials)
        assert [t.folder for t in plan.trials][:2] == ["trials/00_agent.gamma=0.9/seed_3", "trials/00_agent.gamma=0.9/seed_4"]
    cfg.write_text("sweep: {grid: {agent.gamma: 0.9}}\n")
    with pytest.raises(PixelpilotError, match="sweep"):
        read_sweep_section(cfg)


def test_the_config_copy_a_task_sweep_reads_goes_with_its_process(tmp_path):
    """A task reads its config by path: the copy without the sweep: section lives in a temporary folder
    for the process, and is removed when it exits (it was left in /tmp by every sweep)."""
    cfg = tmp_path / "cp.yaml"
    cfg.write_text((ROOT / "configs" / "cartpole.yaml").read_text() + "\nsweep:\n  grid: {agent.gamma: [0.9]}\n")
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    code = ("import sys; from pathlib import Path; from pixelpilot.sweeps.spec import plan_sweep; "
            "plan = plan_sweep(Path(sys.argv[1]), 'cartpole', {'agent.gamma': [0.9]}, [0], []); "
            "print(len(list(Path(sys.argv[2]).glob('pixelpilot-sweep-*'))))")
    out = subprocess.run([sys.executable, "-c", code, str(cfg), str(scratch)], capture_output=True, text=True,
                         env={**os.environ, "TMPDIR": str(scratch)}, check=True).stdout
    assert out.strip() == "1"  # the copy was there while the process ran
    assert not list(scratch.glob("pixelpilot-sweep-*"))


def test_importing_pixelpilot_does_not_import_ray():
    """No module imports ray at import time (it is imported inside the functions that use it): checked on the
    source, since this test process has Ray loaded already."""
    top_level = []
    for f in sorted((ROOT / "src" / "pixelpilot").rglob("*.py")):
        tree = ast.parse(f.read_text())
        body = list(tree.body)
        for node in body:
            if isinstance(node, (ast.If, ast.Try)):  # module-level if/try blocks import at import time too
                body.extend(n for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom)))
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] == "ray" for n in names):
                top_level.append(f"{f.relative_to(ROOT)}:{node.lineno}")
    assert top_level == []


def _figures_of(run: Path) -> dict:
    """A run's learning figures without its clocks: progress and evaluation rows, and metrics.json."""
    clocks = {"time_s", "steps_per_s", "train_s", "wall_clock_s", "eval_s"}
    rows = {name: [{k: v for k, v in json.loads(line).items() if k not in clocks}
                   for line in (run / name).read_text().splitlines()]
            for name in ("progress.jsonl", "evaluations.jsonl")}
    metrics = json.loads((run / "metrics.json").read_text())
    return {**rows, "mean_return": metrics["mean_return"], "returns": metrics["returns"]}


def test_a_seed_sweep_reproduces_each_seeds_own_run(ray_local, tmp_path, capsys):
    """Results that hold (issue 40): a trial of a sweep is the run `pixelpilot train` and `evaluate` give
    for its seed, figure for figure (only the clocks differ)."""
    out = tmp_path / "sweep"
    argv = ["sweep", "--config", str(ROOT / "configs" / "cartpole.yaml"), "--grid", "agent.learning_rate=[1e-3]",
            "--seeds", "0-1", "--out", str(out), "--quiet", *TINY, "--set", "eval.interval=300"]
    assert main(argv) == 0
    plan = json.loads((out / "sweep.json").read_text())
    assert sorted(t["seed"] for t in plan["trials"]) == [0, 1]
    for t in plan["trials"]:
        alone = tmp_path / f"alone_{t['seed']}"
        assert main(["train", "--config", str(ROOT / "configs" / "cartpole.yaml"), "--out", str(alone), "--quiet",
                     *TINY, "--set", "eval.interval=300", "--set", "agent.learning_rate=1e-3",
                     "--set", f"train.seed={t['seed']}"]) == 0
        trial = json.loads((out / t["folder"] / "metrics.json").read_text())
        assert main(["evaluate", "--run", str(alone), "--episodes", str(trial["episodes"])]) == 0
        assert _figures_of(out / t["folder"]) == _figures_of(alone), t["folder"]
    capsys.readouterr()
