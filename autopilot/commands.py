"""MAVLink messages addressed to the vehicle turned into calls on its core, and their replies.

Commands (COMMAND_LONG, COMMAND_INT) are each answered by a COMMAND_ACK; modes, setpoints (GUIDED) and
pilot input (MANUAL_CONTROL) change the core's state. What is not for this vehicle, or cannot be
followed, is counted in ``core.rejected`` and dropped.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from autopilot.setpoint import Setpoint, SetpointError, from_mavlink
from estimation.angles import wrap

if TYPE_CHECKING:
    from autopilot.vehicle import VehicleCore

log = logging.getLogger(__name__)

# MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming past the pre-arm checks, as ArduPilot.
ARM_FORCE_MAGIC = 21196


@dataclass
class PilotInput:
    stamp_s: float
    x: float  # -1..1 forward
    y: float  # -1..1 starboard
    r: float  # -1..1 yaw right


def command_long_from_int(m: mavlink.MAVLink_command_int_message) -> mavlink.MAVLink_command_long_message:
    """COMMAND_INT carries the same commands with x, y as integers (degE7 or local)."""
    out = mavlink.MAVLink_command_long_message(
        m.target_system,
        m.target_component,
        m.command,
        0,
        m.param1,
        m.param2,
        m.param3,
        m.param4,
        float(m.x),
        float(m.y),
        m.z,
    )
    out._header = m._header  # keep the sender's ids for the acknowledgement
    return out


def for_us(core: VehicleCore, msg: mavlink.MAVLink_message) -> bool:
    """Addressed to this vehicle (or broadcast); counted as rejected otherwise."""
    target = getattr(msg, "target_system", 0)
    comp = getattr(msg, "target_component", 0)
    ok = target in (0, core.params.system_id) and comp in (0, core.params.component_id)
    if not ok:
        core.rejected["other_target"] += 1
    return ok


def handle(core: VehicleCore, msg: mavlink.MAVLink_message, now_s: float) -> list[mavlink.MAVLink_message]:
    """Act on one received message; return the replies to send."""
    kind = msg.get_type()
    if kind == "COMMAND_INT":
        msg = command_long_from_int(msg)
        kind = "COMMAND_LONG"
    if kind == "COMMAND_LONG":
        if not for_us(core, msg):
            return []
        return [command(core, msg)]
    if kind == "SET_MODE":
        if msg.target_system != core.params.system_id:
            core.rejected["other_target"] += 1
            return []
        _, reason = core.set_mode(int(msg.custom_mode))
        if reason:
            core.announce(reason, mavlink.MAV_SEVERITY_WARNING)
        return []
    if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET"):
        if not for_us(core, msg):
            return []
        althold = core.mode == Mode.ALT_HOLD and kind == "SET_ATTITUDE_TARGET"
        if core.mode != Mode.GUIDED and not althold:
            core.rejected["setpoint_not_guided"] += 1
            return []
        try:
            sp = from_mavlink(msg, now_s)
            if althold and sp.heading_rad is None:
                raise SetpointError("ALT_HOLD takes an attitude, not a yaw rate alone")
        except SetpointError as err:
            core.rejected["bad_setpoint"] += 1
            log.debug("setpoint rejected: %s", err)
            return []
        if sp.kind == "attitude" and core.external is not None and core.external.kind == "velocity":
            # An attitude target steers; the velocity part of the last velocity target still holds.
            sp = Setpoint(
                stamp_s=now_s,
                kind="attitude",
                vx_mps=core.external.vx_mps,
                vy_mps=core.external.vy_mps,
                body_frame=core.external.body_frame,
                heading_rad=sp.heading_rad,
                yaw_rate_radps=sp.yaw_rate_radps,
                source_system=sp.source_system,
            )
        core.external = sp
        if core.guided_holding:
            core.guided_holding = False
            core.announce("GUIDED: setpoints resumed")
        return []
    if kind == "MANUAL_CONTROL":
        if msg.target != core.params.system_id:
            core.rejected["other_target"] += 1
            return []
        vals = [float(msg.x), float(msg.y), float(msg.r)]
        if not all(math.isfinite(v) and abs(v) <= 1000 for v in vals):
            core.rejected["bad_manual_control"] += 1
            return []
        core.pilot = PilotInput(now_s, vals[0] / 1000.0, vals[1] / 1000.0, vals[2] / 1000.0)
        return []
    return []


def command(core: VehicleCore, msg: mavlink.MAVLink_command_long_message) -> mavlink.MAVLink_message:
    """A COMMAND_LONG carried out, answered by its COMMAND_ACK (the reason in a STATUSTEXT)."""
    cmd = int(msg.command)
    params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
    reason = ""
    if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
        p1 = params[0]
        if p1 not in (0.0, 1.0):
            result, reason = mavlink.MAV_RESULT_DENIED, "Arm: param1 must be 0 or 1"
        else:
            result, reason = core.arm(p1 == 1.0, force=params[1] == ARM_FORCE_MAGIC)
    elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
        if not math.isfinite(params[1]) or params[1] != int(params[1]) or not int(params[0]) & 1:
            result, reason = mavlink.MAV_RESULT_DENIED, "Mode: custom mode required"
        else:
            result, reason = core.set_mode(int(params[1]))
    elif cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
        speed = params[1]
        if not math.isfinite(speed) or not 0 < speed <= core.params.control.max_speed_mps:
            result, reason = mavlink.MAV_RESULT_DENIED, "Speed out of range"
        else:
            core.cruise_speed_mps = float(speed)
            result = mavlink.MAV_RESULT_ACCEPTED
    elif cmd == mavlink.MAV_CMD_MISSION_START:
        first = int(params[0]) if math.isfinite(params[0]) else -1
        if not core.track:
            result, reason = mavlink.MAV_RESULT_DENIED, "Mission start: no mission"
        elif first not in (0, 1) and not core.set_current(first - 1):
            result, reason = mavlink.MAV_RESULT_DENIED, f"Mission start: no item {first}"
        else:
            if first in (0, 1):
                core.start_index = 0
            result, reason = core.set_mode(Mode.AUTO)
            if result == mavlink.MAV_RESULT_ACCEPTED and core.own is not None:
                core.start_track(core.start_index)
    elif cmd == mavlink.MAV_CMD_CONDITION_YAW:
        angle, relative = params[0], params[3]
        if not math.isfinite(angle) or not 0 <= angle <= 360 or core.own is None:
            result, reason = mavlink.MAV_RESULT_DENIED, "Condition yaw: bad angle"
        elif core.mode != Mode.GUIDED:
            result, reason = mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Condition yaw: GUIDED only"
        else:
            direction = -1.0 if params[2] < 0 else 1.0
            base = core.own.heading_rad if relative else 0.0
            core.yaw_target_rad = wrap(
                base + direction * math.radians(angle) if relative else math.radians(angle)
            )
            if core.hold is not None:
                core.hold.heading_rad = core.yaw_target_rad
            result = mavlink.MAV_RESULT_ACCEPTED
    else:
        result, reason = mavlink.MAV_RESULT_UNSUPPORTED, f"Command {cmd} unsupported"
    if reason:
        core.announce(reason, mavlink.MAV_SEVERITY_WARNING)
    return mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())


def command_long(cmd: int, *params: float, target_system: int = 1) -> mavlink.MAVLink_command_long_message:
    """A COMMAND_LONG as a ground station sends it (missing params are 0)."""
    p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
    return mavlink.MAVLink_command_long_message(target_system, 1, cmd, 0, *p)


def arm_then_auto(target_system: int = 1) -> list[mavlink.MAVLink_command_long_message]:
    """The commands that start the mission from a ground station: arm, then AUTO."""
    return [
        command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=target_system),
        command_long(
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            Mode.AUTO,
            target_system=target_system,
        ),
    ]
