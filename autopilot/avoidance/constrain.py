"""Avoidance as a constraint on the course setpoint (avoidance never commands thrusters).

For every threatening contact the courses that would take the vehicle inside the (inflated) safe
circle, at its current speed, form a forbidden set: CPA(psi_0) < D_b with TCPA > 0. Its edges are the
courses at which one advanced-bearing rate is zero (parallel closing on to the advanced point). The
constrained course is the admissible course nearest to the one guidance wants, on the configured side
(``astern`` as in the paper, ``ahead``, or ``fastest``, the nearest on either side). Commanding that
course as a heading setpoint lets the controller settle on it, which is the lead compensation the
bang-bang switch needs under real yaw dynamics: the switch happens on the course the vehicle will
settle at, not when the advanced-bearing rate reaches zero. When the contact has passed, the desired
course becomes admissible again and guidance takes the vehicle back to its track, never through a
forbidden course.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.avoidance.geometry import Encounter


@dataclass(frozen=True)
class AvoidanceParams:
    enabled: bool = True
    safe_distance_m: float = 25.0  # D_b
    passing: str = "astern"  # astern | ahead | fastest
    sigma_k: float = 2.0  # inflate D_b by k standard deviations of the tracker's CPA estimate
    horizon_s: float = 600.0  # contacts whose CPA is further away in time are not threats yet
    course_step_deg: float = 0.25
    method: str = "constrained"  # constrained | paper | paper_lead | fixed30 | none (manoeuvre.py)
    margin_m: float = 0.3  # aimed above D_b, for the turn still under way when the boundary is reached
    # The inflation sigma_k * sigma(CPA) is capped at this fraction of D_b: a track coasting outside
    # the sonar's sector has a CPA sigma that grows without bound, and would forbid every course.
    max_inflation: float = 1.0
    speed_control: bool = True  # also consider slowing down or stopping, chosen by predicted time loss
    # The return runs straight to the end of the leg (time-optimal for being on the track there);
    # a positive value rejoins the track at most this far ahead instead, for long legs.
    return_horizon_m: float = 0.0

    def validate(self) -> None:
        if self.passing not in ("astern", "ahead", "fastest"):
            raise ValueError("passing must be astern, ahead or fastest")
        if self.method not in ("constrained", "paper", "paper_lead", "fixed30", "none"):
            raise ValueError("method must be constrained, paper, paper_lead, fixed30 or none")
        if self.margin_m < 0 or self.return_horizon_m < 0 or self.max_inflation < 0:
            raise ValueError("margin_m, return_horizon_m and max_inflation must not be negative")
        if self.safe_distance_m <= 0 or self.sigma_k < 0 or self.horizon_s <= 0:
            raise ValueError("safe distance and horizon positive, sigma_k not negative")


@dataclass(frozen=True)
class Threat:
    encounter: Encounter
    d_b_m: float  # inflated safe distance for this contact
    track_id: int = 0


@dataclass(frozen=True)
class Constraint:
    course_rad: float
    active: bool
    threats: tuple[int, ...] = ()
    predicted_cpa_m: dict[int, float] = field(default_factory=dict)
    no_admissible_course: bool = False


def _cpa_grid(t: Threat, speed: float, courses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CPA, TCPA and 'passes astern' for every candidate own course (vectorised eq. 2)."""
    e = t.encounter
    p = np.array([e.distance_m * math.cos(e.bearing_rad), e.distance_m * math.sin(e.bearing_rad)])
    vj = np.array([e.speed_mps * math.cos(e.course_rad), e.speed_mps * math.sin(e.course_rad)])
    w = vj[None, :] - speed * np.stack([np.cos(courses), np.sin(courses)], 1)  # contact relative to us
    w2 = np.maximum(np.sum(w * w, 1), 1e-12)
    tcpa = -(w @ p) / w2
    rel = p[None, :] + w * np.maximum(tcpa, 0.0)[:, None]  # contact minus own at CPA
    cpa = np.hypot(rel[:, 0], rel[:, 1])
    # We pass astern when, at CPA, we are behind the contact: (own - contact) . v_j < 0.
    astern = (-rel @ vj) < 0.0
    return cpa, tcpa, astern


def constrain(
    desired_rad: float,
    speed_mps: float,
    threats: list[Threat],
    params: AvoidanceParams,
    holding_rad: float | None = None,
) -> Constraint:
    """The course to steer. While a manoeuvre is under way (``holding_rad``, the course it steers), the
    nearest admissible course to that one is kept, so the vehicle does not swap sides or chase the
    contact as guidance's wish moves; the manoeuvre ends when guidance's course is admissible."""
    if not params.enabled:
        return Constraint(desired_rad, False)
    step = math.radians(params.course_step_deg)
    courses = desired_rad + np.arange(-math.pi, math.pi, step)
    ok = np.ones(len(courses), dtype=bool)
    side_ok = np.ones(len(courses), dtype=bool)
    active: list[int] = []
    for t in threats:
        cpa, tcpa, astern = _cpa_grid(t, speed_mps, courses)
        bad = (cpa < t.d_b_m) & (tcpa > 0) & (tcpa < params.horizon_s)
        if not bad.any():
            continue
        if bad[len(courses) // 2]:  # the desired course itself is forbidden by this contact
            active.append(t.track_id)
        ok &= ~bad
        if params.passing != "fastest" and t.encounter.speed_mps > 0.05:
            side_ok &= astern if params.passing == "astern" else ~astern
    centre = len(courses) // 2
    if ok[centre]:
        return Constraint(desired_rad, False)
    anchor = centre
    if holding_rad is not None:
        anchor = round((math.remainder(holding_rad - desired_rad, 2 * math.pi) + math.pi) / step) % len(
            courses
        )
    order = np.argsort(np.abs(np.arange(len(courses)) - anchor), kind="stable")
    for mask in (ok & side_ok, ok):
        cand = [i for i in order if mask[i]]
        if cand:
            c = float(courses[cand[0]])
            cpas = {t.track_id: float(_cpa_grid(t, speed_mps, np.array([c]))[0][0]) for t in threats}
            return Constraint(math.atan2(math.sin(c), math.cos(c)), True, tuple(active), cpas)
    return Constraint(desired_rad, True, tuple(active), {}, no_admissible_course=True)
