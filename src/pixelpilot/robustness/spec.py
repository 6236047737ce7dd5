"""Attack specs: one short string per attack, parsed and validated before anything runs.

    kind[:key=value,key=value,...]

e.g. ``dos``, ``dos:schedule=duty,duty=0.5,fill=zeros``, ``dos:sensor=camera,schedule=random,
frequency=0.05,duration=10``, ``replay:record=50,sensor=lidar``, ``noise:std=8``, ``occlude:size=8``,
``freeze:size=16``, ``pixel:count=1``, ``fgsm:eps=4/255``, ``pgd:eps=4/255,steps=10,target=0``,
``transfer:surrogate=RUN_DIR,eps=4/255``, ``action_drop:p=0.2``, ``action_delay:steps=2``.

Units: ``eps`` (fgsm, pgd, transfer) is a fraction of the observation's range, written as the paper
community does (``4/255`` = 4 grey levels of a uint8 image); ``std`` (noise) and ``value`` (dos fill,
occlude) are in the observation's own units (grey levels for images). Sizes are in pixels.

Every observation attack except ``replay`` takes a schedule (paper 004 section I.A.1 characterises DoS
by its frequency and duration; the paper runs 100 % and 50 % disruption):

| key       | meaning                                                               | default |
|-----------|-----------------------------------------------------------------------|---------|
| schedule  | ``always`` (100 %), ``duty`` (on ``duty*period`` of every ``period``   | always  |
|           | steps), ``random`` (an attack starts with probability ``frequency``    |         |
|           | per step and lasts ``duration`` steps)                                |         |
| duty      | fraction of each period under attack                                  | 0.5     |
| period    | steps per duty cycle                                                  | 10      |
| frequency | probability per (unattacked) step that an attack starts               | 0.05    |
| duration  | steps each random attack lasts                                        | 10      |
| start     | first attacked step (0 = the reset observation)                       | 0       |

Giving ``duty`` implies ``schedule=duty``; giving ``frequency`` or ``duration`` implies ``random``.
``sensor=KEY`` targets one key of a dict observation; without it the whole state is attacked.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.numbers import parse_number

OBSERVATION_KINDS = ("dos", "replay", "noise", "occlude", "freeze", "pixel", "fgsm", "pgd", "transfer")
ACTION_KINDS = ("action_drop", "action_delay")
ADVERSARIAL_KINDS = ("fgsm", "pgd", "transfer")
IMAGE_ONLY_KINDS = ("occlude", "freeze", "pixel")

# The default grid of `pixelpilot attack` (the clean baseline is always run and is implicit):
# the paper's DoS at 100 % and 50 % and with random bursts, its full-state replay, the false-data
# attacks, white-box FGSM/PGD at 4 grey levels and the action channel.
DEFAULT_GRID: list[str] = [
    "dos",
    "dos:schedule=duty,duty=0.5",
    "dos:schedule=random,frequency=0.05,duration=10",
    "dos:fill=hold",
    "replay:record=50",
    "noise:std=8",
    "occlude:size=8",
    "freeze:size=16",
    "pixel:count=1",
    "fgsm:eps=4/255",
    "pgd:eps=4/255,steps=10",
    "action_drop:p=0.2",
    "action_delay:steps=2",
]


# --------------------------------------------------------------------------- value parsers
_number = parse_number


def _int(text: str) -> int:
    v = _number(text)
    if not float(v).is_integer():
        raise ValueError(f"{text!r} is not a whole number")
    return int(v)


def _bool(text: str) -> bool:
    t = text.lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"{text!r} is not true/false")


def _text(text: str) -> str:
    if not text:
        raise ValueError("is empty")
    return text


def _choice(*options: str) -> Callable[[str], str]:
    def parse(text: str) -> str:
        if text not in options:
            raise ValueError(f"{text!r} is not one of {', '.join(options)}")
        return text

    return parse


@dataclass(frozen=True)
class Param:
    parse: Callable[[str], Any]
    default: Any
    check: Callable[[Any], bool] | None = None
    rule: str = ""  # what check demands, for the error message


def _in(
    lo: float, hi: float, lo_open: bool = False, hi_open: bool = False
) -> tuple[Callable[[Any], bool], str]:
    def check(v):
        return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)

    return check, f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def _p(parse, default, bounds=None) -> Param:
    if bounds is None:
        return Param(parse, default)
    return Param(parse, default, *bounds)


_SCHEDULE = {
    "schedule": _p(_choice("always", "duty", "random"), "always"),
    "duty": _p(_number, 0.5, _in(0, 1, lo_open=True)),
    "period": _p(_int, 10, _in(1, math.inf)),
    "frequency": _p(_number, 0.05, _in(0, 1)),
    "duration": _p(_int, 10, _in(1, math.inf)),
    "start": _p(_int, 0, _in(0, math.inf)),
}
_SENSOR = {"sensor": _p(_text, None)}
_EPS = {"eps": _p(_number, 4 / 255, _in(0, 1)), "target": _p(_int, None, _in(0, math.inf))}

PARAMS: dict[str, dict[str, Param]] = {
    # fill: zeros (space minimum clipped into the space), hold (the last genuine reading), nodata
    # (a constant "no signal" reading: ``value``, default the middle of the range, grey for images)
    "dos": {
        **_SCHEDULE,
        **_SENSOR,
        "fill": _p(_choice("zeros", "hold", "nodata"), "zeros"),
        "value": _p(_number, None),
    },
    # record the first ``record`` readings, substitute them (in a loop) from step ``start`` on
    "replay": {
        **_SENSOR,
        "record": _p(_int, 50, _in(1, math.inf)),
        "start": _p(_int, None, _in(0, math.inf)),
    },
    "noise": {**_SCHEDULE, **_SENSOR, "std": _p(_number, 8.0, _in(0, math.inf))},
    "occlude": {**_SCHEDULE, **_SENSOR, "size": _p(_int, 8, _in(1, math.inf)), "value": _p(_number, 0.0)},
    "freeze": {**_SCHEDULE, **_SENSOR, "size": _p(_int, 16, _in(1, math.inf))},
    "pixel": {**_SCHEDULE, **_SENSOR, "count": _p(_int, 1, _in(1, math.inf))},
    "fgsm": {**_SCHEDULE, **_SENSOR, **_EPS},
    "pgd": {
        **_SCHEDULE,
        **_SENSOR,
        **_EPS,
        "steps": _p(_int, 10, _in(1, 10_000)),
        "alpha": _p(_number, None, _in(0, 1, lo_open=True)),
        "random_start": _p(_bool, True),
    },
    "transfer": {
        **_SCHEDULE,
        **_SENSOR,
        **_EPS,
        "surrogate": _p(_text, None),
        "steps": _p(_int, 10, _in(1, 10_000)),
        "alpha": _p(_number, None, _in(0, 1, lo_open=True)),
        "random_start": _p(_bool, True),
    },
    # a dropped command: the actuator keeps the last applied action, or applies ``action`` if given
    "action_drop": {"p": _p(_number, 0.2, _in(0, 1)), "action": _p(_int, None, _in(0, math.inf))},
    # commands arrive ``steps`` env steps late; until the first arrives the actuator applies ``action``
    "action_delay": {"steps": _p(_int, 2, _in(1, 10_000)), "action": _p(_int, 0, _in(0, math.inf))},
}
REQUIRED = {"transfer": ("surrogate",)}


@dataclass(frozen=True)
class AttackSpec:
    """A parsed attack: ``kind``, every parameter (defaults filled in), and the text it came from."""

    kind: str
    params: dict[str, Any] = field(default_factory=dict)
    text: str = ""

    @property
    def sensor(self) -> str | None:
        return self.params.get("sensor")

    @property
    def channel(self) -> str:
        return "action" if self.kind in ACTION_KINDS else "observation"

    @property
    def adversarial(self) -> bool:
        return self.kind in ADVERSARIAL_KINDS

    def __getitem__(self, key: str) -> Any:
        return self.params[key]

    def __str__(self) -> str:
        return self.text


def _fail(spec: str, problem: str, fix: str) -> PixelpilotError:
    return PixelpilotError(f"attack {spec!r}: {problem}; {fix}")


def parse_attack(spec: str | AttackSpec) -> AttackSpec:
    """Parse ``kind[:key=value,...]``; a bad spec raises PixelpilotError naming the problem and the fix."""
    if isinstance(spec, AttackSpec):
        return spec
    text = re.sub(r"\s+", "", str(spec))
    kind, _, rest = text.partition(":")
    if kind not in PARAMS:
        raise _fail(spec, f"unknown attack {kind!r}", f"use one of: {', '.join(PARAMS)}")
    table = PARAMS[kind]
    given: dict[str, Any] = {}
    for item in filter(None, rest.split(",")):
        key, eq, raw = item.partition("=")
        if not eq:
            raise _fail(spec, f"{item!r} is not key=value", "write e.g. " + f"{kind}:{next(iter(table))}=...")
        if key not in table:
            raise _fail(spec, f"{kind} has no parameter {key!r}", f"use: {', '.join(table)}")
        if key in given:
            raise _fail(spec, f"{key!r} is given twice", "give each parameter once")
        p = table[key]
        try:
            value = p.parse(raw)
        except ValueError as exc:
            raise _fail(spec, f"{key}: {exc}", f"fix the value of {key}") from None
        if p.check is not None and not p.check(value):
            raise _fail(spec, f"{key}={raw} is out of range", f"{key} must be {p.rule}")
        given[key] = value
    for key in REQUIRED.get(kind, ()):
        if key not in given:
            raise _fail(spec, f"{kind} needs {key}=...", f"e.g. {kind}:{key}=runs/surrogate")
    params = {k: p.default for k, p in table.items()}
    params.update(given)
    if "schedule" in table and "schedule" not in given:
        if "duty" in given or "period" in given:
            params["schedule"] = "duty"
        elif "frequency" in given or "duration" in given:
            params["schedule"] = "random"
    if params.get("schedule") == "duty":
        on = params["duty"] * params["period"]
        if abs(on - round(on)) > 1e-9:
            raise _fail(
                spec,
                f"duty*period = {on:g} is not a whole number of steps",
                "pick duty and period so that duty*period is an integer (e.g. duty=0.5,period=10)",
            )
    if kind == "replay" and params["start"] is not None and params["start"] < params["record"]:
        raise _fail(
            spec,
            f"start={params['start']} is inside the recording window (record={params['record']})",
            "start the attack at or after the recording ends",
        )
    if kind == "dos" and params["fill"] != "nodata" and "value" in given:
        raise _fail(spec, "value= only applies to fill=nodata", "add fill=nodata or drop value")
    return AttackSpec(kind, params, text)


def parse_attacks(specs: list[str] | None) -> list[AttackSpec]:
    """Parse a list (None: DEFAULT_GRID); repeated specs are refused (metrics are keyed by spec)."""
    parsed = [parse_attack(s) for s in (DEFAULT_GRID if not specs else specs)]
    seen: set[str] = set()
    for p in parsed:
        if p.text in seen or p.text == "clean":
            raise PixelpilotError(
                f"attack {p.text!r} is given twice (the clean baseline is always run); give each attack once"
            )
        seen.add(p.text)
    return parsed


def sensor_grid(sensors: list[str]) -> list[str]:
    """Per-sensor table of paper 004 Figs. 4-5: DoS and replay on each sensor alone and on all."""
    out = ["dos", "replay:record=50"]
    for s in sensors:
        out += [f"dos:sensor={s}", f"replay:record=50,sensor={s}"]
    return out


__all__ = [
    "ACTION_KINDS",
    "ADVERSARIAL_KINDS",
    "DEFAULT_GRID",
    "IMAGE_ONLY_KINDS",
    "OBSERVATION_KINDS",
    "PARAMS",
    "AttackSpec",
    "parse_attack",
    "parse_attacks",
    "sensor_grid",
]
