"""Waypoint guidance along a preset rectilinear track: line-of-sight with cross-track correction.

For the active leg from p_{k-1} to p_k with direction alpha, along-track s and cross-track e
(positive to starboard of the track), the desired course is chi_d = alpha - atan(e / Delta)
(Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, ch. 12, lookahead-based LOS).
The leg switches inside the acceptance radius or once the vehicle passes the turn point's normal.
Speed is reduced before sharp turns so the turn circle stays near the turn point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from estimation.angles import wrap


@dataclass(frozen=True)
class GuidanceParams:
    cruise_speed_mps: float = 1.0
    lookahead_m: float = 6.0
    acceptance_radius_m: float = 2.0
    slowdown_distance_m: float = 10.0
    min_turn_speed_fraction: float = 0.4
    sharp_turn_deg: float = 30.0

    def validate(self) -> None:
        if self.cruise_speed_mps <= 0 or self.lookahead_m <= 0 or self.acceptance_radius_m <= 0:
            raise ValueError("speeds and distances must be positive")
        if not 0 < self.min_turn_speed_fraction <= 1:
            raise ValueError("min_turn_speed_fraction must be in (0, 1]")


@dataclass(frozen=True)
class LegGeometry:
    along_m: float
    cross_m: float
    length_m: float
    course_rad: float


def leg_geometry(
    start: tuple[float, float], end: tuple[float, float], north_m: float, east_m: float
) -> LegGeometry:
    dn, de = end[0] - start[0], end[1] - start[1]
    length = math.hypot(dn, de)
    alpha = math.atan2(de, dn)
    pn, pe = north_m - start[0], east_m - start[1]
    along = pn * math.cos(alpha) + pe * math.sin(alpha)
    cross = -pn * math.sin(alpha) + pe * math.cos(alpha)
    return LegGeometry(along, cross, length, alpha)


@dataclass(frozen=True)
class GuidanceOutput:
    course_rad: float
    speed_mps: float
    leg_index: int  # index of the turn point being steered to
    cross_track_m: float
    reached: tuple[int, ...]  # turn points reached this cycle
    complete: bool


@dataclass
class TrackGuidance:
    """Follows ``points`` starting from ``origin`` (where the vehicle was when AUTO began)."""

    points: list[tuple[float, float]]
    origin: tuple[float, float]
    params: GuidanceParams = field(default_factory=GuidanceParams)
    index: int = 0
    complete: bool = False

    def _leg_start(self) -> tuple[float, float]:
        return self.origin if self.index == 0 else self.points[self.index - 1]

    def step(self, north_m: float, east_m: float, cruise_speed_mps: float | None = None) -> GuidanceOutput:
        p = self.params
        cruise = p.cruise_speed_mps if cruise_speed_mps is None else cruise_speed_mps
        reached: list[int] = []
        while not self.complete:
            target = self.points[self.index]
            g = leg_geometry(self._leg_start(), target, north_m, east_m)
            dist = math.hypot(target[0] - north_m, target[1] - east_m)
            if dist < p.acceptance_radius_m or g.along_m >= g.length_m:
                reached.append(self.index)
                self.index += 1
                if self.index >= len(self.points):
                    self.complete = True
                continue
            break
        if self.complete:
            return GuidanceOutput(0.0, 0.0, len(self.points) - 1, 0.0, tuple(reached), True)
        target = self.points[self.index]
        g = leg_geometry(self._leg_start(), target, north_m, east_m)
        course = wrap(g.course_rad - math.atan2(g.cross_m, p.lookahead_m))
        speed = cruise
        dist = math.hypot(target[0] - north_m, target[1] - east_m)
        turn = self._turn_angle(self.index)
        if turn > math.radians(p.sharp_turn_deg) and dist < p.slowdown_distance_m:
            # Scale with the turn: at 90 deg and more, down to the minimum fraction at the turn point.
            depth = min(1.0, turn / math.radians(90.0)) * (1.0 - dist / p.slowdown_distance_m)
            speed = cruise * max(p.min_turn_speed_fraction, 1.0 - (1.0 - p.min_turn_speed_fraction) * depth)
        return GuidanceOutput(course, speed, self.index, g.cross_m, tuple(reached), False)

    def _turn_angle(self, index: int) -> float:
        if index + 1 >= len(self.points):
            return math.pi  # the last point: stop there
        a = self.points[index - 1] if index > 0 else self.origin
        b, c = self.points[index], self.points[index + 1]
        c1 = math.atan2(b[1] - a[1], b[0] - a[0])
        c2 = math.atan2(c[1] - b[1], c[0] - b[0])
        return abs(wrap(c2 - c1))
