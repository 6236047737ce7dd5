"""Every config error: one line naming the key and the fix, exit status 2, nothing written."""

import pytest

from pixelpilot.cli import main
from pixelpilot.config import load_config
from pixelpilot.core.errors import ConfigError

GOOD = """
name: t
env: {id: CartPole-v1}
agent: {learning_rate: 1e-3, gamma: 0.9}
train: {total_timesteps: 100}
"""


def write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_config_and_scientific_notation(tmp_path):
    cfg = load_config(write(tmp_path, GOOD), ["agent.double=false", "replay.capacity=500"])
    assert cfg.agent.learning_rate == 1e-3 and isinstance(cfg.agent.learning_rate, float)
    assert cfg.agent.double is False and cfg.replay.capacity == 500


@pytest.mark.parametrize("text, overrides, message", [
    ("env: {id: [unclosed", [], "line 1 malformed YAML"),
    ("agent: {gamma: 0.9}\nbogus: 1\n", [], "unknown key 'bogus'"),
    ("agent: {gamme: 0.9}\n", [], "unknown key 'agent.gamme'"),
    ("agent: {batch_size: many}\n", [], "'agent.batch_size': Input should be a valid integer (got 'many')"),
    ("agent: {batch_size: 3.5}\n", [], "'agent.batch_size': Input should be a valid integer"),
    ("agent: {double: 'yes'}\n", [], "'agent.double': Input should be a valid boolean"),
    ("agent: {gamma: 1.5}\n", [], "'agent.gamma': Input should be less than or equal to 1 (got 1.5)"),
    ("replay: {capacity: 0}\n", [], "'replay.capacity': Input should be greater than or equal to 1"),
    ("agent: {loss: l1}\n", [], "'agent.loss': Input should be 'huber' or 'mse'"),
    ("env: {vectorization: gpu}\n", [], "'env.vectorization'"),
    ("agent: {exploration_initial_eps: 0.1, exploration_final_eps: 0.5}\n", [],
     "exploration_final_eps must be <= agent.exploration_initial_eps"),
    ("- a\n- b\n", [], "top level must be a mapping"),
    (GOOD, ["agent.gamma"], "is not KEY=VALUE"),
    (GOOD, ["agent.gamma.x=1"], "'gamma' is not a section"),
    (GOOD, ["train.seed=-1"], "'train.seed': Input should be greater than or equal to 0"),
    (GOOD, ["network.hidden_sizes=[a]"], "'network.hidden_sizes.0'"),
])
def test_config_errors_name_the_key(tmp_path, text, overrides, message):
    with pytest.raises(ConfigError) as exc:
        load_config(write(tmp_path, text), overrides)
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


def test_cli_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys):
    cfg = write(tmp_path, "agent: {gamme: 0.9}\n")
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown key 'agent.gamme'" in err
    assert not out.exists()


@pytest.mark.parametrize("overrides, message", [
    (["env.id=NoSuchEnv-v0"], "env.id: cannot make 'NoSuchEnv-v0'"),
    (["network.name=resnet"], "unknown network 'resnet'"),
    (["env.id=Acrobot-v1", "env.vectorization=native"], "has no natively batched version"),
    (["env.kwargs={bogus_arg: 1}"], "env.kwargs"),
])
def test_cli_bad_names_exit_2_and_write_nothing(tmp_path, capsys, overrides, message):
    out = tmp_path / "run"
    args = ["train", "--config", str(write(tmp_path, GOOD)), "--out", str(out), "--quiet"]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0
    assert not out.exists()


def test_missing_config_file(tmp_path, capsys):
    assert main(["train", "--config", str(tmp_path / "nope.yaml")]) == 2
    assert "not found" in capsys.readouterr().err
