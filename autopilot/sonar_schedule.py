"""What the scanning sonar sweeps next: a sector where the steering wants it, or the whole circle.

A Ping360-class head turns one step per ping and each ping waits the acoustic round trip 2R/c, so a
+-60 deg sector at 120 m takes about 8 s and the whole circle about 24 s. A sector kept on the bow
never sees a contact on a collision course from abeam or astern: its bearing stays constant, out of
the sector. A schedule names the trade between the two: how often the whole circle is looked at, and
so how long any bearing can go unseen, against how often a threat's sector is revisited.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

FULL_CIRCLE_RAD = math.pi  # a sweep's half-width that covers every bearing


@dataclass(frozen=True)
class SweepPlan:
    """One sweep: its centre off the bow (starboard positive) and half-width (pi: the whole circle)."""

    centre_rad: float
    half_rad: float

    @property
    def full_circle(self) -> bool:
        return self.half_rad >= FULL_CIRCLE_RAD


@dataclass(frozen=True)
class SonarTiming:
    """How long the head takes per step: the acoustic round trip 2R/c plus the step and the transfer."""

    range_m: float = 120.0
    step_rad: float = 2 * math.pi * 3 / 400  # 3 gradians
    speed_of_sound_mps: float = 1500.0
    overhead_s: float = 0.02  # the head's step and the data's transfer, per ping

    @property
    def ping_s(self) -> float:
        return 2 * self.range_m / self.speed_of_sound_mps + self.overhead_s

    def pings(self, half_rad: float) -> int:
        if half_rad >= FULL_CIRCLE_RAD:
            return math.ceil(2 * math.pi / self.step_rad - 1e-9)
        return round(2 * half_rad / self.step_rad) + 1

    def sweep_s(self, half_rad: float) -> float:
        return self.pings(half_rad) * self.ping_s


@dataclass(frozen=True)
class RevisitBounds:
    """The longest any bearing goes unlooked-at (inf: some bearings never), and a threat kept in the
    sector. Both assume each sweep looks once at every bearing it spans."""

    any_bearing_s: float
    threat_s: float
    sector_s: float
    circle_s: float | None


class SweepSchedule(Protocol):
    @property
    def keeps_bow(self) -> bool:
        """Whether every sector must keep the bow in view (no full circle revisits it)."""

    def next_sweep(self, index: int, sector_centre_rad: float, half_sector_rad: float) -> SweepPlan:
        """Sweep number ``index`` (from 0), given where the steering wants the sector."""

    def looks_back(self, index: int) -> bool:
        """Whether sector number ``index`` may leave the bow to look at a confirmed contact beyond
        the reach of a sector that keeps it (``autopilot.sonar_steering.look_back_centre``)."""

    def revisit_bounds(self, timing: SonarTiming, half_sector_rad: float) -> RevisitBounds: ...


@dataclass(frozen=True)
class SectorOnly:
    """Every sweep a sector where the steering wants it: the threat's sector at its fastest, and
    bearings the steering does not reach (on the quarter, astern) never looked at, but for every
    ``look_back_every``-th sweep (0: never), which may turn to a confirmed contact there."""

    look_back_every: int = 2
    keeps_bow = True

    def __post_init__(self) -> None:
        if not 0 <= self.look_back_every <= 20:
            raise ValueError("sonar look_back_every must be 0 (never) to 20 sweeps")

    def looks_back(self, index: int) -> bool:
        n = self.look_back_every
        return n > 0 and index % n == n - 1

    def next_sweep(self, index: int, sector_centre_rad: float, half_sector_rad: float) -> SweepPlan:
        return SweepPlan(sector_centre_rad, half_sector_rad)

    def revisit_bounds(self, timing: SonarTiming, half_sector_rad: float) -> RevisitBounds:
        sector = timing.sweep_s(half_sector_rad)
        return RevisitBounds(math.inf, 2 * sector, sector, None)


@dataclass(frozen=True)
class Survey:
    """The whole circle after every ``sectors`` sectors. Prevents a contact on a constant bearing
    outside the steered sector (abeam, on the quarter, astern) from closing unseen; the sectors in
    between keep the threats, and the bow, at the sector's revisit rate."""

    sectors: int = 2
    # False: the circles revisit the bow, so the sectors may turn as far round as the threats are.
    keeps_bow: bool = True

    def __post_init__(self) -> None:
        if self.sectors < 0:
            raise ValueError("survey sectors between circles must not be negative")

    def looks_back(self, index: int) -> bool:
        return False  # the circles look all round

    def next_sweep(self, index: int, sector_centre_rad: float, half_sector_rad: float) -> SweepPlan:
        if index % (self.sectors + 1) == self.sectors:
            return SweepPlan(0.0, FULL_CIRCLE_RAD)
        return SweepPlan(sector_centre_rad, half_sector_rad)

    def revisit_bounds(self, timing: SonarTiming, half_sector_rad: float) -> RevisitBounds:
        sector, circle = timing.sweep_s(half_sector_rad), timing.sweep_s(FULL_CIRCLE_RAD)
        # Looked at first in one circle and last in the next; in a sector first, then last in a circle.
        threat = circle + sector if self.sectors else circle * 2
        return RevisitBounds(self.sectors * sector + 2 * circle, max(threat, 2 * sector), sector, circle)


def schedule(
    name: str, survey_sectors: int = 2, keep_bow: bool = True, look_back_every: int = 2
) -> SweepSchedule:
    """The schedule named in [sonar] schedule."""
    if name == "sector":
        return SectorOnly(look_back_every)
    if name == "survey":
        return Survey(survey_sectors, keep_bow)
    raise ValueError(f"sonar schedule must be one of {', '.join(SCHEDULES)}, not {name!r}")


SCHEDULES = ("sector", "survey")
