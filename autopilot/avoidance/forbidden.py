"""The forbidden set of courses and what is read off it.

For every threat the courses whose straight run at a speed brings it inside its circle within the
horizon are forbidden; their edges are where an advanced-bearing rate is zero. Grids are centred on a
course (index ``len // 2``) and run once round the circle at a fixed step.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.avoidance.types import Threat
from estimation.angles import wrap


def cpa_grids(
    threats: list[Threat], speed_mps: float, courses: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CPA, TCPA and 'passes astern' of every contact (rows) for every own course (columns) at one
    speed: eq. (2)'s straight runs, vectorised over contacts and courses at once."""
    pn, pe, vn, ve = contact_rows(threats)
    cpa, tcpa, rn, re_ = cpa_rows(pn, pe, vn, ve, speed_mps, np.cos(courses), np.sin(courses))
    # We pass astern when, at CPA, we are behind the contact: (own - contact) . v_j < 0.
    astern = rn * vn + re_ * ve > 0.0
    return cpa, tcpa, astern


def contact_rows(threats: list[Threat]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Relative position and velocity (north, east) of each contact as column vectors."""
    enc = [t.encounter for t in threats]
    rows = [
        [e.distance_m * math.cos(e.bearing_rad) for e in enc],
        [e.distance_m * math.sin(e.bearing_rad) for e in enc],
        [e.speed_mps * math.cos(e.course_rad) for e in enc],
        [e.speed_mps * math.sin(e.course_rad) for e in enc],
    ]
    pn, pe, vn, ve = (np.array(r, dtype=float)[:, None] for r in rows)
    return pn, pe, vn, ve


def cpa_rows(
    pn: np.ndarray,
    pe: np.ndarray,
    vn: np.ndarray,
    ve: np.ndarray,
    speed_mps: float,
    cos_c: np.ndarray,
    sin_c: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CPA, TCPA and the contact's offset at CPA (north, east) for contacts as column vectors and own
    courses given by their cosines and sines: the kernel the rollouts call hundreds of times a plan."""
    wn, we, tcpa = _approach(pn, pe, vn, ve, speed_mps, cos_c, sin_c)
    ahead = np.maximum(tcpa, 0.0)
    rn, re_ = pn + wn * ahead, pe + we * ahead  # contact minus own at CPA
    return np.hypot(rn, re_), tcpa, rn, re_


def _approach(
    pn: np.ndarray,
    pe: np.ndarray,
    vn: np.ndarray,
    ve: np.ndarray,
    speed_mps: float,
    cos_c: np.ndarray,
    sin_c: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The contact's velocity relative to us (north, east) and its time to CPA, per contact and course."""
    wn = vn - speed_mps * cos_c
    we = ve - speed_mps * sin_c
    w2 = np.maximum(wn * wn + we * we, 1e-12)
    return wn, we, -(wn * pn + we * pe) / w2


def blocked(
    pn: np.ndarray,
    pe: np.ndarray,
    vn: np.ndarray,
    ve: np.ndarray,
    d_b: np.ndarray,
    speed_mps: float,
    cos_c: np.ndarray,
    sin_c: np.ndarray,
    horizon_s: float,
) -> np.ndarray:
    """Which courses (columns) bring which contact (rows) inside its circle ``d_b`` (a column)
    within the horizon: ``admissible``'s test without its bookkeeping, and the same bits."""
    wn, we, tcpa = _approach(pn, pe, vn, ve, speed_mps, cos_c, sin_c)
    # Where TCPA > 0 (the only courses that can be blocked) it is cpa_rows' time to CPA itself.
    rn, re_ = pn + wn * tcpa, pe + we * tcpa
    q = rn * rn + re_ * re_
    # Squares decide away from the circle; within a hair of it, hypot as cpa_rows has it.
    d2 = d_b * d_b
    inside = q < d2 * (1.0 - 1e-9)
    maybe = q < d2 * (1.0 + 1e-9)
    if np.count_nonzero(maybe) != np.count_nonzero(inside):
        inside = np.hypot(rn, re_) < d_b
    return inside & (tcpa > 0) & (tcpa < horizon_s)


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


def course_grid(centre_rad: float, step_rad: float) -> np.ndarray:
    return centre_rad + np.arange(-math.pi, math.pi, step_rad)


def course_index(courses: np.ndarray, course_rad: float, step_rad: float) -> int:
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


def first_admissible(ok: np.ndarray, centre: int, side: int) -> int | None:
    """The first admissible course from the grid's centre, going ``side`` (+1 clockwise) round."""
    n = len(ok)
    for k in range(1, n):
        i = (centre + side * k) % n
        if ok[i]:
            return i
    return None


def range_rate(t: Threat, heading_rad: float, speed_mps: float) -> float:
    """dD/dt of eq. (2) with the own vehicle on this heading at this speed (> 0: the range opens)."""
    e = t.encounter
    return opening(e.bearing_rad, e.speed_mps, e.course_rad, heading_rad, speed_mps)


def opening(
    bearing_rad: float, speed_mps: float, course_rad: float, heading_rad: float, own_mps: float
) -> float:
    """``range_rate`` from its numbers: a contact at this bearing on this course and speed."""
    return speed_mps * math.cos(bearing_rad - course_rad) - own_mps * math.cos(bearing_rad - heading_rad)
