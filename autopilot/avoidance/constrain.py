"""Avoidance constrains the course and speed setpoints (it never commands thrusters): its parameters
and the threats it weighs. For every threatening contact the courses that would take the vehicle
inside the (inflated) safe circle form a forbidden set, CPA(psi_0) < D_b with TCPA > 0, whose edges
are the courses at which one advanced-bearing rate is zero (parallel closing on to the advanced
point). The planner that steers by them is ``autopilot.avoidance.manoeuvre``.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    # In the autopilot process a plan runs on a worker thread while the control loop holds the
    # track course (a plan takes 90 ms at the median and 400 ms at worst, `ukwial bench cycle`: 5-20
    # control cycles). Deterministic runners (campaign, benches, the in-process demo) plan inline.
    background_planning: bool = True
    # During a manoeuvre the plan is made again this often from where the vehicle is, and taken when
    # it is safer than going on (0: never). About a sonar sweep: what the estimates change at.
    replan_s: float = 8.0
    # A manoeuvre predicted to lose more than this is taken as one that does not end: fleeing ahead
    # of a faster contact on its own course keeps every circle and loses minutes (campaign seed 803:
    # 584 s predicted astern, 62 s ahead; it ran 250 s with the contact astern, out of the sonar's
    # sector, lost its track and turned back into it). Such a plan yields to the other side.
    endless_loss_s: float = 180.0
    # When no plan at cruise keeps the circles (a contact confirmed late, after missed detections),
    # the same plans are weighed at this speed too; 0: never. Below the 1.5 m/s top speed: there
    # the horizontal thrusters' 622 N all go to surge drag, at 1.3 m/s 472 N do (UKWIAL-MODEL.md's
    # X_u, X_uu), which leaves the yaw authority to turn at the rate limit.
    sprint_speed_mps: float = 1.3
    # A contact first reported inside this many D_b is a late one (missed sweeps, a track begun
    # by clutter): the sprint may pass it on either side, since the turn astern of it at cruise was
    # planned on an estimate a sweep or two old and already falls short (tracked P2 seeds 11 and
    # 17, confirmed at 62 m of D_b = 50 m, passed at 45 and 49 m). 0: never.
    late_within_db: float = 1.5

    def validate(self) -> None:
        if self.passing not in ("astern", "ahead", "fastest"):
            raise ValueError("passing must be astern, ahead or fastest")
        if self.method not in ("constrained", "paper", "paper_lead", "fixed30", "none"):
            raise ValueError("method must be constrained, paper, paper_lead, fixed30 or none")
        if min(self.margin_m, self.return_horizon_m, self.max_inflation, self.replan_s) < 0:
            raise ValueError("margin_m, return_horizon_m, max_inflation and replan_s must not be negative")
        if not 0 <= self.sprint_speed_mps <= 1.5:  # the controller's limit is the vehicle's top speed
            raise ValueError("sprint_speed_mps must be between 0 (off) and the 1.5 m/s top speed")
        if not 0 <= self.late_within_db <= 10:
            raise ValueError("late_within_db must be between 0 (never) and 10 safe distances")
        if not self.endless_loss_s > 0:
            raise ValueError("endless_loss_s must be positive")
        if self.safe_distance_m <= 0 or self.sigma_k < 0 or self.horizon_s <= 0:
            raise ValueError("safe distance and horizon positive, sigma_k not negative")


@dataclass(frozen=True)
class Threat:
    encounter: Encounter
    d_b_m: float  # inflated safe distance for this contact
    track_id: int = 0
