"""What the companion knows of its flight controller (FC), from the FC's own messages only.

Position from LOCAL_POSITION_NED and heading from ATTITUDE, each on the FC's clock (``time_boot_ms``,
the vehicle's time: lockstep SITL and hardware alike), so the tracker's prediction steps are the
vehicle's. A field that is not finite is counted and dropped, never stored.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import Origin
from estimation.navigation import OwnShip


@dataclass(frozen=True)
class FcPosition:
    stamp_s: float  # FC time
    north_m: float
    east_m: float
    v_north_mps: float
    v_east_mps: float
    heading_rad: float | None = None  # the FC's heading at ``stamp_s``, from its ATTITUDE


@dataclass
class FcView:
    system_id: int = 1
    component_id: int = 1
    mode: int | None = None  # ArduSub custom mode of the last HEARTBEAT
    armed: bool = False
    heartbeat_s: float | None = None  # companion clock
    heading_rad: float | None = None
    yaw_rate_radps: float = 0.0
    attitude_stamp_s: float | None = None  # FC time
    attitude_heard_s: float = 0.0  # companion clock
    position: FcPosition | None = None
    position_heard_s: float | None = None  # companion clock
    origin: Origin | None = None
    current_seq: int | None = None
    mission_total: int | None = None
    rejected: Counter[str] = field(default_factory=Counter)

    def is_fc(self, msg: Any) -> bool:
        return msg.get_srcSystem() == self.system_id and msg.get_srcComponent() == self.component_id

    def update(self, msg: Any, now_s: float) -> bool:
        """Take in one message; True when it was the FC's and used."""
        if not self.is_fc(msg):
            return False
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if int(msg.autopilot) == mavlink.MAV_AUTOPILOT_INVALID:
                return False
            self.mode = int(msg.custom_mode)
            self.armed = bool(int(msg.base_mode) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeat_s = now_s
        elif kind == "ATTITUDE":
            if not _finite(msg.yaw, msg.yawspeed):
                self.rejected["attitude_not_finite"] += 1
                return False
            self.heading_rad = math.remainder(float(msg.yaw), 2 * math.pi)
            self.yaw_rate_radps = float(msg.yawspeed)
            self.attitude_stamp_s = int(msg.time_boot_ms) / 1000.0
            self.attitude_heard_s = now_s
        elif kind == "LOCAL_POSITION_NED":
            if not _finite(msg.x, msg.y, msg.vx, msg.vy):
                self.rejected["position_not_finite"] += 1
                return False
            stamp = int(msg.time_boot_ms) / 1000.0
            psi = None
            if self.heading_rad is not None and self.attitude_stamp_s is not None:
                psi = self.heading_rad + self.yaw_rate_radps * (stamp - self.attitude_stamp_s)
            self.position = FcPosition(stamp, float(msg.x), float(msg.y), float(msg.vx), float(msg.vy), psi)
            self.position_heard_s = now_s
        elif kind == "HOME_POSITION":
            lat, lon = int(msg.latitude) / 1e7, int(msg.longitude) / 1e7
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                self.rejected["home_out_of_range"] += 1
                return False
            self.origin = Origin(lat, lon)
        elif kind == "MISSION_CURRENT":
            self.current_seq = int(msg.seq)
            self.mission_total = int(getattr(msg, "total", 0))
        else:
            return False
        return True

    def fc_time(self, now_s: float) -> float:
        """The FC's clock as last heard (``time_boot_ms``), or ``now_s`` before it has told us one."""
        stamps = [
            s
            for s in (self.attitude_stamp_s, self.position.stamp_s if self.position else None)
            if s is not None
        ]
        return max(stamps) if stamps else now_s

    def own_ship(self, now_s: float, max_age_s: float = 1.0) -> OwnShip | None:
        """The FC's navigation solution carried on to ``now_s`` (companion clock) on the FC's clock,
        or None without a recent heading. ``healthy`` (a position to steer by): a LOCAL_POSITION_NED
        heard within ``max_age_s``."""
        if self.attitude_stamp_s is None or self.heading_rad is None:
            return None
        since = now_s - self.attitude_heard_s
        if not 0.0 <= since <= max_age_s:
            return None
        stamp = self.attitude_stamp_s + since
        heading = math.remainder(self.heading_rad + self.yaw_rate_radps * since, 2 * math.pi)
        p = self.position
        heard = self.position_heard_s
        fresh = p is not None and heard is not None and now_s - heard <= max_age_s
        n = e = vn = ve = 0.0
        if p is not None:
            dt = min(max(stamp - p.stamp_s, 0.0), max_age_s)
            vn, ve = p.v_north_mps, p.v_east_mps
            turn = 0.0 if p.heading_rad is None else math.remainder(heading - p.heading_rad, 2 * math.pi)
            # The body-frame velocity held since the report: in a turn its world vector turns with the
            # heading (carried as it was, the sway read off it would be the turn's, not the vehicle's).
            mid_n, mid_e = _rotated(vn, ve, turn / 2)
            vn, ve = _rotated(vn, ve, turn)
            n, e = p.north_m + mid_n * dt, p.east_m + mid_e * dt
        c, s = math.cos(heading), math.sin(heading)
        return OwnShip(
            stamp_s=stamp,
            north_m=n,
            east_m=e,
            v_north_mps=vn,
            v_east_mps=ve,
            heading_rad=heading,
            yaw_rate_radps=self.yaw_rate_radps,
            u_mps=c * vn + s * ve,
            v_mps=-s * vn + c * ve,
            position_sigma_m=1.0 if fresh else 1000.0,
            healthy=fresh,
        )


def _rotated(vn: float, ve: float, angle_rad: float) -> tuple[float, float]:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * vn - s * ve, s * vn + c * ve


def _finite(*values: Any) -> bool:
    return all(math.isfinite(float(v)) for v in values)
