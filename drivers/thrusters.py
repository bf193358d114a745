"""Thrusters: the one layout table shared by allocation and the simulator, the ESC thrust curve,
and the DroneCAN messages that carry commands (``esc.RawCommand``) and telemetry (``esc.Status``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import dronecan
import numpy as np

RAW_COMMAND_MAX = 8191  # esc.RawCommand: int14, -8191..8191 is full reverse..full forward
ESC_COUNT = 6  # 4 horizontal + 2 vertical; the vertical pair holds depth and is outside the 3-DOF model


@dataclass(frozen=True)
class Thruster:
    """One horizontal thruster: position in body axes (x forward, y starboard) and thrust direction."""

    name: str
    x_m: float
    y_m: float
    angle_rad: float  # thrust direction from the body x axis, positive towards starboard
    esc_index: int


def _ukwial_horizontal() -> tuple[Thruster, ...]:
    a = math.radians(45.0)
    # Vectored "X" layout: each thruster's yaw arm is (0.45 + 0.30) sin 45 = 0.53 m, so the four
    # together give 4 x 220 N x cos 45 = 622 N of surge or sway and 4 x 220 N x 0.53 m = 467 N m of yaw.
    return (
        Thruster("front_starboard", 0.45, 0.30, -a, 0),
        Thruster("front_port", 0.45, -0.30, a, 1),
        Thruster("aft_starboard", -0.45, 0.30, a, 2),
        Thruster("aft_port", -0.45, -0.30, -a, 3),
    )


@dataclass(frozen=True)
class ThrusterLayout:
    """Horizontal thrusters and their limits. Reverse thrust is weaker than forward (propeller
    and duct are shaped for forward flow; Blue Robotics' T200 curves give about 78 %)."""

    thrusters: tuple[Thruster, ...] = field(default_factory=_ukwial_horizontal)
    max_forward_n: float = 220.0
    max_reverse_n: float = 171.6

    @property
    def count(self) -> int:
        return len(self.thrusters)

    def matrix(self) -> np.ndarray:
        """B in tau = B f, tau = (X, Y, N): N = x F_y - y F_x for a force F at (x, y)."""
        cols = []
        for t in self.thrusters:
            fx, fy = math.cos(t.angle_rad), math.sin(t.angle_rad)
            cols.append((fx, fy, t.x_m * fy - t.y_m * fx))
        return np.array(cols, dtype=float).T

    def lower(self) -> np.ndarray:
        return np.full(self.count, -self.max_reverse_n)

    def upper(self) -> np.ndarray:
        return np.full(self.count, self.max_forward_n)


def thrust_to_command(thrust_n: float, layout: ThrusterLayout) -> int:
    """Invert the ESC's quadratic thrust curve (thrust ~ rpm^2 ~ throttle^2) to a RawCommand value."""
    if not math.isfinite(thrust_n):
        return 0
    limit = layout.max_forward_n if thrust_n >= 0 else layout.max_reverse_n
    throttle = math.copysign(math.sqrt(min(abs(thrust_n), limit) / limit), thrust_n)
    return round(throttle * RAW_COMMAND_MAX)


def command_to_thrust(command: int, layout: ThrusterLayout) -> float:
    """The steady thrust an ESC command produces (what the simulated thruster settles at)."""
    throttle = max(-1.0, min(1.0, command / RAW_COMMAND_MAX))
    limit = layout.max_forward_n if throttle >= 0 else layout.max_reverse_n
    return math.copysign(limit * throttle * throttle, throttle)


def raw_command(commands: list[int]) -> object:
    """A ``uavcan.equipment.esc.RawCommand`` with one value per ESC index."""
    clipped = [max(-RAW_COMMAND_MAX, min(RAW_COMMAND_MAX, int(c))) for c in commands]
    return dronecan.uavcan.equipment.esc.RawCommand(cmd=clipped)


@dataclass(frozen=True)
class EscStatusSample:
    """Telemetry of one ESC from ``uavcan.equipment.esc.Status``."""

    stamp_s: float
    esc_index: int
    rpm: int
    voltage_v: float
    current_a: float
    temperature_k: float
    error_count: int
    power_rating_pct: int


class EscStatusError(ValueError):
    """An ``esc.Status`` whose voltage, current or temperature is not a finite number (its float16
    fields can carry NaN and the infinities), or whose voltage or temperature is negative."""


def esc_status_from_dronecan(payload: object, stamp_s: float) -> EscStatusSample:
    p = payload
    volts, amps, kelvin = float(p.voltage), float(p.current), float(p.temperature)  # type: ignore[attr-defined]
    if not all(math.isfinite(v) for v in (volts, amps, kelvin)) or volts < 0 or kelvin < 0:
        raise EscStatusError(f"esc.Status {volts} V, {amps} A, {kelvin} K")
    return EscStatusSample(
        stamp_s=stamp_s,
        esc_index=int(p.esc_index),  # type: ignore[attr-defined]
        rpm=int(p.rpm),  # type: ignore[attr-defined]
        voltage_v=volts,
        current_a=amps,
        temperature_k=kelvin,
        error_count=int(p.error_count),  # type: ignore[attr-defined]
        power_rating_pct=int(p.power_rating_pct),  # type: ignore[attr-defined]
    )
