"""Encountered objects in the simulator: straight runs with optional course/speed changes at given times."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Manoeuvre:
    """From ``t_s`` on, the contact steers ``course_deg`` and/or runs at ``speed_mps`` (instantly)."""

    t_s: float
    course_deg: float | None = None
    speed_mps: float | None = None


@dataclass(frozen=True)
class ContactSpec:
    id: int
    north_m: float
    east_m: float
    course_deg: float = 0.0
    speed_mps: float = 0.0
    radius_m: float = 1.0
    target_strength_db: float = -10.0  # a small submersible; a diver is about -20 dB
    manoeuvres: list[Manoeuvre] = field(default_factory=list)

    def validate(self) -> None:
        if self.radius_m <= 0 or self.speed_mps < 0:
            raise ValueError(f"contact {self.id}: radius must be positive and speed not negative")
        times = [m.t_s for m in self.manoeuvres]
        if times != sorted(times):
            raise ValueError(f"contact {self.id}: manoeuvres must be in time order")


@dataclass(frozen=True)
class ContactState:
    id: int
    north_m: float
    east_m: float
    course_rad: float
    speed_mps: float
    radius_m: float
    target_strength_db: float


def contact_state(spec: ContactSpec, t_s: float) -> ContactState:
    """Closed-form position at ``t_s``: integrate each constant-velocity piece."""
    n, e = spec.north_m, spec.east_m
    course, speed = math.radians(spec.course_deg), spec.speed_mps
    t0 = 0.0
    for m in spec.manoeuvres:
        if m.t_s >= t_s:
            break
        dt = m.t_s - t0
        n += speed * math.cos(course) * dt
        e += speed * math.sin(course) * dt
        t0 = m.t_s
        if m.course_deg is not None:
            course = math.radians(m.course_deg)
        if m.speed_mps is not None:
            speed = m.speed_mps
    dt = t_s - t0
    n += speed * math.cos(course) * dt
    e += speed * math.sin(course) * dt
    return ContactState(spec.id, n, e, course, speed, spec.radius_m, spec.target_strength_db)
