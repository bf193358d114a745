"""What the sensor allowed: for one encounter, from the truth, the earliest a contact could have been
confirmed, the largest CPA any manoeuvre from then could reach, and the least time lost keeping D_b.

Confirmation: the sonar's schedule is replayed along the undisturbed track (the sector on the bow
until the contact has been looked at, then turned to it as far as the bow allows, as the watch
steering turns it to a tentative track); each sweep whose beam passes the contact inside
the sonar's range is a look, and the contact counts as confirmed at the end of the sweep by which
``hits`` detections are more likely than not at the draw's detection probability (``hits`` is the
tracker's ``threat_min_hits``: a threat confirms on its third detection at the soonest).

Manoeuvres, from the earliest confirmation of the contacts that threaten: turn at the yaw-rate limit
to a course off the track (every 10 deg), run at a speed (stopped, half cruise, cruise or the top
speed) for a time (0-300 s every 20 s, or for ever), then head for the track's end at cruise. The
largest CPA is the best of these, the least time loss the fastest of those at or below cruise that
keep D_b. A family
of manoeuvres is a lower bound on what any manoeuvre could do; against contacts on straight runs it
holds the optimum's shape (turn, hold, return), and ``ukwial.lab.optimal`` refines one when asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import binom

from sitl.contacts import ContactSpec, contact_state
from sitl.scenario import Scenario
from ukwial.lab.encounter import SyntheticSonar

DT_S = 2.0
COURSES_DEG = np.arange(-150.0, 151.0, 10.0)
HOLDS_S = np.append(np.arange(0.0, 301.0, 20.0), np.inf)


@dataclass(frozen=True)
class Limits:
    yaw_rate_radps: float = math.radians(10.0)
    accel_mps2: float = 0.25
    top_speed_mps: float = 1.5


@dataclass(frozen=True)
class Oracle:
    confirm_s: dict[int, float | None]  # per contact: the earliest confirmation (None: never seen)
    threats: tuple[int, ...]  # contacts whose undisturbed CPA is inside D_b
    start_s: float | None  # the earliest confirmation of a threat: when the manoeuvre may begin
    largest_cpa_m: float  # over the family, from start_s
    min_time_loss_s: float | None  # keeping D_b; None: no manoeuvre of the family keeps it
    latest_start_s: dict[int, float | None]  # per threat: the latest start that still keeps D_b

    @property
    def feasible(self) -> bool:
        return self.min_time_loss_s is not None

    def row(self) -> dict[str, object]:
        def r(v: float | None) -> float | None:
            return None if v is None or not math.isfinite(v) else round(v, 2)

        return {
            "feasible": self.feasible,
            "start_s": r(self.start_s),
            "largest_cpa_m": r(self.largest_cpa_m),
            "min_time_loss_s": r(self.min_time_loss_s),
            "confirm_s": {str(k): r(v) for k, v in self.confirm_s.items()},
            "latest_start_s": {str(k): r(v) for k, v in self.latest_start_s.items()},
            "threats": list(self.threats),
        }


def _positions(specs: list[ContactSpec], times: np.ndarray) -> np.ndarray:
    """(contacts, times, 2) truth positions."""
    out = np.zeros((len(specs), len(times), 2))
    for i, c in enumerate(specs):
        if not c.manoeuvres:
            v = c.speed_mps * np.array(
                [math.cos(math.radians(c.course_deg)), math.sin(math.radians(c.course_deg))]
            )
            out[i] = np.array([c.north_m, c.east_m]) + times[:, None] * v
            continue
        for k, t in enumerate(times):
            s = contact_state(c, float(t))
            out[i, k] = (s.north_m, s.east_m)
    return out


def confirmation_times(
    specs: list[ContactSpec], own_mps: float, sonar: SyntheticSonar, hits: int, horizon_s: float
) -> dict[int, float | None]:
    """Per contact, the end of the sweep by which ``hits`` detections are more likely than not."""
    sweeps = sonar.sweeps
    looks = {c.id: 0 for c in specs}
    out: dict[int, float | None] = {c.id: None for c in specs}
    reach = sonar.half_sector_rad - math.radians(5.0)  # the watch keeps the bow in the sector
    start, index = 0.0, 0
    while start < horizon_s and any(v is None for v in out.values()):
        for c in specs:
            if out[c.id] is not None:
                continue
            # Where the beam meets the contact: its bearing at the sweep's middle is near enough.
            s = contact_state(c, start + sonar.period_s / 2)
            bearing = math.atan2(s.east_m, s.north_m - own_mps * (start + sonar.period_s / 2))
            # Once looked at, the sectors turn to the contact as far as the bow allows.
            centre = max(-reach, min(reach, bearing)) if looks[c.id] else 0.0
            plan = sweeps.next_sweep(index, centre, sonar.half_sector_rad)
            length = sonar.sweep_s(plan)
            s = contact_state(c, start + length / 2)
            dn, de = s.north_m - own_mps * (start + length / 2), s.east_m
            off = math.remainder(math.atan2(de, dn) - plan.centre_rad, 2 * math.pi)
            if abs(off) > plan.half_rad:
                continue
            t = start + (off + plan.half_rad) / (2 * plan.half_rad) * length
            s = contact_state(c, t)
            if math.hypot(s.north_m - own_mps * t, s.east_m) > sonar.max_range_m:
                continue
            looks[c.id] += 1
            if binom.sf(hits - 1, looks[c.id], sonar.p_detect) >= 0.5:
                out[c.id] = start + length
        start += sonar.sweep_s(sweeps.next_sweep(index, 0.0, sonar.half_sector_rad))
        index += 1
    return out


def manoeuvres(
    specs: list[ContactSpec],
    own_mps: float,
    start_s: float,
    track_m: float,
    limits: Limits,
    holds_s: np.ndarray = HOLDS_S,
    until_s: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every manoeuvre of the family from ``start_s`` on the track, to ``until_s`` (the track's end
    at the latest): the smallest distance to any contact from t = 0, the time lost reaching the
    track's end (inf if it does not), and the speed it ran at."""
    speeds = np.array(sorted({0.0, 0.5 * own_mps, own_mps, max(own_mps, limits.top_speed_mps)}))
    course, speed, hold = (
        a.ravel() for a in np.meshgrid(np.radians(COURSES_DEG), speeds, holds_s, indexing="ij")
    )
    n_traj = len(course)
    horizon = start_s + 2.0 * track_m / own_mps + 400.0
    if until_s is not None:
        horizon = min(horizon, until_s)
    times = np.arange(0.0, horizon + DT_S, DT_S)
    truth = _positions(specs, times)  # (C, T, 2)
    k0 = round(start_s / DT_S)
    # Before the start, on the track at cruise.
    pre_n = own_mps * times[: k0 + 1]
    pre = np.hypot(truth[:, : k0 + 1, 0] - pre_n, truth[:, : k0 + 1, 1]).min() if specs else math.inf
    n = np.full(n_traj, own_mps * times[k0])
    e = np.zeros(n_traj)
    psi = np.zeros(n_traj)
    v = np.full(n_traj, own_mps)
    closest = np.full(n_traj, pre)
    arrived = np.full(n_traj, np.inf)
    rate, acc = limits.yaw_rate_radps * DT_S, limits.accel_mps2 * DT_S
    for k in range(k0 + 1, len(times)):
        tau = times[k] - times[k0]
        holding = tau <= hold
        going = np.isinf(arrived)
        want_psi = np.where(holding, course, np.arctan2(-e, track_m - n))
        want_v = np.where(holding, speed, own_mps)
        psi += np.clip(np.remainder(want_psi - psi + np.pi, 2 * np.pi) - np.pi, -rate, rate) * going
        v += np.clip(want_v - v, -acc, acc) * going
        n += v * np.cos(psi) * DT_S * going
        e += v * np.sin(psi) * DT_S * going
        if specs:
            d = np.hypot(truth[:, k, 0, None] - n, truth[:, k, 1, None] - e).min(axis=0)
            closest = np.minimum(closest, np.where(going, d, np.inf))
        done = going & ~holding & (np.hypot(track_m - n, e) < 2.0)
        arrived[done] = times[k]
        if not going.any():
            break
    return closest, arrived - track_m / own_mps, speed


