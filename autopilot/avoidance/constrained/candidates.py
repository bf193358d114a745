"""The generators of candidate plans. Each takes the best candidate so far and returns the better
of it and its own, so the planner runs them in turn (``planner.RULES``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.avoidance.constrained.score import Candidate, Plan, score
from autopilot.avoidance.forbidden import (
    admissible,
    course_grid,
    course_index,
    first_admissible,
    follow_boundary,
)
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.rollout import Outcome, rollout
from autopilot.avoidance.types import Limits, OwnMotion, Prediction, Threat
from estimation.angles import wrap

# The courses the holds try: every 15 deg around from the heading.
HOLD_STEP = math.radians(15.0)


@dataclass(frozen=True)
class PlanContext:
    """What every generator plans from: the vehicle, guidance's course and cruise speed, the goal,
    the steered threats that forbid some course (``threats``) and the ranges each track was first
    reported at."""

    own: OwnMotion
    desired_rad: float
    cruise_mps: float
    goal: tuple[float, float]
    threats: list[Threat]
    moving: bool  # some threat (of all, not only those forbidding a course) is under way
    params: AvoidanceParams
    limits: Limits
    first_seen_m: dict[int, float]

    def roll(
        self,
        speed_mps: float,
        side: int,
        *,
        give_up_loss_s: float = math.inf,
        held_rad: float | None = None,
        hold: bool = False,
    ) -> Outcome:
        return rollout(
            self.own,
            self.goal,
            self.threats,
            params=self.params,
            limits=self.limits,
            cruise_mps=self.cruise_mps,
            speed_mps=speed_mps,
            side=side,
            give_up_loss_s=give_up_loss_s,
            held_rad=held_rad,
            hold=hold,
        )


def side_name(i: int, centre: int, side: int) -> str:
    """The side a plan along the circles' edge turns to, as predictions report it."""
    return "none" if i == centre else ("starboard" if side > 0 else "port")


def off_side(passing: str, sided: bool, i: int, centre: int, astern: np.ndarray) -> bool:
    """Whether course ``i`` passes on the side ``passing`` does not configure, when held to it
    (``sided``): keeping the track course (``centre``) and ``fastest`` pass on no side."""
    return sided and passing != "fastest" and i != centre and bool(astern[i]) != (passing == "astern")


def _candidate(
    ctx: PlanContext, out: Outcome, side: int, speed: float, pr: Prediction, rule: str
) -> Candidate:
    return Candidate(score(out, ctx.threats, ctx.params), Plan(side, speed, pr), rule)


def edge(ctx: PlanContext) -> Candidate | None:
    """The circles' edge followed either way at cruise, half speed and stopped: the paper's parallel
    closing with lead compensation and speed as a second control. The configured side first; the
    other side only when no course at all passes on it (a head-on contact has no "astern" worth the
    name) or when none of its manoeuvres ends: a side merely predicted short of D_b is kept, since
    swapping to cross ahead of a contact is the worst way for a young estimate to be wrong."""
    p, cruise = ctx.params, ctx.cruise_mps
    courses = course_grid(ctx.desired_rad, math.radians(p.course_step_deg))
    centre = len(courses) // 2
    speeds = [cruise]
    if p.speed_control:
        speeds += [cruise * f for f in (0.5, 0.0)]
    best: Candidate | None = None
    for sided_pass in (True, False):
        for s in speeds:
            for side in (1, -1):
                if not sided_pass and best is not None and best.score.endless is False:
                    return best  # the configured side has a manoeuvre that ends: keep to it
                if s == 0.0 and side == -1:
                    continue  # stopped, the side does not matter
                ok, astern, _ = admissible(courses, s, ctx.threats, p.horizon_s)
                i = follow_boundary(ok, centre, side) if ok[centre] else first_admissible(ok, centre, side)
                if i is None and s == 0.0 and best is not None:
                    # Stopping needs no course: weighed against a manoeuvre found (one that may never
                    # end); with none at all, the escape does better, re-planned every cycle.
                    i = centre
                if i is None:
                    continue
                if off_side(p.passing, sided_pass and ctx.moving, i, centre, astern):
                    continue
                bound = best.bound_s if best is not None else math.inf
                out = ctx.roll(s, side if i != centre else 1, give_up_loss_s=bound)
                pr = Prediction(
                    round(out.time_loss_s, 2),
                    out.cpa_m,
                    round(out.turned_deg, 1),
                    s,
                    side_name(i, centre, side),
                )
                c = _candidate(ctx, out, side, s, pr, "edge")
                if best is None or c.score < best.score:
                    best = c
    return best


