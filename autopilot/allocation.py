"""Thrust allocation for the four vectored horizontal thrusters, yaw first.

The minimum-norm solution f = B^+ tau is split into its yaw part and its surge/sway part. The yaw
part is kept (scaled only if yaw alone saturates); the surge/sway part is scaled by the largest
factor that keeps every thruster within its (asymmetric) limits. So a turn commanded at full speed
trades surge for yaw instead of losing the turn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drivers.thrusters import ThrusterLayout


@dataclass(frozen=True)
class Allocation:
    thrust_n: np.ndarray
    achieved: np.ndarray  # the wrench (X, Y, N) the thrust produces
    yaw_scale: float
    translation_scale: float

    @property
    def saturated(self) -> bool:
        return self.yaw_scale < 1.0 or self.translation_scale < 1.0


def _max_scale(base: np.ndarray, direction: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Largest s in [0, 1] with lower <= base + s * direction <= upper (base within bounds)."""
    s = 1.0
    for a, d, lo, hi in zip(base, direction, lower, upper, strict=True):
        if d > 1e-12:
            s = min(s, (hi - a) / d)
        elif d < -1e-12:
            s = min(s, (lo - a) / d)
    return max(0.0, s)


@dataclass(frozen=True)
class Allocator:
    layout: ThrusterLayout

    def __post_init__(self) -> None:
        B = self.layout.matrix()
        object.__setattr__(self, "_B", B)
        object.__setattr__(self, "_B_pinv", np.linalg.pinv(B))

    @property
    def matrix(self) -> np.ndarray:
        return self._B  # type: ignore[attr-defined]

    def allocate(self, wrench: np.ndarray) -> Allocation:
        wrench = np.asarray(wrench, dtype=float)
        if not np.all(np.isfinite(wrench)):
            zero = np.zeros(self.layout.count)
            return Allocation(zero, np.zeros(3), 0.0, 0.0)
        pinv = self._B_pinv  # type: ignore[attr-defined]
        lo, hi = self.layout.lower(), self.layout.upper()
        zero = np.zeros(self.layout.count)
        f_yaw = pinv @ np.array([0.0, 0.0, wrench[2]])
        s_yaw = _max_scale(zero, f_yaw, lo, hi)
        f_yaw = s_yaw * f_yaw
        f_xy = pinv @ np.array([wrench[0], wrench[1], 0.0])
        s_xy = _max_scale(f_yaw, f_xy, lo, hi)
        thrust = np.clip(f_yaw + s_xy * f_xy, lo, hi)
        return Allocation(thrust, self._B @ thrust, s_yaw, s_xy)  # type: ignore[attr-defined]
