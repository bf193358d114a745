"""Avoidance manoeuvres behind one planner the vehicle core calls every control cycle.

Methods (``AvoidanceParams.method``):

``constrained`` (default)
    Steer the admissible course nearest to the one that leads back to the track, on the side the
    manoeuvre started on. The boundary of the forbidden set is the course at which an advanced-bearing
    rate is zero, so settling on it is the paper's parallel closing on to the advanced point, and the
    heading loop (yaw rate at the limit, decelerated on the controller's acceleration limit) is the
    bang-bang turn with the switch placed on the course the vehicle will settle at: lead compensation.
    As the contact passes, the boundary turns back towards the track and the vehicle follows it, which
    is the minimum-time return around a moving safe circle; it then runs straight to the end of the leg
    (the time-optimal return for a vehicle that must be on the track there) and never re-enters a safe
    circle, because only admissible courses are ever steered. Speed is a control too: before the
    manoeuvre starts, candidate (side, speed) pairs are rolled out kinematically and the one with the
    least predicted time loss that keeps every predicted CPA at D_b is chosen.
``paper``
    The seed paper as written: u = sign(delta) at the yaw-rate limit from t0 until the advanced-bearing
    rate delta crosses zero (t_p), then u = 0; when the range opens, the opposite signal for twice the
    duration, then straight back to the track. No lead compensation, no check of the return.
``paper_lead``
    The same, but switching when delta evaluated at the course the vehicle will settle at (the heading
    plus the turn still to come under the controller's yaw acceleration limit) crosses zero.
``fixed30``
    A baseline: 30 deg to starboard, held until the track course is clear.
``none``
    No manoeuvre (for measuring the unavoided CPA).
"""

from __future__ import annotations

import math
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from autopilot.avoidance.constrain import AvoidanceParams, Threat
from autopilot.avoidance.geometry import advanced_bearings

METHODS = ("constrained", "paper", "paper_lead", "fixed30", "none")


# The courses tried by Avoidance._holds: every 15 deg around from the heading.
HOLD_STEP = math.radians(15.0)


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class Phase(StrEnum):
    TRACK = "track"
    TURN = "turn"  # turning at the yaw-rate limit
    CLOSING = "closing"  # parallel closing on to the advanced point (u = 0)
    RETURN = "return"  # contact passed: back to the track


@dataclass(frozen=True)
class OwnMotion:
    north_m: float
    east_m: float
    heading_rad: float
    speed_mps: float
    yaw_rate_radps: float


@dataclass(frozen=True)
class Prediction:
    """What the chosen manoeuvre is expected to cost and give, computed before it starts."""

    time_loss_s: float
    cpa_m: dict[int, float]
    heading_change_deg: float
    speed_mps: float
    side: str  # starboard | port | none
    # A manoeuvre that turns to this course and holds it until the way back is clear (see
    # Avoidance._holds); None: the circles' edge is followed.
    hold_course_rad: float | None = None


# A candidate plan as the planner weighs it: (its score, see Avoidance._score; side; speed; prediction).
Scored = tuple[tuple[float, bool, float, float], int, float, Prediction]


@dataclass(frozen=True)
class Command:
    speed_mps: float
    heading_rad: float | None
    yaw_rate_radps: float | None
    phase: Phase
    threats: tuple[int, ...] = ()
    prediction: Prediction | None = None
    no_admissible_course: bool = False


@dataclass(frozen=True)
class Limits:
    """The vehicle's turning limits as the controller enforces them."""

    yaw_rate_radps: float = math.radians(10.0)
    yaw_accel_radps2: float = math.radians(15.0)


