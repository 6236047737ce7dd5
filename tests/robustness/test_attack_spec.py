import pytest

from pixelpilot.robustness.spec import DEFAULT_GRID, parse_attack, parse_attacks, sensor_grid
from pixelpilot.core.errors import PixelpilotError

BRIEF = [
    "dos",
    "dos:schedule=duty,duty=0.5,fill=zeros",
    "dos:sensor=camera,schedule=random,frequency=0.05,duration=10",
    "replay:record=50,sensor=lidar",
    "noise:std=8",
    "occlude:size=8",
    "freeze:size=16",
    "pixel:count=1",
    "fgsm:eps=4/255",
    "pgd:eps=4/255,steps=10,target=0",
    "transfer:surrogate=runs/x,eps=4/255",
    "action_drop:p=0.2",
    "action_delay:steps=2",
]


def test_every_documented_spec_parses_with_its_values():
    specs = {s: parse_attack(s) for s in BRIEF + DEFAULT_GRID}
    assert (
        specs["dos"]["schedule"] == "always"
        and specs["dos"]["fill"] == "zeros"
        and specs["dos"].sensor is None
    )
    d = specs["dos:schedule=duty,duty=0.5,fill=zeros"]
    assert (d["schedule"], d["duty"], d["period"]) == ("duty", 0.5, 10)
    r = specs["dos:sensor=camera,schedule=random,frequency=0.05,duration=10"]
    assert (r.sensor, r["schedule"], r["frequency"], r["duration"]) == ("camera", "random", 0.05, 10)
    assert specs["replay:record=50,sensor=lidar"]["record"] == 50
    assert specs["fgsm:eps=4/255"]["eps"] == pytest.approx(4 / 255)
    p = specs["pgd:eps=4/255,steps=10,target=0"]
    assert (p["steps"], p["target"], p.adversarial, p.channel) == (10, 0, True, "observation")
    assert specs["transfer:surrogate=runs/x,eps=4/255"]["surrogate"] == "runs/x"
    assert specs["action_delay:steps=2"].channel == "action"
    assert str(specs["noise:std=8"]) == "noise:std=8"


def test_schedule_is_implied_by_its_parameters():
    assert parse_attack("dos:duty=0.3")["schedule"] == "duty"
    assert parse_attack("noise:frequency=0.1")["schedule"] == "random"
    assert parse_attack("noise:std=3")["schedule"] == "always"


@pytest.mark.parametrize(
    "spec, words",
    [
        ("dso", ["unknown attack", "dos"]),
        ("dos:sched=duty", ["no parameter 'sched'", "schedule"]),
        ("dos:duty", ["not key=value"]),
        ("dos:duty=1.5", ["out of range", "(0, 1]"]),
        ("dos:schedule=sometimes", ["not one of", "always"]),
        ("fgsm:eps=4/0", ["not a number"]),
        ("fgsm:eps=4", ["out of range", "[0, 1]"]),
        ("pgd:steps=2.5", ["not a whole number"]),
        ("dos:duty=0.33", ["whole number of steps"]),
        ("transfer:eps=4/255", ["needs surrogate"]),
        ("replay:record=50,start=10", ["inside the recording window"]),
        ("dos:value=3", ["fill=nodata"]),
        ("noise:std=1,std=2", ["given twice"]),
    ],
)
def test_bad_specs_raise_one_line_naming_problem_and_fix(spec, words):
    with pytest.raises(PixelpilotError) as exc:
        parse_attack(spec)
    msg = str(exc.value)
    assert "\n" not in msg and spec.split(":")[0] in msg and ";" in msg
    for w in words:
        assert w in msg


def test_attack_lists_default_to_the_grid_and_refuse_duplicates():
    assert [s.text for s in parse_attacks(None)] == DEFAULT_GRID
    with pytest.raises(PixelpilotError, match="given twice"):
        parse_attacks(["dos", "dos"])
    assert sensor_grid(["camera", "lidar"]) == [
        "dos",
        "replay:record=50",
        "dos:sensor=camera",
        "replay:record=50,sensor=camera",
        "dos:sensor=lidar",
        "replay:record=50,sensor=lidar",
    ]
