"""The planner: the candidates in turn, each rolled out and scored, the best kept."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from autopilot.avoidance.constrained import candidates as gen
from autopilot.avoidance.constrained.candidates import PlanContext
from autopilot.avoidance.constrained.score import Candidate, Plan
from autopilot.avoidance.forbidden import admissible, course_grid
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Limits, OwnMotion, Threat

# After the circles' edge, each rule (when it applies to the best so far) and its generator.
RULES: tuple[
    tuple[str, Callable[[PlanContext, Candidate], bool], Callable[[PlanContext, Candidate], Candidate]], ...
] = (
    ("hold", gen.holds_apply, gen.holds),
    ("sprint", gen.sprints_apply, gen.sprints),
)


def forbidding_some_course(
    threats: list[Threat], centre_rad: float, speed_mps: float, params: AvoidanceParams
) -> list[Threat]:
    """The threats that forbid some course at this speed: only those can shape a manoeuvre."""
    relevant: list[Threat] = []
    courses = course_grid(centre_rad, math.radians(params.course_step_deg))
    admissible(courses, speed_mps, threats, params.horizon_s, relevant)
    return relevant


def best_candidate(
    own: OwnMotion,
    desired_rad: float,
    cruise_mps: float,
    goal: tuple[float, float],
    threats: list[Threat],
    params: AvoidanceParams,
    limits: Limits,
    first_seen_m: dict[int, float],
) -> Candidate | None:
    """The best plan from here against the steered ``threats``, or None when no course keeps D_b."""
    relevant = forbidding_some_course(threats, desired_rad, cruise_mps, params)
    ctx = PlanContext(
        own,
        desired_rad,
        cruise_mps,
        goal,
        relevant or threats,
        any(t.encounter.speed_mps > 0.05 for t in threats),
        params,
        limits,
        first_seen_m,
    )
    best = gen.edge(ctx)
    if best is None:
        return None
    for _, applies, generate in RULES:
        if applies(ctx, best):
            best = generate(ctx, best)
    return best


@dataclass(frozen=True)
class PlanRequest:
    """A plan to make, with everything it is made from: solvable anywhere (a worker thread of the
    app's, or inline), since it holds no reference to the state that asked for it."""

    own: OwnMotion
    desired_rad: float
    cruise_mps: float
    goal: tuple[float, float]
    threats: tuple[Threat, ...]
    params: AvoidanceParams
    limits: Limits
    first_seen_m: dict[int, float]
    # A re-plan: the (side, speed, course held) under way and what the plan must beat.
    going: tuple[int, float, float | None] | None = None
    returning: bool = False
    fresh: bool = False

    def solve(self) -> Plan | None:
        from autopilot.avoidance.constrained.replan import replan

        if self.going is None:
            c = best_candidate(
                self.own,
                self.desired_rad,
                self.cruise_mps,
                self.goal,
                list(self.threats),
                self.params,
                self.limits,
                self.first_seen_m,
            )
            return None if c is None else c.plan
        return replan(self)


@dataclass(eq=False)
class PendingPlan:
    """A request handed out and, once solved, its plan (None: no course keeps D_b)."""

    request: PlanRequest
    done: bool = False
    plan: Plan | None = field(default=None)

    def solve(self) -> Plan | None:
        return self.request.solve()

    def deliver(self, plan: Plan | None) -> None:  # type: ignore[override]
        self.done, self.plan = True, plan
