"""``Avoidance``: the method named by the parameters, its state, and the events it announces; what
the vehicle core calls every control cycle, between guidance and the setpoint."""

from __future__ import annotations

from dataclasses import dataclass, field

from autopilot.avoidance.method import Method, MethodState, Pending
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.registry import METHODS
from autopilot.avoidance.threats import steered
from autopilot.avoidance.types import Command, Limits, OwnMotion, Phase, Prediction, Situation, Threat


@dataclass
class Avoidance:
    """One per vehicle. ``background``: plans are left in ``waiting()`` for the shell to solve off
    the control loop (the track course is held meanwhile); otherwise they are solved inline."""

    params: AvoidanceParams = field(default_factory=AvoidanceParams)
    limits: Limits = field(default_factory=Limits)
    background: bool = False
    method: Method = field(init=False)
    state: MethodState = field(init=False)

    def __post_init__(self) -> None:
        self._build()

    def _build(self) -> None:
        self.method = METHODS[self.params.method](self.params, self.limits)
        events = self.state.events if hasattr(self, "state") else []
        self.state = self.method.new_state()
        self.state.events = events
        self.state.defer_plans = self.background

    def plan_in_background(self, on: bool = True) -> None:
        """Leave plans in ``waiting()`` for a shell to solve (``autopilot.plan_worker``)."""
        self.background = self.state.defer_plans = on

    def configure(self, params: AvoidanceParams, limits: Limits) -> None:
        """New parameters in flight: a changed method starts from its own fresh state."""
        changed = params.method != self.params.method
        self.params, self.limits = params, limits
        if changed:
            self._build()
        else:
            self.method.params, self.method.limits = params, limits  # type: ignore[attr-defined]

    @property
    def phase(self) -> Phase:
        return self.state.phase

    @property
    def prediction(self) -> Prediction | None:
        return self.state.prediction

    @property
    def events(self) -> list[str]:
        return self.state.events

    def reset(self) -> None:
        self.state.reset()

    def waiting(self) -> list[Pending]:
        """Plans to be solved off the control loop, then delivered with their ``deliver``."""
        return self.state.waiting()

    def step(
        self,
        now_s: float,
        own: OwnMotion,
        desired_rad: float,
        speed_mps: float,
        goal: tuple[float, float],
        cross_track_m: float,
        threats: list[Threat],
    ) -> Command:
        # Off, or a vehicle stopped on its track by a failsafe (no time loss to minimise, and the
        # methods divide by the cruise speed): the track's command, the manoeuvre forgotten.
        if not self.params.enabled or speed_mps <= 0.0:
            if self.state.phase != Phase.TRACK:
                self.reset()
            return Command(speed_mps, desired_rad, None, Phase.TRACK)
        s = Situation(
            now_s, own, desired_rad, speed_mps, goal, cross_track_m, tuple(steered(threats, self.params))
        )
        return self.method.step(s, self.state)
