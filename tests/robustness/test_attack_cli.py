"""`pixelpilot attack` end to end on tiny trained PixelProbe runs (a few seconds of training each)."""

import json

import pytest

from pixelpilot.cli import main

ATTACK_KEYS = {
    "mean_return",
    "return_ci95",
    "std_return",
    "returns",
    "failure_rate",
    "action_distribution",
    "action_shift",
    "action_shift_tv",
    "return_drop",
    "return_retained",
    "attacked_fraction",
    "eval_seconds",
    "time_ratio_vs_clean",
    "kind",
    "sensor",
    "channel",
}


def test_attack_end_to_end_writes_metrics_report_and_figures(image_run, tmp_path, capsys):
    out = tmp_path / "attack"
    specs = [
        "dos",
        "dos:schedule=duty,duty=0.5",
        "replay:record=5",
        "pgd:eps=64/255,steps=5",
        f"transfer:surrogate={image_run},eps=64/255,steps=3",
        "action_drop:p=1,action=0",
    ]
    argv = [
        "attack",
        "--run",
        str(image_run),
        "--out",
        str(out),
        "--episodes",
        "4",
        "--seed",
        "7",
        "--defense",
        "detector",
    ]
    for s in specs:
        argv += ["--attack", s]
    assert main(argv) == 0, capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert {p.name for p in out.iterdir()} == {
        "metrics.json",
        "report.md",
        "rewards.png",
        "actions.png",
        "saliency.png",
    }
    assert m["seeds"] == [7, 8, 9, 10] and m["episodes"] == 4 and m["checkpoint"] == "latest"
    assert set(m["attacks"]) == set(specs) and sorted(m["ranking"]) == sorted(specs)
    for s in specs:
        assert ATTACK_KEYS <= set(m["attacks"][s]), s
    clean, a = m["clean"], m["attacks"]
    assert clean["mean_return"] >= 18  # the probe agent reads its pixels
    assert a["dos"]["mean_return"] < clean["mean_return"] - 8  # and is blind without them
    assert a["dos"]["attacked_fraction"] == 1 and a["dos:schedule=duty,duty=0.5"]["attacked_fraction"] == 0.5
    assert a["dos"]["action_shift_tv"] > 0.3 and a["dos"]["failure_rate"] == 1.0
    # a 64-level PGD flips some of this agent's choices; the dropped actions (all 0) land 1 in 4 cues
    assert a["pgd:eps=64/255,steps=5"]["mean_return"] < clean["mean_return"] - 2
    assert a["action_drop:p=1,action=0"]["action_distribution"] == clean["action_distribution"]
    assert abs(a["action_drop:p=1,action=0"]["mean_return"] - 5) <= 3
    assert m["ranking"][0] in ("dos", "pgd:eps=64/255,steps=5", "action_drop:p=1,action=0")
    # the detector: calibrated on other seeds, quiet on clean data, fires on the replay
    assert clean["detector"]["false_positive_rate"] <= 0.05
    assert a["replay:record=5"]["detector"]["detection_rate"] > 0.3
    assert "defended" in a["replay:record=5"] and "detector" in m
    report = (out / "report.md").read_text()
    assert "## Attacks ranked by damage" in report and "`replay:record=5`" in report
    assert "Replay / freeze detector" in report and "![" in report and m["sensors"] is None


def test_dict_agent_gets_the_per_sensor_table_naming_the_cue_sensor(dict_run, tmp_path):
    out = tmp_path / "attack"
    assert (
        main(
            [
                "attack",
                "--run",
                str(dict_run),
                "--out",
                str(out),
                "--episodes",
                "3",
                "--attack",
                "noise:std=8,sensor=lidar",
            ]
        )
        == 0
    )
    m = json.loads((out / "metrics.json").read_text())
    s = m["sensors"]
    assert s["sensors"] == ["camera", "lidar"] and set(s["rows"]) == {"camera", "lidar", "all"}
    # only the camera carries the cue: cutting it costs the return, cutting the lidar does not
    assert s["most_relied_on"] == "camera"
    assert s["rows"]["camera"]["dos"]["return_drop"] > 8 and s["rows"]["lidar"]["dos"]["return_drop"] < 3
    assert s["gradient_share"]["camera"] > 0.5
    assert "dos:sensor=camera" in m["attacks"] and "Per-sensor attacks" in (out / "report.md").read_text()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--attack", "dos:duty=2"], ["out of range"]),
        (["--attack", "dos:sensor=camera"], ["needs a dict observation"]),
        (["--attack", "transfer:surrogate=/nonexistent/run"], ["not a pixelpilot run"]),
        (["--attack", "pgd:target=7"], ["target=7"]),
        (["--defense", "firewall"], ["unknown defense"]),
        (["--defense", "detector:fallback=9"], ["fallback=9", "0..3"]),
        (["--env", "aeb"], ["--env 'aeb'", "KEY=VALUE"]),
        (["--env", "sizee=3"], ["sizee"]),
        (["--env", "aeb=false", "--compare", "/nonexistent"], ["--env with --compare"]),
    ],
)
def test_attack_errors_are_one_line_exit_2_and_write_nothing(image_run, tmp_path, capsys, argv, words):
    out = tmp_path / "attack"
    assert main(["attack", "--run", str(image_run), "--out", str(out), "--episodes", "2", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and all(w in err for w in words), err
    assert not out.exists()


def test_attack_on_a_missing_run_folder(tmp_path, capsys):
    assert main(["attack", "--run", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "no such run folder" in capsys.readouterr().err and not (tmp_path / "o").exists()
