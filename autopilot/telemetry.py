"""Vehicle state -> MAVLink messages for ground stations (ArduSub-compatible identity)."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from estimation.navigation import OwnShip


def heartbeat(mode: Mode, armed: bool) -> mavlink.MAVLink_heartbeat_message:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode in (Mode.AUTO, Mode.GUIDED):
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    status = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(mode), status, 3
    )


def attitude(own: OwnShip, time_boot_ms: int) -> mavlink.MAVLink_attitude_message:
    return mavlink.MAVLink_attitude_message(
        time_boot_ms, 0.0, 0.0, own.heading_rad, 0.0, 0.0, own.yaw_rate_radps
    )


def local_position(own: OwnShip, time_boot_ms: int) -> mavlink.MAVLink_local_position_ned_message:
    return mavlink.MAVLink_local_position_ned_message(
        time_boot_ms, own.north_m, own.east_m, 0.0, own.v_north_mps, own.v_east_mps, 0.0
    )


def statustext(severity: int, text: str) -> mavlink.MAVLink_statustext_message:
    return mavlink.MAVLink_statustext_message(severity, text.encode()[:50])


def heading_deg(own: OwnShip) -> float:
    return math.degrees(own.heading_rad) % 360.0
