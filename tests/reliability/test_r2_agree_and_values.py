"""Issue 41: files that agree with each other, and values that cannot work, refused before any work
with one line naming the key (exit 2, nothing written). On main at f07335d each case ran (on defaults,
with 0 updates, until the weights diverged, or until every sweep trial had trained) or was labelled
"same config"."""

from __future__ import annotations

import json
import math

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import TOTAL, tiny_config, write_config
from pixelpilot.config import config_from_dict, load_config, parse_yaml, validate_section
from pixelpilot.core.errors import ConfigError, PixelpilotError
from pixelpilot.runs.checkpoints import read_state
from pixelpilot.tasks.illumination import IlluminationTaskConfig
from pixelpilot.tasks.robot.config import RobotTaskConfig
from round2 import copy_run, refused, trained  # noqa: F401  (trained: a fixture)

STEP = f"step_{TOTAL:012d}"


# --------------------------------------------------------------------------- files that agree
def test_counters_that_disagree_with_the_checkpoints_step_are_refused(trained, tmp_path, capsys):
    run = copy_run(trained, tmp_path / "run")
    f = run / "checkpoints" / STEP / "state.json"
    state = json.loads(f.read_text())
    state["counters"]["env_steps"] = 100
    f.write_text(json.dumps(state))
    refused(["train", "--resume", run, "--quiet"], capsys, "counters say env step 100", STEP, folder=run)
    refused(["evaluate", "--run", run], capsys, "counters say env step 100", folder=run)


def test_an_empty_config_yaml_is_refused_not_run_on_defaults(trained, tmp_path, capsys):
    run = copy_run(trained, tmp_path / "run")
    (run / "config.yaml").write_text("")
    refused(["evaluate", "--run", run], capsys, "config.yaml is empty", folder=run)
    refused(["train", "--resume", run, "--quiet"], capsys, "config.yaml is empty", folder=run)


@pytest.mark.parametrize("change, words", [
    ({"env": {"id": "Acrobot-v1"}}, "another env"),
    ({"agent": {"gamma": 0.5}}, "agent.gamma"),
])
def test_attack_compare_against_another_env_or_config_is_refused(trained, tmp_path, capsys, change, words):
    other = copy_run(trained, tmp_path / "other")
    data = yaml.safe_load((other / "config.yaml").read_text())
    for section, values in change.items():
        data[section].update(values)
    (other / "config.yaml").write_text(yaml.safe_dump(data))
    out = tmp_path / "cmp"
    refused(["attack", "--run", trained, "--compare", other, "--out", out, "--episodes", "1"], capsys, words)
    assert not out.exists()


@settings(max_examples=25, deadline=None)
@given(steps=st.integers(0, 10**9).filter(lambda s: s != TOTAL))
def test_any_counter_but_the_folders_step_is_refused(trained, tmp_path_factory, steps):
    folder = tmp_path_factory.mktemp("state") / STEP
    folder.mkdir()
    state = json.loads((trained / "checkpoints" / STEP / "state.json").read_text())
    state["counters"]["env_steps"] = steps
    (folder / "state.json").write_text(json.dumps(state))
    with pytest.raises(PixelpilotError, match=f"counters say env step {steps:,} but the checkpoint is {STEP}"):
        read_state(folder)
    state["counters"]["env_steps"] = TOTAL
    (folder / "state.json").write_text(json.dumps(state))
    assert read_state(folder)["counters"]["env_steps"] == TOTAL


# --------------------------------------------------------------------------- values that cannot work
TRAIN_CASES = [
    (["--set", "env.kwargs={reward_threshold: .nan}"], "env.kwargs.reward_threshold is NaN or infinite"),
    (["--set", "env.eval_kwargs={shaping: [1, -.inf]}"], "env.eval_kwargs.shaping.1 is NaN or infinite"),
    (["--set", "agent.batch_size=64", "--set", "replay.capacity=32"], "agent.batch_size=64 is more than replay."),
    (["--set", "train.total_timesteps=10000000000000000"], "'train.total_timesteps'"),
    (["--set", "network.hidden_sizes=[1000000,1000000]"], "network: 1,000,008,000,002 parameters need"),
    (["--set", "agent..gamma=0.9"], "the key 'agent..gamma' is not SECTION.KEY"),
    (["--set", "defense={adversarial: {start_step: 5000}}"], "defense.adversarial.start_step=5000"),
    (["--set", "env.kwargs={render_mode: human}"], "render_mode=human needs a display"),
]


@pytest.mark.parametrize("extra, words", TRAIN_CASES)
def test_train_values_that_cannot_work_are_refused_before_any_work(tmp_path, capsys, monkeypatch, extra, words):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    refused(["train", "--config", cfg, "--out", tmp_path / "run", "--quiet", *extra], capsys, words)
    assert not (tmp_path / "run").exists()


def test_duplicate_yaml_keys_and_sections_are_refused(tmp_path, capsys):
    f = tmp_path / "c.yaml"
    f.write_text("agent:\n  gamma: 0.9\n  gamma: 0.5\n")
    refused(["train", "--config", f, "--out", tmp_path / "run"], capsys, "key 'gamma' is given twice (lines 2 and 3)")
    f.write_text("agent: {gamma: 0.9}\ntrain: {seed: 1}\nagent: {double: false}\n")
    refused(["train", "--config", f, "--out", tmp_path / "run"], capsys, "key 'agent' is given twice (lines 1 and 3)")
    assert not (tmp_path / "run").exists()


