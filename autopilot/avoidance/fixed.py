"""Baselines: a fixed 30 deg turn to starboard, and no manoeuvre at all (the unavoided CPA)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.avoidance.forbidden import range_rate
from autopilot.avoidance.method import MethodState, threatened
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Command, Limits, Phase, Situation, track_command
from estimation.angles import wrap

FIXED_TURN_RAD = math.radians(30.0)


@dataclass
class FixedState(MethodState):
    held_rad: float = 0.0


class Fixed30:
    """30 deg to starboard, held until the track course is clear and every contact draws away."""

    def __init__(self, params: AvoidanceParams, limits: Limits) -> None:
        self.params, self.limits = params, limits

    def new_state(self) -> FixedState:
        return FixedState()

    def step(self, s: Situation, st: FixedState) -> Command:  # type: ignore[override]
        own = s.own
        forbidding = threatened(s.threats, s.desired_rad, s.cruise_mps, self.params)
        if st.phase == Phase.TRACK:
            if not forbidding:
                return track_command(s)
            st.threats = tuple(forbidding)
            st.held_rad = wrap(s.desired_rad + FIXED_TURN_RAD)
            st.set_phase(Phase.CLOSING, "30 deg to starboard")
        by_id = {t.track_id: t for t in s.threats}
        opening = all(
            range_rate(by_id[i], own.heading_rad, own.speed_mps) > 0 for i in st.threats if i in by_id
        )
        if not forbidding and opening:
            st.set_phase(Phase.TRACK, "clear: back to the track")
            return track_command(s)
        return Command(s.cruise_mps, st.held_rad, None, st.phase, st.threats)


class NoManoeuvre:
    """Guidance's setpoint unchanged, whatever the contacts."""

    def __init__(self, params: AvoidanceParams, limits: Limits) -> None:
        self.params, self.limits = params, limits

    def new_state(self) -> MethodState:
        return MethodState()

    def step(self, s: Situation, st: MethodState) -> Command:
        if st.phase != Phase.TRACK:
            st.reset()
        return track_command(s)
