"""The interface every avoidance method implements, and the state they share.

A method is made from the parameters and the vehicle's turning limits; each control cycle it takes
the ``Situation`` and its own state and returns the ``Command`` that constrains guidance's setpoint.
State is a dataclass of the method's, public so that tests and tools can build one; the method
mutates it in place and keeps nothing else between cycles. Work a method wants done off the control
loop (a plan) it leaves in ``state.waiting()`` for the shell to solve and deliver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from autopilot.avoidance.forbidden import admissible, course_grid
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Command, Limits, Phase, Prediction, Situation, Threat


class Pending(Protocol):
    """Work handed to the shell: ``solve`` anywhere, then ``deliver`` its result on the loop's thread."""

    done: bool

    def solve(self) -> object: ...

    def deliver(self, result: object) -> None: ...


@dataclass
class MethodState:
    """What every method keeps: its phase, the prediction of the manoeuvre under way, the contacts it
    is for, and the events (STATUSTEXT) it has to announce."""

    phase: Phase = Phase.TRACK
    prediction: Prediction | None = None
    threats: tuple[int, ...] = ()
    events: list[str] = field(default_factory=list)
    # Plans are left in ``waiting()`` for the shell instead of solved inline.
    defer_plans: bool = False

    def reset(self) -> None:
        """Back to following the track: a manoeuvre under way is for a situation that is gone."""
        self.phase = Phase.TRACK
        self.prediction = None
        self.threats = ()

    def set_phase(self, phase: Phase, why: str) -> None:
        if phase != self.phase:
            self.phase = phase
            self.events.append(f"Avoidance {phase.value}: {why}")

    def waiting(self) -> list[Pending]:
        return []


class Method(Protocol):
    """An avoidance method (``registry.METHODS`` maps names to them)."""

    def __init__(self, params: AvoidanceParams, limits: Limits) -> None: ...

    def new_state(self) -> MethodState: ...

    def step(self, s: Situation, state: MethodState) -> Command: ...


def threatened(
    threats: list[Threat] | tuple[Threat, ...], course_rad: float, speed_mps: float, params: AvoidanceParams
) -> list[int]:
    """Ids of the threats that forbid this course at this speed."""
    courses = course_grid(course_rad, math.radians(params.course_step_deg))
    _, _, forbidding = admissible(courses, speed_mps, list(threats), params.horizon_s)
    return forbidding
