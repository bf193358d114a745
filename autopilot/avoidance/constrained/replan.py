"""When a plan made mid-manoeuvre replaces the one under way."""

from __future__ import annotations

import math

from autopilot.avoidance.constrained.planner import PlanRequest, best_candidate, forbidding_some_course
from autopilot.avoidance.constrained.score import Plan, score
from autopilot.avoidance.forbidden import range_rate
from autopilot.avoidance.rollout import rollout
from autopilot.avoidance.types import OwnMotion, Threat
from estimation.angles import wrap


def keeping_pace_astern(own: OwnMotion, threats: list[Threat]) -> bool:
    """Whether a contact abaft the beam keeps pace with us (its range opens by less than 0.1 m/s):
    out of the sonar's sector its track is forgotten as it coasts, and a way back that runs on beside
    it then crosses its path unseen."""
    return any(
        abs(wrap(t.encounter.bearing_rad - own.heading_rad)) > math.pi / 2
        and range_rate(t, own.heading_rad, own.speed_mps) < 0.1
        for t in threats
    )


def deciding_key(returning: bool, fresh: bool, behind: bool) -> str:
    """The last key of ``Score`` on which a new plan must beat going on. A new contact is a new
    encounter: every key counts, time loss included. In the return only a shortfall below D_b counts
    (running alongside a contact near the track's direction costs little, and the estimates are old
    by then), unless a contact astern keeps pace: then a plan that ends is taken too. Otherwise a
    shortfall or a manoeuvre that never ends; time loss alone never swaps a side, since flapping
    between the sides of a young track's estimate is the worst of both."""
    if fresh:
        return "time_loss_s"
    if returning and not behind:
        return "shortfall_m"
    return "endless"


def replan(req: PlanRequest) -> Plan | None:
    """The plan again from here, or None when going on with the side and speed under way is as
    safe (on the keys ``deciding_key`` names)."""
    assert req.going is not None
    own, goal, p = req.own, req.goal, req.params
    goal_course = math.atan2(goal[1] - own.east_m, goal[0] - own.north_m)
    threats = list(req.threats)
    relevant = forbidding_some_course(threats, goal_course, req.cruise_mps, p)
    if not relevant:
        return None
    side, speed, hold = req.going
    out = rollout(
        own,
        goal,
        relevant,
        params=p,
        limits=req.limits,
        cruise_mps=req.cruise_mps,
        speed_mps=speed,
        side=side,
        held_rad=hold,
        hold=hold is not None,
    )
    going_on = score(out, relevant, p)
    best = best_candidate(own, goal_course, req.cruise_mps, goal, threats, p, req.limits, req.first_seen_m)
    key = deciding_key(req.returning, req.fresh, keeping_pace_astern(own, relevant))
    if best is None or best.score.up_to(key) >= going_on.up_to(key):
        return None
    return best.plan
