"""The constrained method cycle by cycle: start a plan, follow the circles' edge (or the course a plan
holds), re-plan, and hand back to guidance once back on the track.

The boundary of the forbidden set is the course at which an advanced-bearing rate is zero, so
settling on it is the paper's parallel closing on to the advanced point, and the heading loop (yaw
rate at the limit, decelerated on the controller's acceleration limit) is the bang-bang turn with the
switch placed on the course the vehicle will settle at: lead compensation. As the contact passes the
boundary turns back towards the track and the vehicle follows it, the minimum-time return around a
moving safe circle; it then runs straight to the end of the leg and never re-enters a safe circle,
because only admissible courses are ever steered.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.avoidance.constrained.planner import PendingPlan, PlanRequest
from autopilot.avoidance.constrained.score import Plan, Score, score
from autopilot.avoidance.constrained.state import ManoeuvreState
from autopilot.avoidance.forbidden import (
    admissible,
    course_grid,
    course_index,
    cpa_grids,
    escape,
    follow_boundary,
    range_rate,
)
from autopilot.avoidance.method import threatened
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.rollout import rollout
from autopilot.avoidance.types import Command, Limits, OwnMotion, Phase, Situation, Threat, track_command
from estimation.angles import wrap

# Within this of the course sought the turn is over and the parallel closing begins.
SETTLED_RAD = math.radians(3.0)
# Reversing a turn under way is weighed only when the course sought lies beyond this, the other way.
REVERSAL_RAD = math.pi / 2


class Constrained:
    """Steer the admissible course nearest to the one that leads back to the track, on the side the
    plan chose; see the module docstring and docs/avoidance.md."""

    def __init__(self, params: AvoidanceParams, limits: Limits) -> None:
        self.params, self.limits = params, limits

    def new_state(self) -> ManoeuvreState:
        return ManoeuvreState()

    def _request(
        self,
        st: ManoeuvreState,
        s: Situation,
        desired_rad: float,
        *,
        goal: tuple[float, float] | None = None,
        going: tuple[int, float, float | None] | None = None,
        returning: bool = False,
        fresh: bool = False,
    ) -> PendingPlan:
        req = PlanRequest(
            s.own,
            desired_rad,
            s.cruise_mps,
            s.goal if goal is None else goal,
            s.threats,
            self.params,
            self.limits,
            st.first_seen_m,
            going=going,
            returning=returning,
            fresh=fresh,
        )
        pending = PendingPlan(req)
        if not st.defer_plans:
            pending.deliver(req.solve())
        return pending

    def step(self, s: Situation, st: ManoeuvreState) -> Command:  # type: ignore[override]
        p = self.params
        own, speed_mps, threats = s.own, s.cruise_mps, list(s.threats)
        st.first_seen_m = {
            t.track_id: st.first_seen_m.get(t.track_id, t.encounter.distance_m) for t in threats
        }
        step = math.radians(p.course_step_deg)
        started = st.phase == Phase.TRACK  # a manoeuvre starts this cycle (or none is needed)
        if started:
            st.replanning = None  # one still running is for the manoeuvre before
            forbidding = threatened(threats, s.desired_rad, speed_mps, p)
            if not forbidding:
                st.pending = None
                return track_command(s)
            if st.pending is None:
                st.pending = self._request(st, s, s.desired_rad)
            if not st.pending.done:
                return track_command(s)
            plan, st.pending = st.pending.plan, None
            if plan is None:
                st.goal, st.threats, st.held_rad = s.goal, tuple(forbidding), s.desired_rad
                # Out of the escape the manoeuvre goes on at cruise: a held speed of zero would leave a
                # vehicle that stopped behind a slow contact waiting for ever.
                st.side, st.speed_mps, st.hold_rad = 1, speed_mps, None
                st.planned_s = s.time_s - p.replan_s  # out of the escape, a plan is sought at once
                return self._escape(st, own, s.desired_rad, speed_mps, threats)
            st.take(plan, s.desired_rad)
            st.goal, st.threats = s.goal, tuple(forbidding)
            st.planned_s = s.time_s
            self._announce_start(st, threats)
        goal_course = math.atan2(st.goal[1] - own.east_m, st.goal[0] - own.north_m)
        courses = course_grid(goal_course, step)
        centre = len(courses) // 2
        ok_cruise, _, forbidding = admissible(courses, speed_mps, threats, p.horizon_s)
        if not started:
            # A contact that forbids the way back and was not planned for is a new encounter,
            # planned for at once (``replan.deciding_key``); with a re-plan under way, after it.
            new = any(i not in st.threats for i in forbidding)
            fresh = new and p.replan_s > 0 and st.replanning is None
            self._maybe_replan(st, s, fresh)
            if fresh:
                st.threats = tuple(dict.fromkeys(st.threats + tuple(forbidding)))
        speed = st.speed_mps
        if ok_cruise[centre]:
            speed = speed_mps
        elif resume_cruise(threats, own.heading_rad, speed, speed_mps, ok_cruise):
            speed = st.speed_mps = speed_mps
        ok = ok_cruise if speed == speed_mps else admissible(courses, speed, threats, p.horizon_s)[0]
        if not ok.any():
            if speed == 0.0 and self._stopped_keeps_d_b(threats):
                # The plan was to stop and let the contacts by, and the rollout that chose it waits,
                # heading held: escaping at cruise instead would be another, unpredicted manoeuvre.
                st.held_rad = own.heading_rad
                return Command(0.0, own.heading_rad, None, st.phase, st.threats, st.prediction)
            return self._escape(st, own, goal_course, speed_mps, threats)
        clear = bool(ok_cruise[centre])
        if clear:
            st.hold_rad = None  # as the rollout: once the way back is clear, the edge again
        if st.phase == Phase.RETURN and clear:
            # Straight back to the goal through any forbidden course between, as the rollouts do.
            i = centre
        else:
            h = course_index(courses, st.held_rad, step)
            i = h if st.hold_rad is not None and ok[h] else follow_boundary(ok, h, st.side)
        assert i is not None
        st.escaping = False
        held, st.held_rad = st.held_rad, float(courses[i])
        course = self._turn_way(st, own, held, st.held_rad, speed_mps, speed, threats)
        opening = all(
            range_rate(t, own.heading_rad, own.speed_mps) > 0 for t in threats if t.track_id in st.threats
        )
        if st.phase == Phase.TURN and abs(wrap(own.heading_rad - st.held_rad)) < SETTLED_RAD:
            st.set_phase(Phase.CLOSING, f"parallel closing on course {math.degrees(st.held_rad) % 360:.0f}")
        # Passed: the range of every contact that started the manoeuvre opens, or the way back to the
        # track is admissible at cruise. The manoeuvre ends only on the track with that way clear, so
        # a slowed-down or stopped vehicle does not flap between plans.
        if st.phase in (Phase.TURN, Phase.CLOSING) and (opening or clear):
            st.set_phase(Phase.RETURN, "contacts passed, back to the track")
        at_goal = math.hypot(st.goal[0] - own.north_m, st.goal[1] - own.east_m) < 3.0
        if st.phase == Phase.RETURN and clear and i == centre and (abs(s.cross_track_m) < 1.0 or at_goal):
            # Back on the track; guidance takes over (and any new threat starts a new plan).
            st.set_phase(Phase.TRACK, "back on the track")
            return Command(speed_mps, s.desired_rad, None, Phase.TRACK)
        return Command(speed, course, None, st.phase, st.threats, st.prediction)

    def _announce_start(self, st: ManoeuvreState, threats: list[Threat]) -> None:
        pr = st.prediction
        assert pr is not None
        # STATUSTEXT carries 50 characters: the manoeuvre, then what it is predicted to give.
        st.set_phase(Phase.TURN, f"{pr.side} {pr.heading_change_deg:.0f} deg, {pr.speed_mps:.1f} m/s")
        announce_hold(st)
        worst = min(
            pr.cpa_m.items(), key=lambda kv: kv[1] - next(t.d_b_m for t in threats if t.track_id == kv[0])
        )
        st.events.append(
            f"Predicted CPA {worst[1]:.0f} m (contact {worst[0]}), loss {min(pr.time_loss_s, 9999):.0f} s"
        )

    def _turn_way(
        self,
        st: ManoeuvreState,
        own: OwnMotion,
        held_rad: float,
        course_rad: float,
        cruise_mps: float,
        speed_mps: float,
        threats: list[Threat],
    ) -> float:
        """The heading to command for ``course_rad``, found along the circles' edge from ``held_rad``.
        Mid-turn the course sought can move across the arc of forbidden courses, more than a right
        angle behind the turn under way, and the heading controller would reverse the turn the short
        way: that can sweep the bow back through the contact, or be the quicker way out. So both are
        rolled out from the course held, once per reversal, and the safer taken; a tie reverses, as
        the controller would. Prevents a reversal through the contact's bearing."""
        turn = wrap(course_rad - own.heading_rad)
        r = own.yaw_rate_radps
        if abs(turn) <= REVERSAL_RAD or r * turn >= 0 or abs(r) < 0.5 * self.limits.yaw_rate_radps:
            st.way = 0
            return course_rad
        way = 1 if r > 0 else -1
        if st.way == 0:
            p = self.params
            hold = st.hold_rad is not None

            def roll(w: int) -> Score:
                out = rollout(
                    own, st.goal, threats, params=p, limits=self.limits, cruise_mps=cruise_mps,
                    speed_mps=speed_mps, side=st.side, way=w, held_rad=held_rad, hold=hold,
                )  # fmt: skip
                return score(out, threats, p)

            reverse, go_on = roll(0), roll(way)
            st.way = way if go_on < reverse else -way
        if st.way == way:
            return wrap(own.heading_rad + way * math.radians(170.0))
        return course_rad

    def _maybe_replan(self, st: ManoeuvreState, s: Situation, fresh: bool) -> None:
        """Every ``replan_s`` of a manoeuvre (a sonar sweep or so: the estimates move, a contact
        turns, another one appears), the plan again from where the vehicle is (``replan.replan``).
        ``fresh``: a new contact forbids the way back, so a plan is made now, whatever the timer."""
        own = s.own
        if st.replanning is None:
            due = self.params.replan_s > 0 and s.time_s - st.planned_s >= self.params.replan_s
            if not (due or fresh):
                return
            st.planned_s = s.time_s
            pending = self._request(
                st,
                s,
                math.atan2(st.goal[1] - own.east_m, st.goal[0] - own.north_m),
                goal=st.goal,
                going=(st.side, st.speed_mps, st.hold_rad),
                returning=st.phase == Phase.RETURN,
                fresh=fresh,
            )
            if not pending.done:
                st.replanning = pending
                return
            plan = pending.plan
        elif st.replanning.done:
            plan, st.replanning = st.replanning.plan, None
        else:
            return
        if plan is None:
            return
        self._take_replan(st, s, plan)

    def _take_replan(self, st: ManoeuvreState, s: Situation, plan: Plan) -> None:
        own = s.own
        # As a new plan starts: from the course back to the goal, the first admissible one on the
        # side chosen (what the rollout that chose it does), or the course it holds.
        st.take(plan, math.atan2(st.goal[1] - own.east_m, st.goal[0] - own.north_m))
        # The manoeuvre is passed when the contacts that shape the new plan draw away, as well.
        shaping = threatened(s.threats, st.held_rad, s.cruise_mps, self.params)
        st.threats = tuple(dict.fromkeys(st.threats + tuple(shaping)))
        pr = st.prediction
        assert pr is not None
        st.phase = Phase.TURN
        st.events.append(
            f"Avoidance re-plan: {pr.side} {pr.heading_change_deg:.0f} deg, {pr.speed_mps:.1f} m/s"
        )
        announce_hold(st)

    def _stopped_keeps_d_b(self, threats: list[Threat]) -> bool:
        """Whether, stopped, every contact's CPA stays at the uninflated D_b."""
        cpa, tcpa, _ = cpa_grids(threats, 0.0, np.zeros(1))
        dist = np.array([t.encounter.distance_m for t in threats])
        ahead = (tcpa[:, 0] > 0) & (tcpa[:, 0] < self.params.horizon_s)
        return bool((np.where(ahead, cpa[:, 0], dist) >= self.params.safe_distance_m).all())

    def _escape(
        self, st: ManoeuvreState, own: OwnMotion, centre_rad: float, speed_mps: float, threats: list[Threat]
    ) -> Command:
        courses = course_grid(centre_rad, math.radians(self.params.course_step_deg))
        i, speed, margin = escape(courses, speed_mps, threats, self.params.horizon_s)
        course = float(courses[i]) if speed > 0 else own.heading_rad
        st.held_rad = course
        if not st.escaping:
            # Announced once per episode (STATUSTEXT), not every cycle it persists.
            st.escaping = True
            how = "stop" if speed == 0 else f"course {math.degrees(course) % 360:.0f}"
            st.set_phase(Phase.CLOSING, f"no course keeps D_b: {how} ({margin:+.0f} m)")
        elif st.phase == Phase.TRACK:
            st.phase = Phase.CLOSING
        return Command(speed, course, None, st.phase, st.threats, st.prediction, True)


def resume_cruise(
    threats: list[Threat], heading_rad: float, speed_mps: float, cruise_mps: float, ok_cruise: np.ndarray
) -> bool:
    """Whether a vehicle slowed or stopped for contacts that now all draw away (one slower than us on
    our track, say) goes on at cruise around them. Prevents waiting behind a slow contact for ever."""
    return (
        speed_mps < cruise_mps
        and bool(ok_cruise.any())
        and all(range_rate(t, heading_rad, speed_mps) > 0 for t in threats)
    )


def announce_hold(st: ManoeuvreState) -> None:
    if st.hold_rad is not None:
        st.events.append(f"Avoidance holds course {math.degrees(st.hold_rad) % 360:.0f} until clear")
