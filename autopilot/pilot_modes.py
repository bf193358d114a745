"""The pilot's modes, flown as ArduSub flies them without a position: STABILIZE and ALT_HOLD.

Both take surge and sway from MANUAL_CONTROL and hold the heading, which the pilot's yaw turns.
ALT_HOLD also steers to the heading of a companion's SET_ATTITUDE_TARGET for as long as one has come
within ``althold_attitude_timeout_s`` (ArduSub's 5 s in ``mode_althold.cpp``), pilot yaw ignored
meanwhile; when the targets stop it holds the heading it has. The vehicle has no depth axis, so
ALT_HOLD differs from STABILIZE only by that attitude target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.commands import PilotInput
from autopilot.control import ControlParams, Demand
from autopilot.setpoint import Setpoint

YAW_DEADBAND = 0.05  # pilot yaw below this holds the heading


@dataclass(frozen=True)
class PilotDemand:
    demand: Demand
    hold_heading_rad: float  # the heading to hold from now on
    target_expired: bool = False  # the attitude target timed out this cycle


def pilot_demand(
    pilot: PilotInput,
    hold_heading_rad: float,
    heading_rad: float,
    control: ControlParams,
    *,
    target: Setpoint | None = None,
    target_timeout_s: float = 5.0,
    now_s: float = 0.0,
) -> PilotDemand:
    """What the pilot (and, in ALT_HOLD, the attitude ``target``) asks of control this cycle."""
    surge, sway = pilot.x * control.max_speed_mps, pilot.y * control.max_speed_mps
    if target is not None and target.heading_rad is not None:
        if now_s - target.stamp_s <= target_timeout_s:
            return PilotDemand(Demand(surge, sway, target.heading_rad), target.heading_rad)
        return PilotDemand(Demand(surge, sway, heading_rad), heading_rad, target_expired=True)
    if abs(pilot.r) > YAW_DEADBAND:
        rate = pilot.r * math.radians(control.yaw_rate_limit_dps)
        return PilotDemand(Demand(surge, sway, None, rate), heading_rad)
    return PilotDemand(Demand(surge, sway, hold_heading_rad), hold_heading_rad)
