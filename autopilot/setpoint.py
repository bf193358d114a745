"""The setpoints control follows, and the MAVLink messages that carry them at the edge.

``SET_POSITION_TARGET_LOCAL_NED`` (forward velocity plus yaw or yaw rate, the form ArduSub honours in
GUIDED) and ``SET_ATTITUDE_TARGET`` (heading quaternion) from a ground station or companion computer
become a :class:`Setpoint` through :func:`from_mavlink`; the onboard guidance makes the same
:class:`Setpoint` directly (:func:`body_velocity`), checked the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.ahrs import euler_from_quaternion, quaternion_from_euler

# POSITION_TARGET_TYPEMASK bits
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_ACCEL = 64 | 128 | 256
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
IGNORE_POSITION = IGNORE_X | IGNORE_Y | IGNORE_Z

# ATTITUDE_TARGET_TYPEMASK bits
ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE = 1, 2, 4
ATT_IGNORE_THROTTLE, ATT_IGNORE_ATTITUDE = 64, 128

BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED, mavlink.MAV_FRAME_BODY_FRD)
NED_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED)


class SetpointError(ValueError):
    """A setpoint message that cannot be followed (unsupported frame or mask, non-finite field)."""


@dataclass(frozen=True)
class Setpoint:
    """What control follows. Velocities in the body frame when ``body_frame``, else north/east."""

    stamp_s: float
    kind: str  # "velocity" or "attitude"
    vx_mps: float | None = None
    vy_mps: float | None = None
    body_frame: bool = True
    heading_rad: float | None = None
    yaw_rate_radps: float | None = None
    source_system: int = 0


def velocity_setpoint(
    *,
    surge_mps: float,
    heading_rad: float | None = None,
    yaw_rate_radps: float | None = None,
    sway_mps: float = 0.0,
    time_boot_ms: int = 0,
    target_system: int = 1,
    target_component: int = 1,
) -> mavlink.MAVLink_set_position_target_local_ned_message:
    """Forward (and sideways) velocity in the body frame plus yaw or yaw rate."""
    mask = IGNORE_POSITION | IGNORE_VZ | IGNORE_ACCEL
    mask |= IGNORE_YAW if heading_rad is None else 0
    mask |= IGNORE_YAW_RATE if yaw_rate_radps is None else 0
    return mavlink.MAVLink_set_position_target_local_ned_message(
        time_boot_ms,
        target_system,
        target_component,
        mavlink.MAV_FRAME_BODY_NED,
        mask,
        0.0,
        0.0,
        0.0,
        surge_mps,
        sway_mps,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0 if heading_rad is None else heading_rad,
        0.0 if yaw_rate_radps is None else yaw_rate_radps,
    )


def attitude_setpoint(
    heading_rad: float, *, time_boot_ms: int = 0, target_system: int = 1, target_component: int = 1
) -> mavlink.MAVLink_set_attitude_target_message:
    x, y, z, w = quaternion_from_euler(0.0, 0.0, heading_rad)
    mask = ATT_IGNORE_ROLL_RATE | ATT_IGNORE_PITCH_RATE | ATT_IGNORE_YAW_RATE | ATT_IGNORE_THROTTLE
    return mavlink.MAVLink_set_attitude_target_message(
        time_boot_ms, target_system, target_component, mask, [w, x, y, z], 0.0, 0.0, 0.0, 0.5
    )


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _check_velocity(vx: float, vy: float, heading: float | None, rate: float | None) -> None:
    if not _finite(vx, vy, *(v for v in (heading, rate) if v is not None)):
        raise SetpointError("non-finite field")
    if math.hypot(vx, vy) > 5.0 or (rate is not None and abs(rate) > 2.0):
        raise SetpointError("velocity or yaw rate out of range")


def body_velocity(
    stamp_s: float, *, surge_mps: float, heading_rad: float | None = None, yaw_rate_radps: float | None = None
) -> Setpoint:
    """The onboard guidance's setpoint, handed to control directly: what :func:`from_mavlink` makes of
    the :func:`velocity_setpoint` message with the same fields, checked the same way."""
    vx, vy = float(surge_mps), 0.0
    heading = None if heading_rad is None else float(heading_rad)
    rate = None if yaw_rate_radps is None else float(yaw_rate_radps)
    _check_velocity(vx, vy, heading, rate)
    return Setpoint(
        stamp_s=stamp_s, kind="velocity", vx_mps=vx, vy_mps=vy, heading_rad=heading, yaw_rate_radps=rate
    )


def outgoing_velocity(
    setpoint: Setpoint, *, time_boot_ms: int, target_system: int, target_component: int
) -> mavlink.MAVLink_set_position_target_local_ned_message:
    """The message for a setpoint we send a flight controller, checked as a received one is first;
    raises :class:`SetpointError` for a non-finite or out-of-range value rather than send it."""
    vx = setpoint.vx_mps or 0.0
    _check_velocity(vx, 0.0, setpoint.heading_rad, setpoint.yaw_rate_radps)
    return velocity_setpoint(
        surge_mps=vx,
        heading_rad=setpoint.heading_rad,
        yaw_rate_radps=setpoint.yaw_rate_radps,
        time_boot_ms=int(time_boot_ms) & 0xFFFFFFFF,
        target_system=target_system,
        target_component=target_component,
    )


def from_mavlink(msg: mavlink.MAVLink_message, stamp_s: float) -> Setpoint:
    """Turn a setpoint message into a :class:`Setpoint`; raises :class:`SetpointError` if unusable."""
    src = msg.get_srcSystem() if hasattr(msg, "get_srcSystem") else 0
    kind = msg.get_type()
    if kind == "SET_POSITION_TARGET_LOCAL_NED":
        mask = int(msg.type_mask)
        if not mask & IGNORE_X or not mask & IGNORE_Y:
            raise SetpointError("position targets are not supported; send velocity plus yaw or yaw rate")
        if mask & IGNORE_VX and mask & IGNORE_VY:
            vx = vy = 0.0
        else:
            vx = 0.0 if mask & IGNORE_VX else float(msg.vx)
            vy = 0.0 if mask & IGNORE_VY else float(msg.vy)
        frame = int(msg.coordinate_frame)
        if frame not in BODY_FRAMES + NED_FRAMES:
            raise SetpointError(f"frame {frame} not supported (LOCAL_NED or BODY frames)")
        heading = None if mask & IGNORE_YAW else float(msg.yaw)
        rate = None if mask & IGNORE_YAW_RATE else float(msg.yaw_rate)
        _check_velocity(vx, vy, heading, rate)
        return Setpoint(
            stamp_s=stamp_s,
            kind="velocity",
            vx_mps=vx,
            vy_mps=vy,
            body_frame=frame in BODY_FRAMES,
            heading_rad=heading,
            yaw_rate_radps=rate,
            source_system=src,
        )
    if kind == "SET_ATTITUDE_TARGET":
        mask = int(msg.type_mask)
        q = [float(v) for v in msg.q]
        rate = None if mask & ATT_IGNORE_YAW_RATE else float(msg.body_yaw_rate)
        if not _finite(*q, *(v for v in (rate,) if v is not None)):
            raise SetpointError("non-finite field")
        heading = None
        if not mask & ATT_IGNORE_ATTITUDE:
            norm = math.sqrt(sum(v * v for v in q))
            if not 0.5 < norm < 1.5:
                raise SetpointError(f"quaternion norm {norm:.2f}")
            w, x, y, z = (v / norm for v in q)
            heading = euler_from_quaternion(x, y, z, w)[2]
        if heading is None and rate is None:
            raise SetpointError("neither attitude nor yaw rate given")
        if rate is not None and abs(rate) > 2.0:
            raise SetpointError("yaw rate out of range")
        return Setpoint(
            stamp_s=stamp_s, kind="attitude", heading_rad=heading, yaw_rate_radps=rate, source_system=src
        )
    raise SetpointError(f"{kind} is not a setpoint")
