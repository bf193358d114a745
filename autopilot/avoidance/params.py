"""Avoidance's parameters (``[avoidance]`` in the autopilot's TOML, ``AVD_*`` over MAVLink).

Avoidance constrains the course and speed setpoints; it never commands thrusters. For every
threatening contact the courses that would take the vehicle inside its (inflated) safe circle form a
forbidden set, CPA(psi_0) < D_b with TCPA > 0, whose edges are the courses at which one
advanced-bearing rate is zero (``autopilot.avoidance.forbidden``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AvoidanceParams:
    enabled: bool = True
    safe_distance_m: float = 25.0  # D_b
    passing: str = "astern"  # astern | ahead | fastest
    sigma_k: float = 2.0  # inflate D_b by k standard deviations of the tracker's CPA estimate
    horizon_s: float = 600.0  # contacts whose CPA is further away in time are not threats yet
    course_step_deg: float = 0.25
    method: str = "constrained"  # a name in autopilot.avoidance.registry.METHODS
    margin_m: float = 0.3  # aimed above D_b, for the turn still under way when the boundary is reached
    # A track coasting outside the sonar's sector has a CPA sigma that grows without bound: capped at
    # this fraction of D_b, its inflation cannot forbid every course.
    max_inflation: float = 1.0
    speed_control: bool = True  # also consider slowing down or stopping, chosen by predicted time loss
    # The return runs straight to the end of the leg (time-optimal for being on the track there);
    # a positive value rejoins the track at most this far ahead instead, for long legs.
    return_horizon_m: float = 0.0
    # In the autopilot process a plan runs on the app's worker thread while the control loop holds
    # the track course; deterministic runners (campaign, benches, the in-process demo) plan inline.
    background_planning: bool = True
    plan_in_process: bool = False  # background plans in a worker process, off the loop's GIL
    # During a manoeuvre the plan is made again this often from where the vehicle is, and taken when
    # it is safer than going on (0: never). About a sonar sweep: what the estimates change at.
    replan_s: float = 8.0
    # A manoeuvre predicted to lose more than this counts as one that does not end, so that fleeing
    # ahead of a faster contact on its own course yields to the other side (docs/decisions.md).
    endless_loss_s: float = 180.0
    # When no plan at cruise keeps the circles the same plans are weighed at this speed too; 0:
    # never. Below the 1.5 m/s top speed, so that the thrusters keep the yaw authority to turn.
    sprint_speed_mps: float = 1.3
    # A contact first reported inside this many D_b is a late one: the sprint may pass it on either
    # side (constrained.candidates.late_contact). 0: never.
    late_within_db: float = 1.5

    def validate(self) -> None:
        from autopilot.avoidance.registry import METHODS

        if self.passing not in ("astern", "ahead", "fastest"):
            raise ValueError("passing must be astern, ahead or fastest")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}")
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
