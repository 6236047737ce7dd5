"""A sweep of hostile command lines on one trained run (slow tier): each exits 2 with one line that
names the problem; none gives a traceback."""

from __future__ import annotations

import json
import shutil

import pytest

from helpers import snapshot, tiny_config
from pixelpilot.cli import main
from pixelpilot.training.loop import train

CK = "checkpoints/step_000000000600"


def _write(rel, text):
    return lambda r: (r / rel).write_text(text)


def _edit_json(rel, **changes):
    return lambda r: (r / rel).write_text(json.dumps({**json.loads((r / rel).read_text()), **changes}))


def _replace(rel):
    def mutate(r):
        shutil.rmtree(r / rel)
        (r / rel).write_text("x")
    return mutate


def _nothing(r):
    pass


BOMB = "[&a [1,1,1,1,1,1,1,1,1,1], " + ", ".join(
    f"&{b} [" + ",".join([f"*{a}"] * 10) + "]" for a, b in zip("abcd", "bcde")) + ", [" + ",".join(["*e"] * 10) + "]]"
CASES = [
    ("config_not_a_mapping", _write("config.yaml", "[1, 2]"), ["evaluate", "--run", "RUN"],
     "config.yaml: top level must be a mapping of sections"),
    ("surrogate_missing", _nothing, ["attack", "--run", "RUN", "--out", "DIR/a", "--attack",
                                     "transfer:surrogate=/nonexistent", "--episodes", "1"], "/nonexistent is not a pixelpilot run"),
    ("compare_not_a_run", lambda r: (r.parent / "g").mkdir(), ["attack", "--run", "RUN", "--out", "DIR/a",
                                                               "--compare", "DIR/g", "--episodes", "1"], "is not a pixelpilot run"),
    ("checkpoints_is_a_file", _replace("checkpoints"), ["train", "--resume", "RUN", "--quiet"],
     "checkpoints is a file, not the run's checkpoint folder"),
    ("best_json_outside", _write("checkpoints/best/best.json", json.dumps({"step": 1, "mean_return": 1, "file": "../x"})),
     ["evaluate", "--run", "RUN", "--checkpoint", "best"], "'file' must name a model*.safetensors in"),
    ("state_json_huge", _write(CK + "/state.json", " " * (17 * 2**20) + "{}"), ["evaluate", "--run", "RUN"],
     "state.json is larger than 16,384 KiB"),
    ("progress_row_not_a_row", _write("progress.jsonl", "[1,2]\n{\"step\": 1}\n"), ["train", "--resume", "RUN", "--quiet"],
     "progress.jsonl line 1 is not a row with a numeric 'step'"),
    ("lock_is_a_folder", lambda r: ((r / ".lock").unlink(), (r / ".lock").mkdir()), ["train", "--resume", "RUN", "--quiet"],
     ".lock (Is a directory)"),
    ("latest_names_a_file", _replace(CK), ["evaluate", "--run", "RUN"], "names step_000000000600, which is missing"),
    ("latest_step_mismatch", _write("checkpoints/latest.json", json.dumps({"step": 5, "path": "step_000000000600"})),
     ["evaluate", "--run", "RUN"], "'step' must be the step of step_000000000600 (got 5)"),
    ("optimizer_garbage", _write(CK + "/optimizer.safetensors", "xx"), ["train", "--resume", "RUN", "--quiet"],
     "is missing or corrupt (optimizer.safetensors: SafetensorError"),
    ("rng_state_bad", _edit_json(CK + "/state.json", rng={"actions": {"x": 1}, "torch": [1, 2]}),
     ["train", "--resume", "RUN", "--quiet"], "optimizer or RNG state does not load (ValueError"),
    ("param_groups_bad", _edit_json(CK + "/state.json", optimizer={"param_groups": [{"lr": "x"}], "plain_state": {}}),
     ["train", "--resume", "RUN", "--quiet"], "optimizer or RNG state does not load (KeyError: 'params')"),
    ("attack_episodes_0", _nothing, ["attack", "--run", "RUN", "--out", "DIR/a", "--episodes", "0"],
     "--episodes 0: need 1 to 100,000 episodes"),
    ("attack_seed_negative", _nothing, ["attack", "--run", "RUN", "--out", "DIR/a", "--seed", "-5"], "--seed -5"),
    ("attack_out_a_file", lambda r: (r.parent / "f").write_text("x"), ["attack", "--run", "RUN", "--out", "DIR/f"],
     "is a file, not a folder"),
    ("evaluate_run_a_file", _nothing, ["evaluate", "--run", "RUN/config.yaml"], "a file, not a folder"),
    ("defend_out_the_run", _nothing, ["defend", "--run", "RUN", "--defense", "augment", "--out", "RUN"],
     "is not an empty folder"),
    ("set_alias_bomb", _nothing, ["train", "--out", "DIR/n", "--set", "env.kwargs=" + BOMB],
     "--set env.kwargs: expands to more than 100,000 values"),
    ("set_deep", _nothing, ["train", "--out", "DIR/n", "--set", "env.kwargs=" + "[" * 5000 + "]" * 5000],
     "--set env.kwargs: nested too deeply"),
    ("config_a_folder", _nothing, ["train", "--config", "DIR", "--out", "DIR/n"], "is a folder, not a file"),
    ("replay_json_a_list", _write(CK + "/replay/replay.json", "[]"), ["train", "--resume", "RUN", "--quiet"],
     "replay.json holds a JSON list, not a dict"),
    ("replay_num_valid", _edit_json(CK + "/replay/replay.json", num_valid=10**9), ["train", "--resume", "RUN", "--quiet"],
     "replay.json: num_valid does not match valid.npy"),
    ("best_json_nan", _write("checkpoints/best/best.json", '{"step": 1, "mean_return": NaN}'),
     ["evaluate", "--run", "RUN", "--checkpoint", "best"], "best.json is not valid JSON (NaN is not JSON)"),
]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    train(tiny_config(), d / "run", quiet=True)
    return d


@pytest.mark.slow
@pytest.mark.parametrize("name,mutate,argv,words", CASES, ids=[c[0] for c in CASES])
def test_hostile_command_line(base, tmp_path, capsys, name, mutate, argv, words):
    d = tmp_path / name
    shutil.copytree(base, d)
    mutate(d / "run")
    before = snapshot(d)
    assert main([a.replace("RUN", str(d / "run")).replace("DIR", str(d)) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pixelpilot: error: ") and err.count("\n") == 1 and words in err, err
    assert snapshot(d) == before


@pytest.mark.slow
@pytest.mark.parametrize("task,setting,words", [
    ("illumination", "task.bogus=1", "unknown key 'task.bogus'"),
    ("navigation", "task.bogus=1", "unknown key 'task.bogus'"),
    ("cartpole", "train.seed=-1", "'train.seed': Input should be greater than or equal to 0 (got -1)"),
])
def test_run_with_a_bad_setting_writes_no_out_folder(task, setting, words, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", task, "--quiet", "--out", str(out), "--set", setting]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not out.exists()
