"""Actuators a world declares: how one of its discrete actions becomes a command on the real rig.

A world puts ``metadata["pixelpilot.actuator"] = factory`` on its env, ``factory(env) -> Actuator``.
``pixelpilot export`` writes the actuator's :meth:`spec` (plain JSON, no code) into the ONNX model;
``pixelpilot serve`` rebuilds it with :func:`actuator_from_spec`, keeps its state (e.g. the current
lamp setting) and hands each decision's command to the rig's sender. Two kinds cover the seeds' rigs:

- :class:`LadderActuator`: the rig has one setting out of a sorted list and an action moves along
  it by a fixed number of places (illumination: the 400 lamp settings sorted by combined level; a
  command is the two lamps' DALI levels). Stateful: serve remembers where on the ladder the rig is.
- :class:`TableActuator`: each action is one fixed command (driving: throttle, brake and steer, as
  paper 004 Table I; the drone: a body-frame offset or a yaw rate per 0.3 s decision).

A spec names its ``kind`` and its ``channels`` (the command's fields, with units in their names), so
a sender can check that it can carry the command (DALI needs ``lamp1``/``lamp2``, MAVLink the body
frame's ``forward_m`` ... ``yaw_rate_deg_s``) before anything is sent.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any, Callable

from pixelpilot.core.errors import PixelpilotError

ACTUATOR_KEY = "pixelpilot.actuator"
# The drone's command channels: MAVLink's body frame (x forward, y right, z down; yaw positive
# clockwise seen from above), one decision's offset in metres, or a yaw rate held for ``period_s``.
BODY_CHANNELS = ("forward_m", "right_m", "down_m", "yaw_rate_deg_s")
LAMP_CHANNELS = ("lamp1", "lamp2")


@dataclass
class LadderActuator:
    """One setting of a sorted list; action ``a`` moves ``moves[a]`` places, clipped to the ends."""

    channels: tuple[str, ...]
    settings: list[tuple[int, ...]]  # one value per channel for each place, in ladder order
    moves: list[int]                 # places moved by each action
    start: int                       # where serve assumes the rig starts (it sends it first)
    index: int = field(init=False)

    def __post_init__(self):
        self.channels, self.settings = tuple(self.channels), [tuple(int(v) for v in s) for s in self.settings]
        if not self.settings or any(len(s) != len(self.channels) for s in self.settings):
            raise PixelpilotError(f"actuator: every ladder setting needs {len(self.channels)} values "
                                  f"({', '.join(self.channels)}); export the model again")
        if not 0 <= self.start < len(self.settings):
            raise PixelpilotError(f"actuator: start {self.start} is off the ladder of {len(self.settings)} settings; "
                                  "export the model again")
        self.index = int(self.start)

    @property
    def n_actions(self) -> int:
        return len(self.moves)

    def reset(self) -> dict[str, int]:
        self.index = int(self.start)
        return self.state()

    def state(self) -> dict[str, int]:
        return dict(zip(self.channels, self.settings[self.index]))

    def command(self, action: int) -> dict[str, int]:
        """The rig's command after ``action`` (the state moves)."""
        self.index = min(max(self.index + int(self.moves[action]), 0), len(self.settings) - 1)
        return self.state()

    def spec(self) -> dict[str, Any]:
        return {"kind": "ladder", "channels": list(self.channels), "settings": [list(s) for s in self.settings],
                "moves": list(self.moves), "start": self.start}


@dataclass
class TableActuator:
    """Action ``a`` is the command ``commands[a]`` (no state); ``period_s``: how long one decision lasts."""

    channels: tuple[str, ...]
    commands: list[tuple[float, ...]]
    period_s: float
    rest: int  # the action that holds the rig still (the drone's stay, the car's brake)

    def __post_init__(self):
        self.channels, self.commands = tuple(self.channels), [tuple(float(v) for v in c) for c in self.commands]
        if not self.commands or any(len(c) != len(self.channels) for c in self.commands):
            raise PixelpilotError(f"actuator: every command needs {len(self.channels)} values "
                                  f"({', '.join(self.channels)}); export the model again")
        if not 0 <= self.rest < len(self.commands) or self.period_s <= 0:
            raise PixelpilotError("actuator: rest must be one of the actions and period_s > 0; export the model again")

    @property
    def n_actions(self) -> int:
        return len(self.commands)

    def reset(self) -> dict[str, float]:
        return self.command(self.rest)

    def command(self, action: int) -> dict[str, float]:
        return dict(zip(self.channels, self.commands[action]))

    def spec(self) -> dict[str, Any]:
        return {"kind": "table", "channels": list(self.channels), "commands": [list(c) for c in self.commands],
                "period_s": self.period_s, "rest": self.rest}


Actuator = LadderActuator | TableActuator
_KINDS: dict[str, Callable[..., Actuator]] = {"ladder": LadderActuator, "table": TableActuator}


def actuator_from_spec(spec: dict) -> Actuator:
    """Rebuild an actuator from :meth:`spec` JSON (an exported model's ``pixelpilot.actuator``)."""
    if not isinstance(spec, dict) or spec.get("kind") not in _KINDS:
        raise PixelpilotError(f"actuator: kind {spec.get('kind') if isinstance(spec, dict) else spec!r} is not one of "
                              f"{', '.join(_KINDS)}; export the model again with this pixelpilot")
    args = {k: v for k, v in spec.items() if k != "kind"}
    try:
        return _KINDS[spec["kind"]](**args)
    except (TypeError, ValueError) as exc:
        raise PixelpilotError(f"actuator: the model's {spec['kind']} spec is damaged ({exc}); export it again") from None


def action_names(env: Any) -> list[str]:
    """The env's own names where it has them (an ``action_names`` attribute, or its module's
    ``ACTION_NAMES``), else the action indices."""
    n = int(env.action_space.n)
    base = env.unwrapped
    names = getattr(base, "action_names", None) or getattr(sys.modules.get(type(base).__module__), "ACTION_NAMES", None)
    return [str(x) for x in names] if names is not None and len(names) == n else [str(i) for i in range(n)]


def declared_actuator(env: Any) -> Actuator | None:
    """The actuator an env declares (``metadata["pixelpilot.actuator"]``, on it or its unwrapped env)."""
    for e in (env, getattr(env, "unwrapped", None)):
        factory = (getattr(e, "metadata", None) or {}).get(ACTUATOR_KEY)
        if factory is not None:
            return factory(getattr(env, "unwrapped", env))
    return None


__all__ = ["ACTUATOR_KEY", "Actuator", "BODY_CHANNELS", "LAMP_CHANNELS", "LadderActuator", "TableActuator",
           "action_names", "actuator_from_spec", "declared_actuator"]