def latest_start(
    specs: list[ContactSpec], own_mps: float, d_b: float, track_m: float, limits: Limits, until_s: float
) -> float | None:
    """The latest start from which some manoeuvre held for ever keeps D_b (bisection, to 4 s), the
    contact's undisturbed CPA at ``until_s``."""
    forever = np.array([np.inf])

    def keeps(t: float) -> bool:
        closest = manoeuvres(specs, own_mps, t, track_m, limits, forever, until_s + 120.0)[0]
        return bool((closest >= d_b).any())

    lo, hi = 0.0, max(0.0, until_s)
    if not keeps(lo):
        return None
    if keeps(hi):
        return hi
    while hi - lo > 4.0:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if keeps(mid) else (lo, mid)
    return lo


def undisturbed_cpa(spec: ContactSpec, own_mps: float, horizon_s: float) -> tuple[float, float]:
    """(CPA, its time) with us on the track at cruise."""
    times = np.arange(0.0, horizon_s, DT_S)
    p = _positions([spec], times)[0]
    d = np.hypot(p[:, 0] - own_mps * times, p[:, 1])
    k = int(np.argmin(d))
    return float(d[k]), float(times[k])


def first_leg_frame(scenario: Scenario) -> tuple[list[ContactSpec], float]:
    """The contacts in the frame of the scenario's first leg (the start at the origin, the leg
    north) and the leg's length: the oracle judges an encounter on a straight leg."""
    v = scenario.vehicle
    n1, e1 = scenario.track.points[0]
    leg = math.atan2(e1 - v.east_m, n1 - v.north_m)
    c, s = math.cos(leg), math.sin(leg)

    def course(deg: float | None) -> float | None:
        return None if deg is None else (deg - math.degrees(leg)) % 360

    out = []
    for k in scenario.contacts:
        dn, de = k.north_m - v.north_m, k.east_m - v.east_m
        out.append(
            replace(
                k,
                north_m=c * dn + s * de,
                east_m=-s * dn + c * de,
                course_deg=course(k.course_deg) or 0.0,
                manoeuvres=[replace(m, course_deg=course(m.course_deg)) for m in k.manoeuvres],
            )
        )
    return out, math.hypot(n1 - v.north_m, e1 - v.east_m)


