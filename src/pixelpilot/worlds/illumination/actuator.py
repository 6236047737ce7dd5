"""The illumination rig's actuator: paper 000's two DALI luminaires, stepped along the sorted settings.

An action moves ``step_size`` places along the settings sorted by combined level (as the env's step
does); the command is the setting's two lamp levels (DALI arc power 0-254). Serve starts at the
middle of the ladder and sends it first, so the rig is where serve's state says it is.
"""

from __future__ import annotations

from pixelpilot.core.actuators import LAMP_CHANNELS, LadderActuator
from pixelpilot.core.errors import PixelpilotError


def lamp_ladder(env) -> LadderActuator:
    lamps = env.data.lamps  # (vehicles, settings, 2), each vehicle's settings in the same sorted order
    if not (lamps == lamps[:1]).all():
        raise PixelpilotError("illumination: the vehicles were captured on different lamp grids; export a model "
                              "trained on one grid")
    step = int(env.step_size)
    return LadderActuator(LAMP_CHANNELS, lamps[0].tolist(), [-step, 0, step], start=len(lamps[0]) // 2)


__all__ = ["lamp_ladder"]
