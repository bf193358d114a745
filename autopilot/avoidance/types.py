"""What avoidance takes in and gives out, shared by every method (``autopilot.avoidance.method``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from autopilot.avoidance.geometry import Encounter


class Phase(StrEnum):
    TRACK = "track"
    TURN = "turn"  # turning at the yaw-rate limit
    CLOSING = "closing"  # parallel closing on to the advanced point (u = 0)
    RETURN = "return"  # contact passed: back to the track


@dataclass(frozen=True)
class OwnMotion:
    north_m: float
    east_m: float
    heading_rad: float
    speed_mps: float
    yaw_rate_radps: float


@dataclass(frozen=True)
class Threat:
    """One contact as a method weighs it: ``d_b_m`` is the circle steered by, the configured D_b
    inflated by the estimate's uncertainty (``autopilot.avoidance.threats``)."""

    encounter: Encounter
    d_b_m: float
    track_id: int = 0


@dataclass(frozen=True)
class Situation:
    """One control cycle's input: guidance's setpoint (course and cruise speed to the goal, the end
    of the leg) and the contacts that may threaten it."""

    time_s: float
    own: OwnMotion
    desired_rad: float
    cruise_mps: float
    goal: tuple[float, float]
    cross_track_m: float
    threats: tuple[Threat, ...]


@dataclass(frozen=True)
class Prediction:
    """What the chosen manoeuvre is expected to cost and give, computed before it starts."""

    time_loss_s: float
    cpa_m: dict[int, float]
    heading_change_deg: float
    speed_mps: float
    side: str  # starboard | port | none
    # A manoeuvre that turns to this course and holds it until the way back is clear
    # (``constrained.candidates.holds``); None: the circles' edge is followed.
    hold_course_rad: float | None = None


@dataclass(frozen=True)
class Command:
    speed_mps: float
    heading_rad: float | None
    yaw_rate_radps: float | None
    phase: Phase
    threats: tuple[int, ...] = ()
    prediction: Prediction | None = None
    no_admissible_course: bool = False


@dataclass(frozen=True)
class Limits:
    """The vehicle's turning limits as the controller enforces them."""

    yaw_rate_radps: float = math.radians(10.0)
    yaw_accel_radps2: float = math.radians(15.0)


def track_command(s: Situation) -> Command:
    """Guidance's own setpoint, unconstrained."""
    return Command(s.cruise_mps, s.desired_rad, None, Phase.TRACK)