def cpa_grids(
    threats: list[Threat], speed_mps: float, courses: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CPA, TCPA and 'passes astern' of every contact (rows) for every own course (columns) at one
    speed: eq. (2)'s straight runs, vectorised over contacts and courses at once."""
    # Component arrays rather than (T, C, 2) stacks: the rollouts call this hundreds of times per
    # plan on small grids, where numpy's per-call overhead is the cost.
    enc = [t.encounter for t in threats]
    pn, pe, vn, ve = (
        np.array(c)[:, None]
        for c in zip(
            *(
                (
                    e.distance_m * math.cos(e.bearing_rad),
                    e.distance_m * math.sin(e.bearing_rad),
                    e.speed_mps * math.cos(e.course_rad),
                    e.speed_mps * math.sin(e.course_rad),
                )
                for e in enc
            ),
            strict=True,
        )
    )
    wn = vn - speed_mps * np.cos(courses)  # contact relative to us
    we = ve - speed_mps * np.sin(courses)
    w2 = np.maximum(wn * wn + we * we, 1e-12)
    tcpa = -(wn * pn + we * pe) / w2
    ahead = np.maximum(tcpa, 0.0)
    rn, re_ = pn + wn * ahead, pe + we * ahead  # contact minus own at CPA
    cpa = np.hypot(rn, re_)
    # We pass astern when, at CPA, we are behind the contact: (own - contact) . v_j < 0.
    astern = rn * vn + re_ * ve > 0.0
    return cpa, tcpa, astern


def admissible(
    courses: np.ndarray,
    speed_mps: float,
    threats: list[Threat],
    horizon_s: float,
    relevant: list[Threat] | None = None,
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """(ok, astern, forbidding): courses keeping every CPA at D_b; whether each passes astern of every
    moving contact that forbids some course; ids of contacts forbidding the grid's centre course
    (``courses[len // 2]``). Contacts forbidding any course are appended to ``relevant``."""
    n = len(courses)
    if not threats:
        return np.ones(n, dtype=bool), np.ones(n, dtype=bool), []
    cpa, tcpa, astern = cpa_grids(threats, speed_mps, courses)
    d_b = np.array([t.d_b_m for t in threats])
    bad = (cpa < d_b[:, None]) & (tcpa > 0) & (tcpa < horizon_s)
    some = bad.any(axis=1)
    moving = np.array([t.encounter.speed_mps > 0.05 for t in threats]) & some
    ok = ~bad.any(axis=0)
    astern_all = astern[moving].all(axis=0) if moving.any() else np.ones(n, dtype=bool)
    if relevant is not None:
        relevant.extend(t for t, k in zip(threats, some, strict=True) if k)
    forbidding = [t.track_id for t, k in zip(threats, bad[:, n // 2], strict=True) if k]
    return ok, astern_all, forbidding


def escape(
    courses: np.ndarray, speed_mps: float, threats: list[Threat], horizon_s: float
) -> tuple[int, float, float]:
    """When no course keeps D_b (a contact already inside its safe circle, or surrounded): the course
    and speed (cruise or stopped) that keep the smallest CPA largest. Returns (index, speed, CPA)."""
    dist = np.array([t.encounter.distance_m for t in threats])[:, None]
    d_b = np.array([t.d_b_m for t in threats])[:, None]
    cpa, tcpa, _ = cpa_grids(threats, speed_mps, courses)
    worst = (np.where((tcpa > 0) & (tcpa < horizon_s), cpa, dist) - d_b).min(axis=0)
    c0, t0, _ = cpa_grids(threats, 0.0, courses[:1])
    still = float((np.where((t0 > 0) & (t0 < horizon_s), c0, dist) - d_b).min())
    i = int(np.argmax(worst))
    if still > worst[i]:
        return i, 0.0, still
    return i, speed_mps, float(worst[i])


def _grid(centre_rad: float, step_rad: float) -> np.ndarray:
    return centre_rad + np.arange(-math.pi, math.pi, step_rad)


def _index(courses: np.ndarray, course_rad: float, step_rad: float) -> int:
    return round((wrap(course_rad - courses[len(courses) // 2]) + math.pi) / step_rad) % len(courses)


def follow_boundary(ok: np.ndarray, held: int, side: int) -> int | None:
    """From the held course, the admissible course nearest to the grid's centre reachable without
    crossing a forbidden course; if the held course became forbidden, the first admissible one beyond
    it on the manoeuvre's side (``side`` = +1 clockwise of the centre, -1 anticlockwise)."""
    n, centre = len(ok), len(ok) // 2
    if ok[held]:
        i = held
        toward = 1 if held < centre else -1
        while i != centre and ok[i + toward]:
            i += toward
        return i
    i = held
    for _ in range(n):
        i = (i + side) % n
        if ok[i]:
            return i
    return None


def rollout(
    own: OwnMotion,
    goal: tuple[float, float],
    threats: list[Threat],
    params: AvoidanceParams,
    limits: Limits,
    cruise_mps: float,
    speed_mps: float,
    side: int,
    dt_s: float = 1.0,
    max_s: float = 900.0,
    give_up_loss_s: float = math.inf,
    way: int = 0,
    held_rad: float | None = None,
    hold: bool = False,
) -> tuple[float, dict[int, float], float]:
    """Kinematic prediction of the constrained policy with a given side and manoeuvre speed: (time
    loss against running straight to ``goal`` at cruise, CPA per contact, largest heading change).
    Once even a straight run from where it has got to would lose more than ``give_up_loss_s`` (the
    loss of a plan already found that keeps every D_b), it stops and returns an infinite loss.
    ``way`` (+1 clockwise, -1): the turn under way goes on that way while the course sought lies more
    than a right angle the other way (see ``Avoidance._turn_way``); 0, the short way throughout.
    ``held_rad``: the course held by a manoeuvre under way, which the circles' edge is followed from;
    with ``hold``, that course is held itself while it is admissible (the first admissible one beyond
    it on ``side`` when it is not), until the way to the goal is clear."""
    step = math.radians(1.0)
    n, e, psi = own.north_m, own.east_m, own.heading_rad
    psi0 = psi
    # Contacts run straight on from their estimated positions (absolute, north/east).
    start = [
        (
            t,
            own.north_m + t.encounter.distance_m * math.cos(t.encounter.bearing_rad),
            own.east_m + t.encounter.distance_m * math.sin(t.encounter.bearing_rad),
            t.encounter.speed_mps * math.cos(t.encounter.course_rad),
            t.encounter.speed_mps * math.sin(t.encounter.course_rad),
        )
        for t in threats
    ]
    cpa = {t.track_id: t.encounter.distance_m for t in threats}
    straight = math.hypot(goal[0] - n, goal[1] - e) / cruise_mps
    held = held_rad
    speed = speed_mps
    turned = 0.0
    t = 0.0
    while t < max_s:
        dn, de = goal[0] - n, goal[1] - e
        dist = math.hypot(dn, de)
        if dist < max(2.0, cruise_mps * dt_s):
            return t + dist / cruise_mps - straight, cpa, math.degrees(turned)
        if t + dist / cruise_mps - straight > give_up_loss_s:
            return math.inf, cpa, math.degrees(turned)
        goal_course = math.atan2(de, dn)
        if held is None and speed == cruise_mps and abs(wrap(goal_course - psi)) < 1e-9:
            rest = _straight_rest(start, n, e, t, psi, goal, cruise_mps, dt_s, max_s, cpa)
            if rest is not None:
                return rest - straight, cpa, math.degrees(turned)
        now = []
        for th, cn, ce, vn, ve in start:
            rn, re_ = cn + vn * t - n, ce + ve * t - e
            d = max(math.hypot(rn, re_), 1e-6)
            cpa[th.track_id] = min(cpa[th.track_id], d)
            seen = replace(th.encounter, distance_m=d, bearing_rad=math.atan2(re_, rn))
            now.append(replace(th, encounter=seen))
        courses = _grid(goal_course, step)
        ok_cruise, _, _ = admissible(courses, cruise_mps, now, params.horizon_s)
        if held is not None and ok_cruise[len(courses) // 2]:
            held, speed, hold = None, cruise_mps, False  # clear: straight to the goal at cruise
        elif speed < cruise_mps and ok_cruise.any() and all(_range_rate(th, psi, speed) > 0 for th in now):
            speed = cruise_mps  # slowed for contacts that now draw away: on again, around them
        target = goal_course
        if held is not None or not ok_cruise[len(courses) // 2]:
            ok = ok_cruise if speed == cruise_mps else admissible(courses, speed, now, params.horizon_s)[0]
            if held is None:
                held = goal_course
            h = _index(courses, held, step)
            i = h if hold and ok[h] else follow_boundary(ok, h, side) if ok.any() else None
            if i is None:
                speed = 0.0
                target = psi
            else:
                target = float(courses[i])
            held = target
        turn = wrap(target - psi)
        if way and way * turn < -math.pi / 2:
            turn = way * math.pi
        else:
            way = 0
        dpsi = max(-limits.yaw_rate_radps * dt_s, min(limits.yaw_rate_radps * dt_s, turn))
        psi = wrap(psi + dpsi)
        turned = max(turned, abs(wrap(psi - psi0)))
        n += speed * math.cos(psi) * dt_s
        e += speed * math.sin(psi) * dt_s
        t += dt_s
    return math.inf, cpa, math.degrees(turned)


def _straight_rest(
    start: list[tuple[Threat, float, float, float, float]],
    n: float,
    e: float,
    t: float,
    psi: float,
    goal: tuple[float, float],
    cruise_mps: float,
    dt_s: float,
    max_s: float,
    cpa: dict[int, float],
) -> float | None:
    """The rest of a rollout that is on the goal's course at cruise with nothing ahead: the steps it
    would take, done at once. Valid only when that course stays admissible to the goal, which holds
    when every contact's CPA on it is at its D_b or already behind (on a straight run the relative
    motion is a fixed line, so neither changes). Updates ``cpa``; returns the arrival time, or None
    when stepping must go on."""
    vn, ve = cruise_mps * math.cos(psi), cruise_mps * math.sin(psi)
    for th, cn, ce, wn, we in start:
        pn, pe = cn + wn * t - n, ce + we * t - e  # contact relative to us
        rn, re_ = wn - vn, we - ve
        w2 = rn * rn + re_ * re_
        tcpa = -(pn * rn + pe * re_) / w2 if w2 > 1e-12 else 0.0
        if tcpa > 0 and math.hypot(pn + rn * tcpa, pe + re_ * tcpa) < th.d_b_m:
            return None
    reach = math.hypot(goal[0] - n, goal[1] - e)
    k = np.arange(int(reach / (cruise_mps * dt_s)) + 3)
    on = n + vn * dt_s * k
    oe = e + ve * dt_s * k
    dist = np.hypot(goal[0] - on, goal[1] - oe)
    arrive = int(np.argmax(dist < max(2.0, cruise_mps * dt_s)))
    if t + arrive * dt_s >= max_s:
        return None
    tk = t + dt_s * k[:arrive]
    for th, cn, ce, wn, we in start:
        d = np.hypot(cn + wn * tk - on[:arrive], ce + we * tk - oe[:arrive])
        if len(d):
            cpa[th.track_id] = min(cpa[th.track_id], float(max(d.min(), 1e-6)))
    return float(t + arrive * dt_s + dist[arrive] / cruise_mps)


@dataclass
class Avoidance:
    """The stateful planner (one per vehicle); see the module docstring for the methods."""

    params: AvoidanceParams = field(default_factory=AvoidanceParams)
    limits: Limits = field(default_factory=Limits)
    phase: Phase = Phase.TRACK
    events: list[str] = field(default_factory=list)
    prediction: Prediction | None = None
    _held: float = 0.0
    _side: int = 1
    _speed: float = 0.0
    _goal: tuple[float, float] = (0.0, 0.0)
    _threats: tuple[int, ...] = ()
    _u: int = 0
    _t0: float = 0.0
    _tp: float = 0.0
    _t_return_end: float = 0.0
    _hold_heading: float | None = None
    _return_cross_sign: float = 0.0
    _focus: int = 0
    _escaping: bool = False
    _way: int = 0  # the way a reversal of the turn was decided on (see _turn_way); 0 none
    _hold: float | None = None  # the course a plan holds until the way back is clear (see _holds)
    # Given one, plans are submitted to it and the track course is held until the plan is ready.
    executor: Executor | None = None
    _pending: Future[tuple[int, float, Prediction] | None] | None = None
    _replanning: Future[tuple[int, float, Prediction] | None] | None = None
    _planned_s: float = 0.0
    # The range each track was first reported at (see AvoidanceParams.late_within_db), for the
    # tracks reported now: a track id is never reused, so one gone is dropped for good.
    _first_seen: dict[int, float] = field(default_factory=dict)

    def reset(self) -> None:
        self._pending = None  # a plan under way is for a situation that is gone
        self._replanning = None
        self._escaping = False
        self._way = 0
        self._hold = None
        self.phase = Phase.TRACK
        self.prediction = None
        self._threats = ()

    # ---- entry point ------------------------------------------------------------------------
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
        p = self.params
        if not p.enabled or p.method == "none":
            if self.phase != Phase.TRACK:
                self.reset()
            return Command(speed_mps, desired_rad, None, Phase.TRACK)
        threats = [replace(t, d_b_m=t.d_b_m + p.margin_m) for t in threats]
        self._first_seen = {
            t.track_id: self._first_seen.get(t.track_id, t.encounter.distance_m) for t in threats
        }
        if p.method == "constrained":
            return self._constrained(now_s, own, desired_rad, speed_mps, goal, cross_track_m, threats)
        if p.method == "fixed30":
            return self._fixed(own, desired_rad, speed_mps, threats)
        return self._paper(now_s, own, desired_rad, speed_mps, cross_track_m, threats)

    def _threatened(self, desired_rad: float, speed_mps: float, threats: list[Threat]) -> list[int]:
        step = math.radians(self.params.course_step_deg)
        _, _, forbidding = admissible(_grid(desired_rad, step), speed_mps, threats, self.params.horizon_s)
        return forbidding

    def _set_phase(self, phase: Phase, why: str) -> None:
        if phase != self.phase:
            self.phase = phase
            self.events.append(f"Avoidance {phase.value}: {why}")

    # ---- constrained: lead-compensated boundary following and a time-optimal return ------------
    def _plan(
        self,
        own: OwnMotion,
        desired_rad: float,
        speed_mps: float,
        goal: tuple[float, float],
        threats: list[Threat],
    ) -> tuple[int, float, Prediction] | None:
        """(side, speed, prediction) of the manoeuvre to make, or None when no course keeps D_b."""
        scored = self._scored_plan(own, desired_rad, speed_mps, goal, threats)
        return None if scored is None else scored[1]

    def _scored_plan(
        self,
        own: OwnMotion,
        desired_rad: float,
        speed_mps: float,
        goal: tuple[float, float],
        threats: list[Threat],
    ) -> tuple[tuple[float, bool, float, float], tuple[int, float, Prediction]] | None:
        p = self.params
        step = math.radians(p.course_step_deg)
        courses = _grid(desired_rad, step)
        centre = len(courses) // 2
        speeds = [speed_mps]
        if p.speed_control:
            speeds += [speed_mps * f for f in (0.5, 0.0)]
        best: Scored | None = None
        moving = any(t.encounter.speed_mps > 0.05 for t in threats)
        # Only contacts that forbid some course now can shape the manoeuvre: roll out with those.
        relevant: list[Threat] = []
        admissible(courses, speed_mps, threats, p.horizon_s, relevant)
        threats = relevant or threats
        # The configured side first; the other side only when no course at all passes on it (a
        # head-on contact has no "astern" worth the name), or when none of its manoeuvres ends. A
        # side that is merely predicted short of D_b is kept: late detections make those
        # predictions poor, and swapping to cross ahead of a contact is the worst way to be wrong.
        candidates = [(s, side, sided) for sided in (True, False) for s in speeds for side in (1, -1)]
        for s, side, sided_pass in candidates:
            if not sided_pass and best is not None and best[0][1] is False:
                break  # the configured side has a manoeuvre that ends: keep to it
            if s == 0.0 and side == -1:
                continue  # stopped, the side does not matter
            ok, astern, _ = admissible(courses, s, threats, p.horizon_s)
            i = follow_boundary(ok, centre, side) if ok[centre] else _first(ok, centre, side)
            if i is None and s == 0.0 and best is not None:
                # Stopping needs no course: weighed against a manoeuvre found (one that may never
                # end); with none at all, the escape below does better, re-planned every cycle.
                i = centre
            if i is None:
                continue
            if _off_side(p.passing, sided_pass and moving, i, centre, astern):
                continue
            # A plan that keeps every D_b is only beaten on time loss: a candidate that cannot come
            # in under it is not rolled out to the end (its score is then worse on the 'never ends' key).
            bound = best[0][3] if best is not None and best[0][:3] == (0.0, False, 0.0) else math.inf
            loss, cpas, turned = rollout(
                own,
                goal,
                threats,
                p,
                self.limits,
                speed_mps,
                s,
                side if i != centre else 1,
                give_up_loss_s=bound,
            )
            # Safety first: the predicted shortfall below D_b itself; then whether the manoeuvre ever
            # ends (running alongside a contact as fast as we are keeps every inflated circle and
            # never passes it: the contact drops out of the sonar's sector and the return meets it
            # unseen); then the shortfall below the circles inflated by the estimates' uncertainty;
            # then the time loss.
            score = self._score(loss, cpas, threats)
            if best is None or score < best[0]:
                pr = Prediction(round(loss, 2), cpas, round(turned, 1), s, _side_name(i, centre, side))
                best = (score, side, s, pr)
        if best is None:
            return None
        # Only for a plan short of the uninflated D_b or one that never ends. Tried wherever the
        # inflated circles are not kept (a young track's, mostly), the holds turned away from more
        # contacts: the sonar's sector lost them, and the return crossed their paths unseen (in
        # `ukwial campaign --runs 1000`, seed 811 met its contact at 9 m of 31 so; time loss p99 went
        # from 201 to 318 s).
        if (best[0][0] > 0 or best[0][1]) and moving:
            best = self._holds(own, goal, speed_mps, threats, best)
        short = best[0][0] > 0 or best[0][2] > 0
        if short and moving and p.speed_control and p.sprint_speed_mps > speed_mps:
            best = self._sprints(own, desired_rad, goal, speed_mps, threats, best)
        return best[0], (best[1], best[2], best[3])

    def _sprints(
        self,
        own: OwnMotion,
        desired_rad: float,
        goal: tuple[float, float],
        speed_mps: float,
        threats: list[Threat],
        best: Scored,
    ) -> Scored:
        """When no plan at cruise keeps the (inflated) circles: the circles' edge either way at the
        sprint speed, until the way back is clear; the best of those and ``best``. Speed is the
        paper's other control, and the one left to contacts confirmed late. On the configured side
        only, unless even the uninflated D_b is predicted short: a young track's inflated circle is
        often not kept astern at cruise, and sprinting ahead of it then turned the SITL's P2 over
        vcan0 (contact confirmed at 90 m) into a 100 deg turn ahead of the contact losing 110 s.
        Campaign seeds 635 (two contacts, a young track's circle 10 m short at cruise: astern, as
        configured) and 803 (five contacts, 1.7 m short of D_b itself: the other side) are the
        cases it is for. A contact first reported late (``late_within_db``) frees the side too:
        tracked P2 seeds 11 and 17, confirmed at 62 m, kept 45 and 49 m fleeing astern, and 56 m
        sprinting ahead."""
        p = self.params
        step = math.radians(p.course_step_deg)
        courses = _grid(desired_rad, step)
        centre = len(courses) // 2
        ok, astern, _ = admissible(courses, p.sprint_speed_mps, threats, p.horizon_s)
        # The configured side only, unless even the uninflated D_b is predicted short, or a contact
        # was first reported late.
        late = any(
            self._first_seen.get(t.track_id, math.inf) < p.late_within_db * p.safe_distance_m for t in threats
        )
        sided = best[0][0] <= 0 and not late
        for side in (1, -1):
            i = follow_boundary(ok, centre, side) if ok[centre] else _first(ok, centre, side)
            if i is None:
                continue
            if _off_side(p.passing, sided, i, centre, astern):
                continue
            loss, cpas, turned = rollout(
                own, goal, threats, p, self.limits, speed_mps, p.sprint_speed_mps, side if i != centre else 1
            )
            score = self._score(loss, cpas, threats)
            if score < best[0]:
                name = _side_name(i, centre, side)
                pr = Prediction(round(loss, 2), cpas, round(turned, 1), p.sprint_speed_mps, name)
                best = (score, side, p.sprint_speed_mps, pr)
        return best

    def _holds(
        self,
        own: OwnMotion,
        goal: tuple[float, float],
        speed_mps: float,
        threats: list[Threat],
        best: Scored,
    ) -> Scored:
        """When following the circles' edge falls short (below D_b, or never ends): the manoeuvres that
        turn to a course and hold it until the way back is clear, every ``HOLD_STEP`` around from the
        heading, at cruise; the best of those and ``best``. The edge keeps the vehicle as near the goal's
        course as the circles allow, and so alongside a contact as fast as we are for as long as it
        is there (campaign seed 429: 180 s on 096 at 51 m, the contact astern out of the sonar's
        sector, until its track was forgotten and the return crossed its path). Turning further away
        lets it draw ahead and the return pass astern of it."""
        p = self.params
        step = math.radians(p.course_step_deg)
        courses = _grid(own.heading_rad, step)
        ok, _, _ = admissible(courses, speed_mps, threats, p.horizon_s)
        for k in range(-round(math.pi / HOLD_STEP) + 1, round(math.pi / HOLD_STEP) + 1):
            i = _index(courses, own.heading_rad + k * HOLD_STEP, step)
            if not ok[i]:
                continue
            hold = float(courses[i])
            side = 1 if k >= 0 else -1
            bound = best[0][3] if best[0][:3] == (0.0, False, 0.0) else math.inf
            loss, cpas, turned = rollout(
                own,
                goal,
                threats,
                p,
                self.limits,
                speed_mps,
                speed_mps,
                side,
                give_up_loss_s=bound,
                held_rad=hold,
                hold=True,
            )
            score = self._score(loss, cpas, threats)
            if score < best[0]:
                name = "starboard" if wrap(hold - own.heading_rad) >= 0 else "port"
                pr = Prediction(round(loss, 2), cpas, round(turned, 1), speed_mps, name, hold)
                best = (score, side, speed_mps, pr)
        return best

    def _score(
        self, loss: float, cpas: dict[int, float], threats: list[Threat]
    ) -> tuple[float, bool, float, float]:
        p = self.params
        # No threats left (the last one deleted mid-manoeuvre) is no shortfall, not an empty max().
        nominal = max([0.0, *(p.safe_distance_m - 0.5 - cpas[t.track_id] for t in threats)])
        deficit = max([0.0, *(t.d_b_m - p.margin_m - 0.5 - cpas[t.track_id] for t in threats)])
        endless = not loss <= p.endless_loss_s  # inf and nan included
        return (round(nominal, 1), endless, round(deficit, 1), min(loss, 1e6))

    def _replan(
        self,
        own: OwnMotion,
        speed_mps: float,
        goal: tuple[float, float],
        going: tuple[int, float, float | None],
        threats: list[Threat],
        returning: bool = False,
        fresh: bool = False,
    ) -> tuple[int, float, Prediction] | None:
        """Mid-manoeuvre: the plan again from here, taken only when it is safer than going on with
        the side and speed chosen (less predicted shortfall below D_b, or a manoeuvre that ends where
        the present one runs alongside a contact for ever). Time loss alone never swaps a side: the
        estimates of a young track move, and flapping between sides is the worst of both. ``going``:
        the (side, speed, course held or None) under way; passed in, as the plan may run on a worker
        thread."""
        goal_course = math.atan2(goal[1] - own.east_m, goal[0] - own.north_m)
        relevant: list[Threat] = []
        admissible(
            _grid(goal_course, math.radians(self.params.course_step_deg)),
            speed_mps,
            threats,
            self.params.horizon_s,
            relevant,
        )
        if not relevant:
            return None
        side, speed, hold = going
        loss, cpas, _ = rollout(
            own,
            goal,
            relevant,
            self.params,
            self.limits,
            speed_mps,
            speed,
            side,
            held_rad=hold,
            hold=hold is not None,
        )
        going_on = self._score(loss, cpas, relevant)
        scored = self._scored_plan(own, goal_course, speed_mps, goal, threats)
        # In the return only a shortfall below D_b counts: running alongside a contact near the track's
        # direction, which the rollout cannot see ending, costs little, and the estimates it rests on
        # are old (the contact is often out of the sector by then). Unless one abaft the beam keeps
        # pace: a return that runs on beside it does not see it again, its track is forgotten as it
        # coasts, and the way back then crosses its path (campaign seed 243: 170 s on 112 beside a
        # contact at our speed, astern, then back across it at 11 m of 24). Then a plan that ends
        # is taken. One we draw away from (range opening by 0.1 m/s or more) is left behind.
        # For a new contact every key counts, time loss included: it is a new encounter, and going on
        # with the side under way is one candidate among the others.
        behind = any(
            abs(wrap(t.encounter.bearing_rad - own.heading_rad)) > math.pi / 2
            and _range_rate(t, own.heading_rad, own.speed_mps) < 0.1
            for t in relevant
        )
        keys = 4 if fresh else (2 if behind else 1) if returning else 2
        if scored is None or scored[0][:keys] >= going_on[:keys]:
            return None
        return scored[1]

    def _constrained(
        self,
        now_s: float,
        own: OwnMotion,
        desired_rad: float,
        speed_mps: float,
        goal: tuple[float, float],
        cross_track_m: float,
        threats: list[Threat],
    ) -> Command:
        p = self.params
        step = math.radians(p.course_step_deg)
        started = self.phase == Phase.TRACK  # a manoeuvre starts this cycle (or none is needed)
        if started:
            self._replanning = None  # one still running is for the manoeuvre before
            forbidding = self._threatened(desired_rad, speed_mps, threats)
            if not forbidding:
                self._pending = None
                return Command(speed_mps, desired_rad, None, Phase.TRACK)
            if self.executor is None:
                plan = self._plan(own, desired_rad, speed_mps, goal, threats)
            else:
                if self._pending is None:
                    self._pending = self.executor.submit(
                        self._plan, own, desired_rad, speed_mps, goal, threats
                    )
                if not self._pending.done():
                    return Command(speed_mps, desired_rad, None, Phase.TRACK)
                plan, self._pending = self._pending.result(), None
            if plan is None:
                self._goal, self._threats, self._held = goal, tuple(forbidding), desired_rad
                # Out of the escape the manoeuvre goes on at cruise: a held speed of zero would leave a
                # vehicle that stopped behind a slow contact waiting for ever.
                self._side, self._speed, self._hold = 1, speed_mps, None
                self._planned_s = now_s - p.replan_s  # out of the escape, a plan is sought at once
                return self._escape(own, desired_rad, speed_mps, threats)
            self._take(plan, desired_rad)
            self._goal, self._threats = goal, tuple(forbidding)
            self._planned_s = now_s
            pr = self.prediction
            # STATUSTEXT carries 50 characters: the manoeuvre, then what it is predicted to give.
            self._set_phase(Phase.TURN, f"{pr.side} {pr.heading_change_deg:.0f} deg, {pr.speed_mps:.1f} m/s")
            self._announce_hold()
            worst = min(
                pr.cpa_m.items(), key=lambda kv: kv[1] - next(t.d_b_m for t in threats if t.track_id == kv[0])
            )
            self.events.append(
                f"Predicted CPA {worst[1]:.0f} m (contact {worst[0]}), loss {min(pr.time_loss_s, 9999):.0f} s"
            )
        goal_course = math.atan2(self._goal[1] - own.east_m, self._goal[0] - own.north_m)
        courses = _grid(goal_course, step)
        centre = len(courses) // 2
        ok_cruise, _, forbidding = admissible(courses, speed_mps, threats, p.horizon_s)
        if not started:
            # The return too: contacts of a group that close in while the vehicle follows the
            # circles' edge back can meet it inside D_b (see _replan for what a return swaps on).
            # A contact that forbids the way back and was not planned for is a new encounter: it is
            # planned for at once, on time loss as well (held to the side under way, the edge of
            # its circle can lead the vehicle to flee ahead of a faster contact, for ever). With a
            # plan already under way on the worker, after that one.
            new = any(i not in self._threats for i in forbidding)
            fresh = new and p.replan_s > 0 and self._replanning is None
            self._maybe_replan(now_s, own, speed_mps, threats, fresh)
            if fresh:
                self._threats = tuple(dict.fromkeys(self._threats + tuple(forbidding)))
        speed = self._speed
        if ok_cruise[centre]:
            speed = speed_mps
        elif (
            speed < speed_mps
            and ok_cruise.any()
            and all(_range_rate(t, own.heading_rad, speed) > 0 for t in threats)
        ):
            # Slowed or stopped for contacts that now draw away (one slower than us on our track, say):
            # on again at cruise, around them, rather than waiting behind them for ever.
            speed = self._speed = speed_mps
        ok = ok_cruise if speed == speed_mps else admissible(courses, speed, threats, p.horizon_s)[0]
        if not ok.any():
            if speed == 0.0 and self._stopped_keeps_d_b(threats):
                # The plan was to stop and let the contacts by: no course keeps the inflated circles
                # stopped, and the rollout that chose this plan waits, heading held, until they draw
                # away. Escaping at cruise instead (the straight run that keeps the CPA largest) is
                # another manoeuvre, the plan's prediction no longer holds, and it can run alongside
                # a contact for minutes.
                self._held = own.heading_rad
                return Command(0.0, own.heading_rad, None, self.phase, self._threats, self.prediction)
            return self._escape(own, goal_course, speed_mps, threats)
        clear = bool(ok_cruise[centre])
        if clear:
            self._hold = None  # as the rollout: once the way back is clear, the edge again
        if self.phase == Phase.RETURN and clear:
            # Straight back to the goal, as the rollout that chose the plan goes: held to the courses
            # reachable without turning through a forbidden one, a return can run for minutes
            # beside a contact whose circle lies between its course and the goal's.
            i = centre
        else:
            h = _index(courses, self._held, step)
            i = h if self._hold is not None and ok[h] else follow_boundary(ok, h, self._side)
        assert i is not None
        self._escaping = False
        held, self._held = self._held, float(courses[i])
        course = self._turn_way(own, held, self._held, speed_mps, speed, threats)
        opening = all(
            _range_rate(t, own.heading_rad, own.speed_mps) > 0 for t in threats if t.track_id in self._threats
        )
        if self.phase == Phase.TURN and abs(wrap(own.heading_rad - self._held)) < math.radians(3.0):
            self._set_phase(Phase.CLOSING, f"parallel closing on course {math.degrees(self._held) % 360:.0f}")
        # Passed: the range of every contact that started the manoeuvre opens, or the way back to the
        # track is admissible at cruise. The manoeuvre ends only on the track with that way clear, so
        # a slowed-down or stopped vehicle does not flap between plans.
        if self.phase in (Phase.TURN, Phase.CLOSING) and (opening or clear):
            self._set_phase(Phase.RETURN, "contacts passed, back to the track")
        at_goal = math.hypot(self._goal[0] - own.north_m, self._goal[1] - own.east_m) < 3.0
        if self.phase == Phase.RETURN and clear and i == centre and (abs(cross_track_m) < 1.0 or at_goal):
            # Back on the track; guidance takes over (and any new threat starts a new plan).
            self._set_phase(Phase.TRACK, "back on the track")
            return Command(speed_mps, desired_rad, None, Phase.TRACK)
        return Command(speed, course, None, self.phase, self._threats, self.prediction)

    def _turn_way(
        self,
        own: OwnMotion,
        held_rad: float,
        course_rad: float,
        cruise_mps: float,
        speed_mps: float,
        threats: list[Threat],
    ) -> float:
        """The heading to command for ``course_rad``, found from ``held_rad``. The course is found along
        the circles' edge from the course held, not from the heading, and mid-turn the two part: a miss
        or a new estimate can move the edge sought across the arc of forbidden courses, more than a
        right angle behind the turn under way. The heading controller would reverse the turn the
        short way. That can sweep the bow back through the contact (tracked P2, seed 12: turning to
        starboard through 78 deg for 147, a missed sweep grew the circle past 147, the edge sought
        became 267 deg, and the turn back to port through north passed at 43 m of 50), or be the
        quicker way out (seed 17: from 15 deg, to port and alongside the contact on 269, where the
        starboard way round is 254 deg). So both are rolled out from the course held, once per
        reversal, and the safer taken (``_score``); a tie reverses, as the controller would."""
        turn = wrap(course_rad - own.heading_rad)
        r = own.yaw_rate_radps
        if abs(turn) <= math.pi / 2 or r * turn >= 0 or abs(r) < 0.5 * self.limits.yaw_rate_radps:
            self._way = 0
            return course_rad
        way = 1 if r > 0 else -1
        if self._way == 0:
            p = self.params
            args = (own, self._goal, threats, p, self.limits, cruise_mps, speed_mps, self._side)
            hold = self._hold is not None
            reverse = rollout(*args, held_rad=held_rad, hold=hold)
            go_on = rollout(*args, way=way, held_rad=held_rad, hold=hold)
            keep = self._score(go_on[0], go_on[1], threats) < self._score(reverse[0], reverse[1], threats)
            self._way = way if keep else -way
        if self._way == way:
            return wrap(own.heading_rad + way * math.radians(170.0))
        return course_rad

    def _maybe_replan(
        self, now_s: float, own: OwnMotion, speed_mps: float, threats: list[Threat], fresh: bool = False
    ) -> None:
        """Every ``replan_s`` of a manoeuvre (a sonar sweep or so: the estimates move, a contact
        turns, another one appears), the plan again from where the vehicle is; see ``_replan``.
        ``fresh``: a new contact forbids the way back, so a plan is made now, whatever the timer."""
        if self._replanning is None:
            due = self.params.replan_s > 0 and now_s - self._planned_s >= self.params.replan_s
            if not (due or fresh):
                return
            self._planned_s = now_s
            going = (self._side, self._speed, self._hold)
            returning = self.phase == Phase.RETURN
            if self.executor is not None:
                self._replanning = self.executor.submit(
                    self._replan, own, speed_mps, self._goal, going, threats, returning, fresh
                )
                return
            plan = self._replan(own, speed_mps, self._goal, going, threats, returning, fresh)
        elif self._replanning.done():
            plan, self._replanning = self._replanning.result(), None
        else:
            return
        if plan is None:
            return
        # As a new plan starts: from the course back to the goal, the first admissible one on the
        # side chosen (what the rollout that chose it does), or the course it holds.
        self._take(plan, math.atan2(self._goal[1] - own.east_m, self._goal[0] - own.north_m))
        # The manoeuvre is passed when the contacts that shape the new plan draw away, as well.
        self._threats = tuple(
            dict.fromkeys(self._threats + tuple(self._threatened(self._held, speed_mps, threats)))
        )
        pr = self.prediction
        self.phase = Phase.TURN
        self.events.append(
            f"Avoidance re-plan: {pr.side} {pr.heading_change_deg:.0f} deg, {pr.speed_mps:.1f} m/s"
        )
        self._announce_hold()

    def _take(self, plan: tuple[int, float, Prediction], edge_from_rad: float) -> None:
        """The plan (side, speed, prediction) starts: the course it holds, or the circles' edge
        followed from ``edge_from_rad``."""
        self._side, self._speed, self.prediction = plan
        self._hold = self.prediction.hold_course_rad
        self._held = edge_from_rad if self._hold is None else self._hold

    def _announce_hold(self) -> None:
        if self._hold is not None:
            self.events.append(f"Avoidance holds course {math.degrees(self._hold) % 360:.0f} until clear")

    def _stopped_keeps_d_b(self, threats: list[Threat]) -> bool:
        """Whether, stopped, every contact's CPA stays at the uninflated D_b."""
        cpa, tcpa, _ = cpa_grids(threats, 0.0, np.zeros(1))
        dist = np.array([t.encounter.distance_m for t in threats])
        ahead = (tcpa[:, 0] > 0) & (tcpa[:, 0] < self.params.horizon_s)
        return bool((np.where(ahead, cpa[:, 0], dist) >= self.params.safe_distance_m).all())

    def _escape(self, own: OwnMotion, centre_rad: float, speed_mps: float, threats: list[Threat]) -> Command:
        courses = _grid(centre_rad, math.radians(self.params.course_step_deg))
        i, speed, margin = escape(courses, speed_mps, threats, self.params.horizon_s)
        course = float(courses[i]) if speed > 0 else own.heading_rad
        self._held = course
        if not self._escaping:
            # Announced once per episode (STATUSTEXT), not every cycle it persists.
            self._escaping = True
            how = "stop" if speed == 0 else f"course {math.degrees(course) % 360:.0f}"
            self._set_phase(Phase.CLOSING, f"no course keeps D_b: {how} ({margin:+.0f} m)")
        elif self.phase == Phase.TRACK:
            self.phase = Phase.CLOSING
        return Command(speed, course, None, self.phase, self._threats, self.prediction, True)

    # ---- the paper's bang-bang law ---------------------------------------------------------------
    def _delta(self, t: Threat, own: OwnMotion, course_rad: float) -> float:
        e = t.encounter
        if e.distance_m <= t.d_b_m:
            return 0.0
        ab = advanced_bearings(e, own.speed_mps, course_rad, t.d_b_m)
        return ab.n2_rate_radps if self._side_name == "astern" else ab.n1_rate_radps

    _side_name: str = "astern"

    def _paper(
        self,
        now_s: float,
        own: OwnMotion,
        desired_rad: float,
        speed_mps: float,
        cross_track_m: float,
        threats: list[Threat],
    ) -> Command:
        p, lim = self.params, self.limits
        by_id = {t.track_id: t for t in threats}
        if self.phase == Phase.TRACK:
            forbidding = self._threatened(desired_rad, speed_mps, threats)
            if not forbidding:
                return Command(speed_mps, desired_rad, None, Phase.TRACK)
            focus = min(forbidding, key=lambda i: by_id[i].encounter.distance_m)
            self._focus, self._threats = focus, tuple(forbidding)
            self._side_name = "ahead" if p.passing == "ahead" else "astern"
            delta = self._delta(by_id[focus], own, own.heading_rad)
            self._u = 1 if delta >= 0 else -1
            self._t0 = now_s
            self._hold_heading = None
            self.prediction = None
            rate = math.degrees(lim.yaw_rate_radps)
            self._set_phase(Phase.TURN, f"contact {focus}: u = {self._u:+d} at {rate:.0f} deg/s")
        t = by_id.get(self._focus)
        if self.phase == Phase.TURN:
            course = own.heading_rad
            if p.method == "paper_lead":
                r = own.yaw_rate_radps
                course = own.heading_rad + r * abs(r) / (2 * lim.yaw_accel_radps2)
            switched = t is None or math.copysign(1, self._delta(t, own, course)) != self._u
            if switched or abs(wrap(own.heading_rad - desired_rad)) > math.radians(90):
                self._tp = now_s
                self._hold_heading = course if p.method == "paper_lead" else None
                self._set_phase(Phase.CLOSING, f"t_p = {now_s - self._t0:.1f} s after t0: u = 0")
            else:
                return Command(speed_mps, None, self._u * lim.yaw_rate_radps, self.phase, self._threats)
        if self.phase == Phase.CLOSING:
            if self._hold_heading is None and now_s - self._tp > 2.0:
                self._hold_heading = own.heading_rad  # u = 0 has let the turn run out: keep that course
            if t is None or _range_rate(t, own.heading_rad, own.speed_mps) > 0:
                self._t_return_end = now_s + 2 * (self._tp - self._t0)
                self._return_cross_sign = math.copysign(1, cross_track_m)
                back = 2 * (self._tp - self._t0)
                self._set_phase(Phase.RETURN, f"contact passed: u = {-self._u:+d} for {back:.1f} s")
            elif self._hold_heading is None:
                return Command(speed_mps, None, 0.0, self.phase, self._threats)
            else:
                return Command(speed_mps, self._hold_heading, None, self.phase, self._threats)
        # RETURN: the opposite signal for twice the duration, then straight on until the track.
        if now_s < self._t_return_end:
            self._hold_heading = None
            return Command(speed_mps, None, -self._u * lim.yaw_rate_radps, self.phase, self._threats)
        if self._hold_heading is None:
            self._hold_heading = own.heading_rad
        if math.copysign(1, cross_track_m) != self._return_cross_sign or abs(cross_track_m) < 0.5:
            self._set_phase(Phase.TRACK, "back on the track")
            return Command(speed_mps, desired_rad, None, Phase.TRACK)
        return Command(speed_mps, self._hold_heading, None, self.phase, self._threats)

    # ---- baseline: a fixed 30 deg turn to starboard ------------------------------------------
    def _fixed(self, own: OwnMotion, desired_rad: float, speed_mps: float, threats: list[Threat]) -> Command:
        forbidding = self._threatened(desired_rad, speed_mps, threats)
        if self.phase == Phase.TRACK:
            if not forbidding:
                return Command(speed_mps, desired_rad, None, Phase.TRACK)
            self._threats = tuple(forbidding)
            self._held = wrap(desired_rad + math.radians(30.0))
            self._set_phase(Phase.CLOSING, "30 deg to starboard")
        by_id = {t.track_id: t for t in threats}
        opening = all(
            _range_rate(by_id[i], own.heading_rad, own.speed_mps) > 0 for i in self._threats if i in by_id
        )
        if not forbidding and opening:
            self._set_phase(Phase.TRACK, "clear: back to the track")
            return Command(speed_mps, desired_rad, None, Phase.TRACK)
        return Command(speed_mps, self._held, None, self.phase, self._threats)


def _side_name(i: int, centre: int, side: int) -> str:
    """The side a plan along the circles' edge turns to, as predictions report it."""
    return "none" if i == centre else ("starboard" if side > 0 else "port")


def _off_side(passing: str, sided: bool, i: int, centre: int, astern: np.ndarray) -> bool:
    """Whether course ``i`` passes on the side ``passing`` does not configure, when held to it
    (``sided``): keeping the track course (``centre``) and ``fastest`` pass on no side."""
    return sided and passing != "fastest" and i != centre and bool(astern[i]) != (passing == "astern")


def _first(ok: np.ndarray, centre: int, side: int) -> int | None:
    n = len(ok)
    for k in range(1, n):
        i = (centre + side * k) % n
        if ok[i]:
            return i
    return None


def _range_rate(t: Threat, heading_rad: float, speed_mps: float) -> float:
    """dD/dt of eq. (2) with the own vehicle on this heading at this speed (> 0: the range opens)."""
    e = t.encounter
    return e.speed_mps * math.cos(e.bearing_rad - e.course_rad) - speed_mps * math.cos(
        e.bearing_rad - heading_rad
    )
