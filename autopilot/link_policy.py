"""Who may command the vehicle: the configured ground station(s) and trusted components only.

As ArduPilot's ``MAV_GCS_SYSID`` (and its ``_HI`` for a range): a message that changes the vehicle
(a command, a setpoint, a parameter or mission write, a mode) from any other sender is refused with a
COMMAND_ACK (commands) or ignored (the rest), and counted. Reads and telemetry are anyone's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

WRITES = frozenset(
    {
        "COMMAND_LONG",
        "COMMAND_INT",
        "SET_MODE",
        "SET_POSITION_TARGET_LOCAL_NED",
        "SET_POSITION_TARGET_GLOBAL_INT",
        "SET_ATTITUDE_TARGET",
        "MANUAL_CONTROL",
        "RC_CHANNELS_OVERRIDE",
        "PARAM_SET",
        "MISSION_COUNT",
        "MISSION_ITEM",
        "MISSION_ITEM_INT",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
        "MISSION_WRITE_PARTIAL_LIST",
        "REQUEST_DATA_STREAM",
        "SETUP_SIGNING",
    }
)


def parse_component(text: str) -> tuple[int, int]:
    """``"SYS:COMP"`` -> (system id, component id), each 1-255."""
    sys_text, sep, comp_text = text.partition(":")
    try:
        sys_id, comp_id = int(sys_text), int(comp_text)
    except ValueError:
        sep = ""
    if not sep or not (1 <= sys_id <= 255 and 1 <= comp_id <= 255):
        raise ValueError(f"trusted component {text!r}: expected SYS:COMP, each 1-255")
    return sys_id, comp_id


@dataclass(frozen=True)
class Commanders:
    """Ground stations by system id (``gcs_lo``..``gcs_hi``), and trusted (system, component) pairs."""

    gcs_lo: int = 255
    gcs_hi: int = 255
    trusted: frozenset[tuple[int, int]] = frozenset()

    def is_ground_station(self, system_id: int) -> bool:
        return self.gcs_lo <= system_id <= self.gcs_hi

    def may_change(self, kind: str, system_id: int, component_id: int) -> bool:
        if kind not in WRITES:
            return True
        return self.is_ground_station(system_id) or (system_id, component_id) in self.trusted

    def refuse(self, msg: Any) -> list[Any] | None:
        """None when ``msg`` may be acted on; else what to answer its sender (a COMMAND_ACK DENIED
        for a command, nothing for the rest)."""
        kind = msg.get_type()
        if self.may_change(kind, msg.get_srcSystem(), msg.get_srcComponent()):
            return None
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return [mavlink.MAVLink_command_ack_message(int(msg.command), mavlink.MAV_RESULT_DENIED)]
        return []