def holds_apply(ctx: PlanContext, best: Candidate) -> bool:
    """Holds are weighed only for a plan short of the uninflated D_b or one that never ends: tried
    wherever only the inflated circles are short, they turned away from more contacts than needed."""
    return (best.score.shortfall_m > 0 or best.score.endless) and ctx.moving


def holds(ctx: PlanContext, best: Candidate) -> Candidate:
    """Turning to a course and holding it until the way back is clear, every ``HOLD_STEP`` around
    from the heading, at cruise. Prevents running alongside a contact as fast as we are for as long
    as it is there, as the circles' edge (kept as near the goal's course as they allow) does: turning
    further away lets it draw ahead and the return pass astern of it."""
    p, own, cruise = ctx.params, ctx.own, ctx.cruise_mps
    step = math.radians(p.course_step_deg)
    courses = course_grid(own.heading_rad, step)
    ok, _, _ = admissible(courses, cruise, ctx.threats, p.horizon_s)
    for k in range(-round(math.pi / HOLD_STEP) + 1, round(math.pi / HOLD_STEP) + 1):
        i = course_index(courses, own.heading_rad + k * HOLD_STEP, step)
        if not ok[i]:
            continue
        hold = float(courses[i])
        side = 1 if k >= 0 else -1
        out = ctx.roll(cruise, side, give_up_loss_s=best.bound_s, held_rad=hold, hold=True)
        name = "starboard" if wrap(hold - own.heading_rad) >= 0 else "port"
        pr = Prediction(round(out.time_loss_s, 2), out.cpa_m, round(out.turned_deg, 1), cruise, name, hold)
        c = _candidate(ctx, out, side, cruise, pr, "hold")
        if c.score < best.score:
            best = c
    return best


def late_contact(ctx: PlanContext) -> bool:
    """Whether a contact was first reported inside ``late_within_db`` D_b: the plan astern of it was
    made on an estimate a sweep or two old, and the sprint may pass it on either side."""
    p = ctx.params
    limit = p.late_within_db * p.safe_distance_m
    return any(ctx.first_seen_m.get(t.track_id, math.inf) < limit for t in ctx.threats)


def sprints_apply(ctx: PlanContext, best: Candidate) -> bool:
    """Sprints are weighed only when no plan at cruise keeps every (inflated) circle."""
    short = best.score.shortfall_m > 0 or best.score.inflated_shortfall_m > 0
    p = ctx.params
    return short and ctx.moving and p.speed_control and p.sprint_speed_mps > ctx.cruise_mps


def sprints(ctx: PlanContext, best: Candidate) -> Candidate:
    """The circles' edge either way at the sprint speed, until the way back is clear: speed is the
    paper's other control, and the one left to contacts confirmed late. Prevents a pass inside the
    circles that a faster run would keep. On the configured side only, unless even the uninflated
    D_b is predicted short or a contact was first reported late: a young track's inflated circle is
    often not kept astern at cruise, and sprinting ahead of it turns an ordinary encounter into a
    long turn across the contact's bow."""
    p = ctx.params
    courses = course_grid(ctx.desired_rad, math.radians(p.course_step_deg))
    centre = len(courses) // 2
    ok, astern, _ = admissible(courses, p.sprint_speed_mps, ctx.threats, p.horizon_s)
    sided = best.score.shortfall_m <= 0 and not late_contact(ctx)
    for side in (1, -1):
        i = follow_boundary(ok, centre, side) if ok[centre] else first_admissible(ok, centre, side)
        if i is None:
            continue
        if off_side(p.passing, sided, i, centre, astern):
            continue
        out = ctx.roll(p.sprint_speed_mps, side if i != centre else 1)
        name = side_name(i, centre, side)
        pr = Prediction(
            round(out.time_loss_s, 2), out.cpa_m, round(out.turned_deg, 1), p.sprint_speed_mps, name
        )
        c = _candidate(ctx, out, side, p.sprint_speed_mps, pr, "sprint")
        if c.score < best.score:
            best = c
    return best
