"""The seed paper's bang-bang law as written, and with lead compensation.

``paper``: u = sign(delta) at the yaw-rate limit from t0 until the advanced-bearing rate delta
crosses zero (t_p), then u = 0; when the range opens, the opposite signal for twice the duration,
then straight back to the track. No lead compensation, no check of the return.
``paper_lead``: the same, but switching when delta evaluated at the course the vehicle will settle
at (the heading plus the turn still to come under the yaw acceleration limit) crosses zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.avoidance.forbidden import range_rate
from autopilot.avoidance.geometry import advanced_bearings
from autopilot.avoidance.method import MethodState, threatened
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Command, Limits, OwnMotion, Phase, Situation, Threat, track_command
from estimation.angles import wrap


@dataclass
class PaperState(MethodState):
    u: int = 0  # the turn's sign, +1 to starboard
    t0_s: float = 0.0  # the turn began
    tp_s: float = 0.0  # the switch: delta crossed zero
    return_end_s: float = 0.0  # the opposite signal ends
    hold_heading_rad: float | None = None  # u = 0 has let the turn run out: this course is kept
    return_cross_sign: float = 0.0  # the side of the track the return started on
    focus: int = 0  # the contact the law is for: the nearest that forbids the track
    passing_side: str = "astern"  # astern (N^2) or ahead (N^1)


class Paper:
    lead = False

    def __init__(self, params: AvoidanceParams, limits: Limits) -> None:
        self.params, self.limits = params, limits

    def new_state(self) -> PaperState:
        return PaperState()

    @staticmethod
    def _delta(st: PaperState, t: Threat, own: OwnMotion, course_rad: float) -> float:
        e = t.encounter
        if e.distance_m <= t.d_b_m:
            return 0.0
        ab = advanced_bearings(e, own.speed_mps, course_rad, t.d_b_m)
        return ab.n2_rate_radps if st.passing_side == "astern" else ab.n1_rate_radps

    def step(self, s: Situation, st: PaperState) -> Command:  # type: ignore[override]
        p, lim = self.params, self.limits
        own, now_s, desired_rad, speed_mps = s.own, s.time_s, s.desired_rad, s.cruise_mps
        by_id = {t.track_id: t for t in s.threats}
        if st.phase == Phase.TRACK:
            forbidding = threatened(s.threats, desired_rad, speed_mps, p)
            if not forbidding:
                return track_command(s)
            focus = min(forbidding, key=lambda i: by_id[i].encounter.distance_m)
            st.focus, st.threats = focus, tuple(forbidding)
            st.passing_side = "ahead" if p.passing == "ahead" else "astern"
            delta = self._delta(st, by_id[focus], own, own.heading_rad)
            st.u = 1 if delta >= 0 else -1
            st.t0_s = now_s
            st.hold_heading_rad = None
            st.prediction = None
            rate = math.degrees(lim.yaw_rate_radps)
            st.set_phase(Phase.TURN, f"contact {focus}: u = {st.u:+d} at {rate:.0f} deg/s")
        t = by_id.get(st.focus)
        if st.phase == Phase.TURN:
            course = own.heading_rad
            if self.lead:
                r = own.yaw_rate_radps
                course = own.heading_rad + r * abs(r) / (2 * lim.yaw_accel_radps2)
            switched = t is None or math.copysign(1, self._delta(st, t, own, course)) != st.u
            if switched or abs(wrap(own.heading_rad - desired_rad)) > math.radians(90):
                st.tp_s = now_s
                st.hold_heading_rad = course if self.lead else None
                st.set_phase(Phase.CLOSING, f"t_p = {now_s - st.t0_s:.1f} s after t0: u = 0")
            else:
                return Command(speed_mps, None, st.u * lim.yaw_rate_radps, st.phase, st.threats)
        if st.phase == Phase.CLOSING:
            if st.hold_heading_rad is None and now_s - st.tp_s > 2.0:
                st.hold_heading_rad = own.heading_rad  # u = 0 has let the turn run out: keep that course
            if t is None or range_rate(t, own.heading_rad, own.speed_mps) > 0:
                st.return_end_s = now_s + 2 * (st.tp_s - st.t0_s)
                st.return_cross_sign = math.copysign(1, s.cross_track_m)
                back = 2 * (st.tp_s - st.t0_s)
                st.set_phase(Phase.RETURN, f"contact passed: u = {-st.u:+d} for {back:.1f} s")
            elif st.hold_heading_rad is None:
                return Command(speed_mps, None, 0.0, st.phase, st.threats)
            else:
                return Command(speed_mps, st.hold_heading_rad, None, st.phase, st.threats)
        # RETURN: the opposite signal for twice the duration, then straight on until the track.
        if now_s < st.return_end_s:
            st.hold_heading_rad = None
            return Command(speed_mps, None, -st.u * lim.yaw_rate_radps, st.phase, st.threats)
        if st.hold_heading_rad is None:
            st.hold_heading_rad = own.heading_rad
        if math.copysign(1, s.cross_track_m) != st.return_cross_sign or abs(s.cross_track_m) < 0.5:
            st.set_phase(Phase.TRACK, "back on the track")
            return Command(speed_mps, desired_rad, None, Phase.TRACK)
        return Command(speed_mps, st.hold_heading_rad, None, st.phase, st.threats)


class PaperLead(Paper):
    lead = True