def judge(
    specs: list[ContactSpec],
    own_mps: float,
    d_b: float,
    sonar: SyntheticSonar,
    hits: int,
    track_m: float,
    limits: Limits | None = None,
) -> Oracle:
    """The oracle's figures for one encounter on a straight track north from the origin."""
    limits = limits or Limits()
    horizon = track_m / own_mps + 200.0
    confirm = confirmation_times(specs, own_mps, sonar, hits, horizon)
    cpas = {c.id: undisturbed_cpa(c, own_mps, horizon) for c in specs}
    threats = tuple(c.id for c in specs if cpas[c.id][0] < d_b)
    if not threats:
        return Oracle(confirm, (), None, min(v[0] for v in cpas.values()) if cpas else math.inf, 0.0, {})
    seen = [confirm[i] for i in threats if confirm[i] is not None]
    start = min(seen) if seen else max(cpas[i][1] for i in threats)
    start = min(start, max(cpas[i][1] for i in threats))
    closest, loss, speed = manoeuvres(specs, own_mps, start, track_m, limits)
    # The time lost against manoeuvres at or below cruise, as the avoidance bench's optimum.
    keeping = np.isfinite(loss) & (closest >= d_b) & (speed <= own_mps)
    latest = {
        i: latest_start([c for c in specs if c.id == i], own_mps, d_b, track_m, limits, cpas[i][1])
        for i in threats
    }
    return Oracle(
        confirm,
        threats,
        start,
        float(closest.max()),
        float(loss[keeping].min()) if keeping.any() else None,
        latest,
    )
