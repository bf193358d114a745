"""Kinematic prediction of the constrained policy: what a candidate plan would cost and give."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from autopilot.avoidance.forbidden import blocked, course_grid, course_index, follow_boundary, opening
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Limits, OwnMotion, Threat
from estimation.angles import wrap


class Outcome(NamedTuple):
    time_loss_s: float  # against running straight to the goal at cruise; inf: never arrives
    cpa_m: dict[int, float]  # per track id
    turned_deg: float  # the largest heading change


def rollout(
    own: OwnMotion,
    goal: tuple[float, float],
    threats: list[Threat],
    *,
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
) -> Outcome:
    """Kinematic prediction of the constrained policy with a given side and manoeuvre speed: (time
    loss against running straight to ``goal`` at cruise, CPA per contact, largest heading change).
    Once even a straight run from where it has got to would lose more than ``give_up_loss_s`` (the
    loss of a plan already found that keeps every D_b), it stops and returns an infinite loss.
    ``way`` (+1 clockwise, -1): the turn under way goes on that way while the course sought lies more
    than a right angle the other way (see ``Constrained._turn_way``); 0, the short way throughout.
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
    vn_c = np.array([s[3] for s in start], dtype=float)[:, None]
    ve_c = np.array([s[4] for s in start], dtype=float)[:, None]
    d_b = np.array([t.d_b_m for t in threats], dtype=float)[:, None]
    speeds = [t.encounter.speed_mps for t in threats]
    headings = [t.encounter.course_rad for t in threats]
    h_s = params.horizon_s
    straight = math.hypot(goal[0] - n, goal[1] - e) / cruise_mps
    held = held_rad
    speed = speed_mps
    turned = 0.0
    t = 0.0
    while t < max_s:
        dn, de = goal[0] - n, goal[1] - e
        dist = math.hypot(dn, de)
        if dist < max(2.0, cruise_mps * dt_s):
            return Outcome(t + dist / cruise_mps - straight, cpa, math.degrees(turned))
        if t + dist / cruise_mps - straight > give_up_loss_s:
            return Outcome(math.inf, cpa, math.degrees(turned))
        goal_course = math.atan2(de, dn)
        if held is None and speed == cruise_mps and abs(wrap(goal_course - psi)) < 1e-9:
            rest = straight_rest(start, n, e, t, psi, goal, cruise_mps, dt_s, max_s, cpa)
            if rest is not None:
                return Outcome(rest - straight, cpa, math.degrees(turned))
        pn, pe, bearings = [], [], []
        for th, cn, ce, vn, ve in start:
            rn, re_ = cn + vn * t - n, ce + ve * t - e
            d = max(math.hypot(rn, re_), 1e-6)
            cpa[th.track_id] = min(cpa[th.track_id], d)
            b = math.atan2(re_, rn)
            pn.append(d * math.cos(b))
            pe.append(d * math.sin(b))
            bearings.append(b)
        rows = (np.array(pn, dtype=float)[:, None], np.array(pe, dtype=float)[:, None], vn_c, ve_c, d_b)
        courses = course_grid(goal_course, step)
        cos_c, sin_c = np.cos(courses), np.sin(courses)
        centre = len(courses) // 2
        # The goal's course alone first: the whole grid is wanted only when that course is forbidden.
        ahead = slice(centre, centre + 1)
        centre_ok = not blocked(*rows, cruise_mps, cos_c[ahead], sin_c[ahead], h_s).any()
        ok_cruise = None if centre_ok else ~blocked(*rows, cruise_mps, cos_c, sin_c, h_s).any(axis=0)
        if held is not None and centre_ok:
            held, speed, hold = None, cruise_mps, False  # clear: straight to the goal at cruise
        elif (
            speed < cruise_mps
            and (centre_ok or ok_cruise.any())
            and all(
                opening(b, spd, crs, psi, speed) > 0
                for b, spd, crs in zip(bearings, speeds, headings, strict=True)
            )
        ):
            speed = cruise_mps  # slowed for contacts that now draw away: on again, around them
        target = goal_course
        if held is not None or not centre_ok:
            if speed == cruise_mps and ok_cruise is not None:
                ok = ok_cruise
            else:
                ok = ~blocked(*rows, speed, cos_c, sin_c, h_s).any(axis=0)
            if held is None:
                held = goal_course
            h = course_index(courses, held, step)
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
    return Outcome(math.inf, cpa, math.degrees(turned))


def straight_rest(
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
