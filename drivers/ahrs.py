"""AHRS over DroneCAN: ``uavcan.equipment.ahrs.Solution`` (orientation quaternion, angular velocity)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import dronecan


@dataclass(frozen=True)
class AhrsSample:
    """Heading clockwise from north (NED), yaw rate about body z (down), both as the AHRS reports them."""

    stamp_s: float  # the AHRS's own timestamp (the vehicle clock)
    heading_rad: float
    yaw_rate_radps: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the body-to-NED rotation, ZYX convention."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def euler_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def ahrs_solution(sample: AhrsSample) -> object:
    msg = dronecan.uavcan.equipment.ahrs.Solution()
    msg.timestamp.usec = max(0, round(sample.stamp_s * 1e6))
    msg.orientation_xyzw = list(quaternion_from_euler(sample.roll_rad, sample.pitch_rad, sample.heading_rad))
    msg.angular_velocity = [0.0, 0.0, sample.yaw_rate_radps]
    msg.linear_acceleration = [0.0, 0.0, 0.0]
    return msg


class AhrsDecodeError(ValueError):
    """An AHRS solution that does not describe a physical orientation."""


def ahrs_from_dronecan(payload: object) -> AhrsSample:
    """Decode an ``ahrs.Solution``; NaN, zero-length quaternions and absurd rates raise AhrsDecodeError."""
    q = [float(v) for v in payload.orientation_xyzw]  # type: ignore[attr-defined]
    w = [float(v) for v in payload.angular_velocity]  # type: ignore[attr-defined]
    stamp_s = int(payload.timestamp.usec) * 1e-6  # type: ignore[attr-defined]
    if not all(math.isfinite(v) for v in (*q, *w)):
        raise AhrsDecodeError("non-finite orientation or rate")
    norm = math.sqrt(sum(v * v for v in q))
    # float16 storage keeps |q| within about 1e-3 of one; anything far off is not a rotation.
    if not 0.9 < norm < 1.1:
        raise AhrsDecodeError(f"quaternion norm {norm:.3f}")
    if abs(w[2]) > 10.0:
        raise AhrsDecodeError(f"yaw rate {w[2]:.1f} rad/s out of range")
    roll, pitch, yaw = euler_from_quaternion(*(v / norm for v in q))
    return AhrsSample(stamp_s=stamp_s, heading_rad=yaw, yaw_rate_radps=w[2], roll_rad=roll, pitch_rad=pitch)
