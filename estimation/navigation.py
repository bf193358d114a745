"""Own-ship navigation: dead reckoning from AHRS heading and DVL velocity in a filterpy Kalman filter.

State (north, east, v_north, v_east) with a white-noise-acceleration model; the DVL's body velocity,
rotated to NED with the AHRS heading at its time of validity, is the measurement. Heading and yaw
rate come from the AHRS directly (its own filter already fuses gyro and compass).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from drivers.ahrs import AhrsSample
from drivers.dvl import DvlVelocity
from estimation.sensor_clock import SensorClock


@dataclass(frozen=True)
class NavigationParams:
    accel_noise_mps2: float = 0.3  # spectral density sqrt of the white acceleration driving the velocity
    dvl_sigma_floor_mps: float = 0.003
    max_dvl_age_s: float = 1.0  # no valid DVL for this long: navigation degraded
    max_clock_step_s: float = 1.0  # a sensor stamp further on than this from the last is a jump
    clock_resync_s: float = 1.0  # a steady run of rejected stamps this long is the sensor's new clock

    def validate(self) -> None:
        if self.accel_noise_mps2 <= 0 or self.dvl_sigma_floor_mps <= 0:
            raise ValueError("noise figures must be positive")
        if not (0.0 < self.max_clock_step_s <= 10.0 and 0.0 < self.clock_resync_s <= 10.0):
            raise ValueError("max_clock_step_s and clock_resync_s must be in (0, 10] s")


@dataclass(frozen=True)
class OwnShip:
    """The navigation solution the autopilot acts on."""

    stamp_s: float
    north_m: float
    east_m: float
    v_north_mps: float
    v_east_mps: float
    heading_rad: float
    yaw_rate_radps: float
    u_mps: float  # surge, body x
    v_mps: float  # sway, body y
    position_sigma_m: float
    healthy: bool

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.v_north_mps, self.v_east_mps)

    @property
    def course_rad(self) -> float:
        return math.atan2(self.v_east_mps, self.v_north_mps)


def rotation(heading_rad: float) -> np.ndarray:
    """Body (x forward, y starboard) to NED (north, east)."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([[c, -s], [s, c]])


@dataclass
class Navigator:
    params: NavigationParams = field(default_factory=NavigationParams)
    kf: KalmanFilter = field(init=False)
    stamp_s: float | None = None
    ahrs: AhrsSample | None = None
    last_dvl_s: float = -math.inf
    rejected: dict[str, int] = field(default_factory=dict)
    ahrs_clock: SensorClock = field(init=False)
    dvl_clock: SensorClock = field(init=False)

    def __post_init__(self) -> None:
        self.ahrs_clock = SensorClock(self.params.max_clock_step_s, self.params.clock_resync_s)
        self.dvl_clock = SensorClock(self.params.max_clock_step_s, self.params.clock_resync_s)
        self.reset(0.0, 0.0)

    def reset(self, north_m: float, east_m: float) -> None:
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.x = np.array([north_m, east_m, 0.0, 0.0])
        kf.P = np.diag([0.01, 0.01, 0.01, 0.01])
        kf.H = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        self.kf = kf

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def _predict_to(self, t_s: float) -> None:
        if self.stamp_s is None:
            self.stamp_s = t_s
            return
        dt = t_s - self.stamp_s
        if dt <= 0.0:
            return
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        q = self.params.accel_noise_mps2**2
        # Continuous white-noise acceleration, discretised exactly (not filterpy's rank-1 discrete model).
        q1 = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]) * q
        Q = np.zeros((4, 4))
        Q[np.ix_([0, 2], [0, 2])] = q1
        Q[np.ix_([1, 3], [1, 3])] = q1
        self.kf.predict(F=F, Q=Q)
        self.stamp_s = t_s

    def on_ahrs(self, sample: AhrsSample) -> bool:
        """Take a sample (True), or reject it (False, counted) when its clock went back or jumped."""
        verdict = self.ahrs_clock.judge(sample.stamp_s)
        if verdict in ("backwards", "ahead"):
            self._reject(f"ahrs_{verdict}")
            return False
        if verdict == "resynced":
            self._reject("ahrs_resynced")  # taken, and counted beside the rejections it ends
        self.ahrs = sample
        self._predict_to(self.ahrs_clock.time_s(sample.stamp_s))
        return True

    def on_dvl(self, report: DvlVelocity) -> bool:
        # Judged against the DVL's own stamps (invalid reports keep its clock too), not the AHRS's:
        # a backlog of AHRS frames leaves the filter behind reports that are on time.
        verdict = self.dvl_clock.judge(report.stamp_s)
        if verdict in ("backwards", "ahead"):
            self._reject(f"dvl_{verdict}")  # taken, a stamp far ahead would keep the DVL "fresh"
            return False
        if not report.valid:
            self._reject("dvl_invalid")
            return False
        if self.ahrs is None:
            self._reject("dvl_before_ahrs")
            return False
        # The DVL's stamps are on the navigation's time line (the AHRS's as it started).
        if self.stamp_s is not None and report.stamp_s < self.stamp_s - 0.5:
            self._reject("dvl_stale")
            return False
        # Reports a few ms later than the last AHRS sample are applied at the filter's time: the
        # velocity changes by far less than its noise within one AHRS period.
        sigma = max(report.fom_mps / 2.0, self.params.dvl_sigma_floor_mps)
        Rb = rotation(self.ahrs.heading_rad)
        z = Rb @ np.array([report.vx_mps, report.vy_mps])
        R = Rb @ (np.eye(2) * sigma * sigma) @ Rb.T
        self.kf.update(z, R=R)
        # filterpy's update is not in Joseph form; keep P symmetric.
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        self.last_dvl_s = report.stamp_s
        return True

    def solution(self) -> OwnShip | None:
        if self.ahrs is None or self.stamp_s is None:
            return None
        x = self.kf.x
        psi = self.ahrs.heading_rad
        u, v = rotation(psi).T @ x[2:4]
        healthy = self.stamp_s - self.last_dvl_s <= self.params.max_dvl_age_s
        return OwnShip(
            stamp_s=self.stamp_s,
            north_m=float(x[0]),
            east_m=float(x[1]),
            v_north_mps=float(x[2]),
            v_east_mps=float(x[3]),
            heading_rad=psi,
            yaw_rate_radps=self.ahrs.yaw_rate_radps,
            u_mps=float(u),
            v_mps=float(v),
            position_sigma_m=float(math.sqrt(max(self.kf.P[0, 0] + self.kf.P[1, 1], 0.0))),
            healthy=healthy,
        )
