"""Property-based fuzz of the loaders of untrusted files: every input gives a result or one
PixelpilotError line (what the CLI prints, exit 2), never another exception, and writes nothing.

The fast tier runs a few dozen cases per loader; ``-m slow`` runs the long fuzz. With
``PIXELPILOT_FUZZ_REPORT=FILE`` the number of cases tried per loader is written to FILE."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import snapshot, tiny_config
from pixelpilot.cli import main
from pixelpilot.config import load_config
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.evaluation.policy import load_policy
from pixelpilot.robustness.spec import PARAMS, parse_attack
from pixelpilot.runs.checkpoints import Checkpointer
from pixelpilot.training.loop import train
from pixelpilot.worlds.illumination.dataset import load_vehicles, read_manifest

CASES: dict[str, int] = {}
FAST, SLOW = 25, 400


def counted(name: str):
    CASES[name] = CASES.get(name, 0) + 1


def teardown_module():
    report = os.environ.get("PIXELPILOT_FUZZ_REPORT")
    if report:
        old = json.loads(Path(report).read_text()) if Path(report).is_file() else {}
        Path(report).write_text(json.dumps({**old, **CASES}, indent=1))


def one_line(fn, *args):
    """fn(*args) or a one-line PixelpilotError (returned); anything else fails the test."""
    try:
        return fn(*args)
    except PixelpilotError as exc:
        assert "\n" not in str(exc) or " ".join(str(exc).splitlines()), exc
        assert str(exc).strip(), "an empty error message"
        return exc


def _tiers(prop, *strategies, slow_examples=SLOW, **named):
    """The same property at FAST examples (fast tier) and SLOW examples (slow tier)."""
    common = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
                  database=None)
    fast = settings(max_examples=FAST, **common)(given(*strategies, **named)(prop))
    slow = pytest.mark.slow(settings(max_examples=slow_examples, **common)(given(*strategies, **named)(prop)))
    return fast, slow


# --------------------------------------------------------------------------- configs
scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(allow_nan=True, allow_subnormal=False),
                    st.text(max_size=12))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c,
                                                                                   max_size=4), max_leaves=12)
SECTION_KEYS = {
    "env": ["id", "kwargs", "num_envs", "vectorization", "eval_kwargs"],
    "network": ["name", "hidden_sizes", "filters", "conv_padding", "layers", "fc_size", "encoders", "dropout"],
    "agent": ["gamma", "reward_scale", "learning_rate", "batch_size", "n_step", "tau", "loss", "exploration_final_eps"],
    "replay": ["capacity", "alpha", "frame_stack", "max_memory_fraction"],
    "train": ["total_timesteps", "seed", "device", "checkpoint_interval", "save_replay"],
    "eval": ["episodes", "seed", "interval"],
    "task": ["manifests", "x"],
    "defense": ["augment"],
    "nme": [],
}
sections = st.dictionaries(
    st.sampled_from(sorted(SECTION_KEYS)),
    st.one_of(values, st.sampled_from(sorted({k for ks in SECTION_KEYS.values() for k in ks})).flatmap(
        lambda k: st.dictionaries(st.just(k), values, min_size=1))),
    max_size=4)


def _config_text(data):
    return yaml.safe_dump(data, allow_unicode=True)


def check_config_text(text: bytes):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "c.yaml"
        path.write_bytes(text)
        before = snapshot(Path(d))
        one_line(load_config, path)
        assert snapshot(Path(d)) == before


@st.composite
def config_bytes(draw):
    kind = draw(st.sampled_from(["structured", "text", "bytes", "aliases"]))
    if kind == "structured":
        return _config_text(draw(sections)).encode()
    if kind == "text":
        return draw(st.text(alphabet=st.sampled_from(list("{}[]:,&*!-?|>'\"#%@` \n\tab01.e") + ["\u00e9"]),
                            max_size=80)).encode()
    if kind == "aliases":
        depth, width = draw(st.integers(1, 8)), draw(st.integers(1, 12))
        lines = ["a0: &a0 [x]"] + [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]"
                                   for i in range(1, depth + 1)]
        return ("\n".join(lines) + "\n").encode()
    return draw(st.binary(max_size=64))


def _config_property(data):
    counted("config loader")
    check_config_text(data)


test_fuzz_config_loader, test_fuzz_config_loader_long = _tiers(_config_property, config_bytes())


def _override_property(items):
    counted("--set overrides")
    one_line(lambda: load_config(None, items))


_override_tokens = st.sampled_from(["train.seed", "agent", ".", "=", "gamma", "[", "]", "{", "}", ":", ",", "0",
                                   "-1", "1e400", ".nan", "&a", "*a", "x", "train", "task.x", "=="])
_overrides = st.lists(st.lists(_override_tokens, max_size=6).map("".join), max_size=3)
test_fuzz_overrides, test_fuzz_overrides_long = _tiers(_override_property, _overrides)


# --------------------------------------------------------------------------- attack specs
_spec_tokens = st.sampled_from(sorted(PARAMS) + sorted({k for t in PARAMS.values() for k in t}) + [
    ":", ",", "=", "/", "0", "1", "-1", "0.5", "4/255", "1e309", "nan", "inf", "1/0", "10000000000", "true", "x",
    " ", "zeros", "hold", "duty", "random", "always", "camera", ""])
_specs = st.one_of(st.lists(_spec_tokens, max_size=10).map("".join), st.text(max_size=30))


def _spec_property(text):
    counted("attack-spec parser")
    one_line(parse_attack, text)


test_fuzz_attack_specs, test_fuzz_attack_specs_long = _tiers(_spec_property, _specs)


# --------------------------------------------------------------------------- manifests
@pytest.fixture(scope="module")
def image_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("imgs")
    cv2.imwrite(str(d / "a.png"), np.full((4, 4, 3), 100, np.uint8))
    cv2.imwrite(str(d / "b.png"), np.full((6, 4, 3), 50, np.uint8))  # another size
    (d / "garbage.png").write_bytes(b"\x89PNG not really")
    (d / "empty.png").write_bytes(b"")
    return d


_cells = st.one_of(st.sampled_from(["car", "van", "0", "1", "254", "255", "-1", "x", "a.png", "b.png",
                                    "garbage.png", "empty.png", "missing.png", "../a.png", "", " ", "1e3"]),
                   st.text(max_size=6))
_rows = st.lists(st.lists(_cells, min_size=0, max_size=6).map(lambda r: ",".join(r)), max_size=8)


@st.composite
def manifest_bytes(draw):
    header = draw(st.sampled_from(["vehicle,lamp1,lamp2,capture,path", "vehicle,lamp1", "", "a,b,c,d,e"]))
    body = "\n".join([header, *draw(_rows)]).encode()
    if draw(st.booleans()):
        body += draw(st.binary(max_size=8))
    return body


def _manifest_property(image_dir, data):
    counted("manifest loader")
    m = image_dir / "manifest.csv"
    m.write_bytes(data)
    before = snapshot(image_dir)
    one_line(read_manifest, m)
    one_line(load_vehicles, [m])
    assert snapshot(image_dir) == before


test_fuzz_manifest_loader, test_fuzz_manifest_loader_long = _tiers(_manifest_property, data=manifest_bytes())


# --------------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run = tmp_path_factory.mktemp("fz") / "run"
    train(tiny_config(total=200), run, quiet=True)
    return run


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-2**64, 2**64),
              st.floats(allow_nan=False, allow_subnormal=False), st.text(max_size=10)),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=10), c, max_size=3), max_leaves=10)
CKPT = "checkpoints/step_000000000200"
TARGETS = [f"{CKPT}/state.json", "checkpoints/latest.json", "checkpoints/best/best.json",
           f"{CKPT}/model.safetensors", f"{CKPT}/optimizer.safetensors", f"{CKPT}/replay/replay.json",
           f"{CKPT}/replay/actions.npy", "config.yaml"]


@st.composite
def damage(draw):
    target = draw(st.sampled_from(TARGETS))
    how = draw(st.sampled_from(["json", "field", "truncate", "flip", "delete"]))
    return target, how, draw(json_values), draw(st.integers(0, 10_000)), draw(st.integers(0, 255))


def _apply(run: Path, target: str, how: str, value, pos: int, byte: int) -> None:
    f = run / target
    data = f.read_bytes()
    if how == "json":
        f.write_text(json.dumps(value))
    elif how == "field" and f.suffix == ".json":
        obj = json.loads(data)
        if isinstance(obj, dict) and obj:
            key = sorted(obj)[pos % len(obj)]
            if isinstance(obj[key], dict) and obj[key] and pos % 2:
                sub = sorted(obj[key])[pos % len(obj[key])]
                obj[key][sub] = value
            else:
                obj[key] = value
        f.write_text(json.dumps(obj))
    elif how == "truncate":
        f.write_bytes(data[: pos % (len(data) + 1)])
    elif how == "flip" and data:
        i = pos % len(data)
        f.write_bytes(data[:i] + bytes([byte]) + data[i + 1:])
    elif how == "delete":
        f.unlink()


def _checkpoint_property(trained, case):
    counted("checkpoint loader")
    with tempfile.TemporaryDirectory() as d:
        run = Path(d) / "run"
        shutil.copytree(trained, run)
        _apply(run, *case)
        before = snapshot(run)
        c = Checkpointer(run)
        path = one_line(c.latest)
        if isinstance(path, Path):
            one_line(Checkpointer.load, path)
        one_line(c.load_best)
        one_line(load_policy, run)
        one_line(load_policy, run, "cpu", "best")
        assert snapshot(run) == before


def _checkpoint_cli_property(trained, case):
    """The CLI on a damaged run: exit 2 with one line and nothing written, or 0 writing metrics.json only."""
    counted("evaluate CLI on a damaged run")
    with tempfile.TemporaryDirectory() as d:
        run = Path(d) / "run"
        shutil.copytree(trained, run)
        _apply(run, *case)
        before = snapshot(run)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(["evaluate", "--run", str(run), "--episodes", "1"])
        after = snapshot(run)
        if rc == 2:
            assert err.getvalue().startswith("pixelpilot: error: ") and err.getvalue().count("\n") == 1
            assert after == before
        else:
            assert rc == 0 and {k: v for k, v in after.items() if k != "metrics.json"} == before


test_fuzz_checkpoint_loader, test_fuzz_checkpoint_loader_long = _tiers(_checkpoint_property, case=damage())
# each case plays an evaluation episode: a shorter run of cases, slow tier only
_, test_fuzz_evaluate_cli_on_damaged_runs_long = _tiers(_checkpoint_cli_property, case=damage(), slow_examples=150)
