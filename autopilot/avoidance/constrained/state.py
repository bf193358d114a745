"""The state of a constrained manoeuvre, public so that tests and tools can build one under way."""

from __future__ import annotations

from dataclasses import dataclass, field

from autopilot.avoidance.constrained.planner import PendingPlan
from autopilot.avoidance.constrained.score import Plan
from autopilot.avoidance.method import MethodState, Pending


@dataclass
class ManoeuvreState(MethodState):
    side: int = 1  # the side the circles' edge is followed on: +1 clockwise of the goal's course
    speed_mps: float = 0.0  # the plan's speed
    goal: tuple[float, float] = (0.0, 0.0)  # the end of the leg (or the rejoin point) planned for
    held_rad: float = 0.0  # the course steered last cycle, which the edge is followed from
    hold_rad: float | None = None  # the course a plan holds until the way back is clear
    planned_s: float = 0.0  # when the plan under way was made (the re-plan timer)
    way: int = 0  # the way a reversal of the turn was decided on (``Constrained._turn_way``); 0 none
    escaping: bool = False  # no course keeps D_b, announced once per episode
    # The range each track was first reported at, for the tracks reported now (ids are not reused).
    first_seen_m: dict[int, float] = field(default_factory=dict)
    pending: PendingPlan | None = None  # the first plan, while the shell solves it
    replanning: PendingPlan | None = None  # a re-plan, while the shell solves it

    def reset(self) -> None:
        super().reset()
        self.pending = None
        self.replanning = None
        self.escaping = False
        self.way = 0
        self.hold_rad = None

    def take(self, plan: Plan, edge_from_rad: float) -> None:
        """The plan starts: the course it holds, or the circles' edge followed from ``edge_from_rad``."""
        self.side, self.speed_mps, self.prediction = plan.side, plan.speed_mps, plan.prediction
        self.hold_rad = plan.prediction.hold_course_rad
        self.held_rad = edge_from_rad if self.hold_rad is None else self.hold_rad

    def waiting(self) -> list[Pending]:
        return [p for p in (self.pending, self.replanning) if p is not None and not p.done]