def test_cartpole_refuses_unknown_task_keys(tmp_path, capsys):
    refused(["run", "cartpole", "--out", tmp_path / "cp", "--set", "task.episodes=5"], capsys,
            "unknown key 'task.episodes'")
    assert not (tmp_path / "cp").exists()


def test_an_unknown_detector_architecture_is_refused_when_the_config_is_read():
    with pytest.raises(ConfigError, match="detector arch='huge' is invalid"):
        validate_section(RobotTaskConfig, {"detector": {"arch": "huge"}}, "task", "robot.yaml")


def test_a_sweep_grid_over_the_seed_beside_seeds_is_refused(tmp_path, capsys):
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    refused(["sweep", "--config", cfg, "--grid", "train.seed=[1,2]", "--seeds", "0-1", "--out", tmp_path / "sw"],
            capsys, "--grid train.seed")
    assert not (tmp_path / "sw").exists()


def test_an_unknown_sweep_metric_is_refused_before_any_trial(tmp_path, capsys):
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    refused(["sweep", "--config", cfg, "--grid", "agent.gamma=[0.9,0.99]", "--metric", "mean_retrun",
             "--out", tmp_path / "sw"], capsys, "--metric mean_retrun", "mean_return")
    assert not (tmp_path / "sw").exists()


# --------------------------------------------------------------------------- generated cases
finite = st.floats(allow_nan=False, allow_infinity=False, width=32, allow_subnormal=False)  # torch flushes denormals
leaf = st.one_of(finite, st.integers(-5, 5), st.booleans(), st.text(max_size=3))
nested = st.recursive(leaf, lambda kids: st.one_of(st.lists(kids, max_size=3),
                                                   st.dictionaries(st.text("abc", min_size=1, max_size=2), kids,
                                                                   max_size=3)), max_leaves=8)


def _plant(value, path, bad):
    """(``value`` with ``bad`` put where ``path``, a list of choices, leads; the keys on the way)."""
    if isinstance(value, dict) and value and path:
        k = sorted(value)[path[0] % len(value)]
        inner, where = _plant(value[k], path[1:], bad)
        return {**value, k: inner}, [k, *where]
    if isinstance(value, list) and value and path:
        i = path[0] % len(value)
        inner, where = _plant(value[i], path[1:], bad)
        return [*value[:i], inner, *value[i + 1:]], [str(i), *where]
    return bad, []


@settings(max_examples=80, deadline=None)
@given(section=st.sampled_from(["kwargs", "eval_kwargs", "task"]), value=st.dictionaries(
    st.text("xyz", min_size=1, max_size=2), nested, min_size=1, max_size=3),
    path=st.lists(st.integers(0, 5), min_size=1, max_size=4), bad=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_a_non_finite_number_anywhere_in_kwargs_or_task_is_refused_by_its_key(section, value, path, bad):
    planted, where = _plant(value, path, bad)
    data = {"task": planted} if section == "task" else {"env": {section: planted}}
    assert config_from_dict({"env": {"kwargs": value}, "task": value}) is not None  # finite: accepted
    name = ".".join(["task" if section == "task" else f"env.{section}", *where])
    with pytest.raises(ConfigError, match=f"{name.replace('.', '[.]')} is NaN or infinite"):
        config_from_dict(data)


@settings(max_examples=80, deadline=None)
@given(parts=st.lists(st.text("ab_. -", max_size=4), min_size=1, max_size=4))
def test_a_set_key_is_accepted_only_as_dotted_names(parts):
    key = ".".join(parts)
    ok = all(p and (p[0].isalnum() or p[0] == "_") and all(c.isalnum() or c in "_-" for c in p)
             for p in key.strip().split("."))
    if ok:
        try:
            load_config(None, [f"{key}=1"])
        except ConfigError as exc:
            assert "is not SECTION.KEY" not in str(exc)
    else:
        with pytest.raises(ConfigError):
            load_config(None, [f"{key}=1"])


@settings(max_examples=40, deadline=None)
@given(keys=st.lists(st.sampled_from(["gamma", "double", "tau", "loss"]), min_size=2, max_size=5))
def test_a_yaml_mapping_with_a_repeated_key_is_refused(keys):
    text = "agent:\n" + "".join(f"  {k}: 1\n" for k in keys)
    if len(set(keys)) < len(keys):
        with pytest.raises(ConfigError, match="is given twice"):
            parse_yaml(text, "c.yaml")
    else:
        assert parse_yaml(text, "c.yaml") == {"agent": {k: 1 for k in keys}}


def test_impossible_world_settings_are_refused_when_the_env_is_made(tmp_path, capsys):
    cfg = write_config(tmp_path / "c.yaml", tiny_config())
    refused(["train", "--config", cfg, "--out", tmp_path / "run", "--set", "env.id=pixelpilot/Navigation-v0",
             "--set", "env.kwargs={grid: 5, min_goal_distance: 9}", "--set", "network.name=navigation"], capsys,
            "min_goal_distance", "at most 8")
    with pytest.raises(ConfigError, match="train_vehicles lists white_sedan twice"):
        validate_section(IlluminationTaskConfig, {"train_vehicles": ["white_sedan", "white_sedan"]}, "task", "i.yaml")
    assert not (tmp_path / "run").exists()
