"""Flight modes with ArduSub's numbers (``Mode::Number`` in ArduSub/mode.h), never renumbered.

Ground stations that see ``MAV_AUTOPILOT_ARDUPILOTMEGA`` with ``MAV_TYPE_SUBMARINE`` map these
custom-mode numbers to ArduSub's names.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Mode(IntEnum):
    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    POSHOLD = 16
    MANUAL = 19


@dataclass(frozen=True)
class ModeInfo:
    holds_heading: bool
    needs_position: bool
    needs_track: bool
    summary: str


MODES: dict[Mode, ModeInfo] = {
    Mode.MANUAL: ModeInfo(False, False, False, "pilot wrench from MANUAL_CONTROL, no stabilisation"),
    Mode.STABILIZE: ModeInfo(True, False, False, "heading hold; pilot surge and sway"),
    Mode.ALT_HOLD: ModeInfo(True, False, False, "as STABILIZE; heading from SET_ATTITUDE_TARGET (5 s)"),
    Mode.POSHOLD: ModeInfo(True, True, False, "hold position and heading"),
    Mode.AUTO: ModeInfo(True, True, True, "follow the preset track (line-of-sight guidance)"),
    Mode.GUIDED: ModeInfo(True, True, False, "follow external setpoints; hold when they time out"),
}
