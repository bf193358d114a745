"""One encounter, fast: the SITL's 3-DOF model and the autopilot's vehicle core in one loop, no buses.

The benchmarks of avoidance (``ukwial bench avoidance``) and the safety campaign run thousands of
encounters, so they skip the DroneCAN, DVL and Ping360 wire formats (tested elsewhere) and keep what
decides the outcome: the same vehicle model, controller, allocation and avoidance code. The contacts
reach avoidance either as truth (``truth-fed``) or through the tracker, from a synthetic sector-scan
sonar with range and bearing noise, missed detections and clutter (``tracked``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Command, Phase, Prediction
from autopilot.commands import arm_then_auto
from autopilot.sonar_schedule import SCHEDULES, SonarTiming, SweepPlan, SweepSchedule, schedule
from autopilot.sonar_steering import DEFAULT_STEERING, STEERING, stern_reach_rad
from autopilot.vehicle import CoreParams, CycleOutput, VehicleCore
from estimation.contacts import KINEMATICS, ContactEstimate, relative_kinematics
from estimation.models import Detection
from estimation.navigation import OwnShip
from estimation.params import TrackerParams
from estimation.sweep import (
    MeasurementNoise,
    Sector,
    contacts_at,
    detection,
    end_sweep,
    own_motion,
    unconfirmed,
)
from estimation.tracker import Tracker
from sitl.contacts import contact_state
from sitl.model import VehicleModel
from sitl.scenario import Scenario
from sitl.simulator import Simulator
from ukwial.lab.companion_feed import LinkModel, OffBoard
from ukwial.lab.consistency import cpa_checks

FEEDS = ("truth", "tracked", "companion")
OWN_RADIUS_M = 0.8  # half the UKWIAL's 1.4 x 0.8 m envelope diagonal, rounded
CONFIRM_MATCH_M = 15.0  # a confirmed track this near a true contact is taken for it


@dataclass(frozen=True)
class SyntheticSonar:
    """A sector-scanning sonar reduced to its detections (the long-range profile's geometry)."""

    max_range_m: float = 120.0
    half_sector_rad: float = math.radians(60.0)
    period_s: float = 8.1
    range_sigma_m: float = 0.3
    bearing_sigma_rad: float = math.radians(1.0)
    heading_sigma_rad: float = math.radians(0.2)
    p_detect: float = 0.9
    clutter_per_scan: float = 1.0
    steer: str = DEFAULT_STEERING  # bow, watch or track: as the autopilot steers the Ping360's sector
    # As [sonar] schedule's default: sectors only; "survey": the whole circle after every
    # survey_sectors sectors (the whole-space campaign's draws ask for it).
    schedule: str = "sector"
    survey_sectors: int = 2
    survey_keep_bow: bool = True  # every sector keeps the bow in view, as without the circles
    look_back_every: int = 2  # as [sonar] look_back_every

    def __post_init__(self) -> None:
        # As [sonar] steer is checked: an unknown word would otherwise steer like one of the others.
        if self.steer not in STEERING:
            raise ValueError(f"sonar steer must be one of {', '.join(STEERING)}, not {self.steer!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"sonar schedule must be one of {', '.join(SCHEDULES)}, not {self.schedule!r}")

    @property
    def sweeps(self) -> SweepSchedule:
        return schedule(self.schedule, self.survey_sectors, self.survey_keep_bow, self.look_back_every)

    @property
    def timing(self) -> SonarTiming:
        """The head's timing, with the ping period that makes a sector last ``period_s``."""
        step = 2 * math.pi * 3 / 400
        pings = round(2 * self.half_sector_rad / step) + 1
        overhead = self.period_s / pings - 2 * self.max_range_m / 1500.0
        return SonarTiming(self.max_range_m, step, overhead_s=overhead)

    def sweep_s(self, plan: SweepPlan) -> float:
        """How long a sweep takes: a sector ``period_s``, the circle in proportion to its pings."""
        if not plan.full_circle:
            return self.period_s
        t = self.timing
        return self.period_s * t.pings(plan.half_rad) / t.pings(self.half_sector_rad)

    @property
    def noise(self) -> MeasurementNoise:
        return MeasurementNoise(self.range_sigma_m, self.bearing_sigma_rad, self.heading_sigma_rad)

    def sector(self, centre_rad: float = 0.0) -> Sector:
        """Where a sweep centred ``centre_rad`` off the bow looks."""
        return Sector(centre_rad, self.half_sector_rad, self.max_range_m)

    def looked(self, plan: SweepPlan) -> Sector:
        """Where a planned sweep looks."""
        return Sector(plan.centre_rad, plan.half_rad, self.max_range_m)

    def centre_rad(self, wanted_rad: float) -> float:
        """The sector's centre off the bow, kept short of the stern as the driver keeps it."""
        if self.steer == "bow":
            return 0.0
        limit = stern_reach_rad(self.half_sector_rad)
        return max(-limit, min(limit, wanted_rad))


@dataclass(frozen=True)
class EncounterResult:
    encounter: str
    method: str
    feed: str
    d_b_m: float
    cpa_m: float  # the smallest over the contacts
    cpa_by_contact: dict[int, float]
    collision: bool  # a CPA below the sum of radii
    t0_s: float | None  # the manoeuvre starts
    t_p_s: float | None  # duration of the turn: switch to parallel closing after t0
    heading_change_deg: float
    arrival_s: float | None  # the last turn point reached
    time_loss_s: float | None  # against the same run without contacts
    predicted: dict[str, Any] | None
    final_cross_track_m: float
    series: dict[str, list[float]] = field(default_factory=dict, repr=False)
    # Tracked feed: the predicted miss distance against the truth's as each manoeuvre starts.
    cpa_checks: list[dict[str, Any]] = field(default_factory=list, repr=False)
    # Tracked feed: per true contact, when a confirmed track first lay within CONFIRM_MATCH_M of it.
    confirmed_s: dict[int, float] = field(default_factory=dict, repr=False)

    def row(self) -> dict[str, Any]:
        return {
            "encounter": self.encounter,
            "method": self.method,
            "feed": self.feed,
            "cpa_m": round(self.cpa_m, 3),
            "d_b_m": self.d_b_m,
            "t_p_s": None if self.t_p_s is None else round(self.t_p_s, 2),
            "heading_change_deg": round(self.heading_change_deg, 2),
            "time_loss_s": None if self.time_loss_s is None else round(self.time_loss_s, 2),
            "collision": self.collision,
            "predicted": self.predicted,
        }


@dataclass
class OnBoard:
    """The vehicle's own core avoids and flies: ``ukwial autopilot``."""

    vehicle: VehicleCore

    @property
    def brain(self) -> VehicleCore:
        return self.vehicle

    def own_estimate(self, own: OwnShip, t: float) -> OwnShip | None:
        return own

    def step(self, own: OwnShip, t: float) -> tuple[CycleOutput, Command | None]:
        out = self.vehicle.step(own, t)
        return out, out.avoidance


def _own(x: np.ndarray, t_s: float) -> OwnShip:
    psi, u, v = float(x[2]), float(x[3]), float(x[4])
    c, s = math.cos(psi), math.sin(psi)
    return OwnShip(
        t_s, float(x[0]), float(x[1]), c * u - s * v, s * u + c * v, psi, float(x[5]), u, v, 0.1, True
    )


def _truth_estimate(cid: int, x: np.ndarray, own: np.ndarray, t_s: float) -> ContactEstimate:
    k = relative_kinematics(x, own)
    return ContactEstimate(
        cid, t_s, *(float(v) for v in k), sigma=dict.fromkeys(KINEMATICS, 0.0), quality=1.0
    )


def prediction_row(pred: Prediction | None) -> dict[str, Any] | None:
    """A plan's prediction as the bench rows and the demo's summary report it."""
    if pred is None:
        return None
    return {
        "time_loss_s": pred.time_loss_s,
        "cpa_m": {str(k): round(v, 2) for k, v in pred.cpa_m.items()},
        "heading_change_deg": pred.heading_change_deg,
        "speed_mps": pred.speed_mps,
        "side": pred.side,
        "hold_course_deg": None
        if pred.hold_course_rad is None
        else round(math.degrees(pred.hold_course_rad) % 360, 1),
    }


def run_encounter(
    scenario: Scenario,
    avoidance: AvoidanceParams,
    *,
    feed: str = "truth",
    sonar: SyntheticSonar | None = None,
    tracker: TrackerParams | None = None,
    seed: int = 0,
    nominal_arrival_s: float | None = None,
    tick_hz: float = 25.0,
    keep_series: bool = False,
    model: VehicleModel | None = None,
    cruise_mps: float | None = None,
    link: LinkModel | None = None,
) -> EncounterResult:
    """Run ``scenario`` in AUTO with ``avoidance``; ``feed`` is ``truth``, ``tracked`` or ``companion``
    (tracked, the avoidance off board over ``link``: ``ukwial.lab.companion_feed``); ``cruise_mps`` the
    guidance's cruise speed (the configured default if None)."""
    if feed not in FEEDS:
        raise ValueError(f"feed must be one of {', '.join(FEEDS)}")
    # One RK4 step per tick: stable and accurate here (the fastest mode, the thruster lag, is 0.15 s).
    sc = replace(scenario, sim=replace(scenario.sim, tick_hz=tick_hz, physics_dt_s=1.0 / tick_hz))
    sim = Simulator(sc, model or VehicleModel.load(sc.sim.model or None))
    params = replace(CoreParams(), avoidance=avoidance)
    if cruise_mps is not None:
        params = replace(params, guidance=replace(params.guidance, cruise_speed_mps=cruise_mps))
    rng = np.random.default_rng(seed)
    if feed == "companion":
        # The link's losses drawn apart from the sonar's noise, so a seed's echoes are the onboard run's.
        link_rng = np.random.default_rng([seed, 1])
        points = list(sc.track.points)
        pilot: OnBoard | OffBoard = OffBoard.build(params, points, link or LinkModel(), link_rng)
    else:
        pilot = OnBoard(VehicleCore(params, list(sc.track.points)))
    core, brain = pilot.vehicle, pilot.brain
    sonar = sonar or SyntheticSonar()
    trk = Tracker(tracker or TrackerParams())
    dt = 1.0 / tick_hz
    core.step(_own(sim.x, 0.0), 0.0)
    for msg in arm_then_auto():
        acks = core.handle(msg, 0.0)
        if not acks or acks[0].result != mavlink.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"command refused: {core.take_events()}")
    cpa = {c.id: math.inf for c in sc.contacts}
    radii = {c.id: c.radius_m for c in sc.contacts}
    track_course = math.atan2(
        sc.track.points[0][1] - sc.vehicle.east_m, sc.track.points[0][0] - sc.vehicle.north_m
    )
    t0 = tp = arrival = None
    turned = 0.0
    pending: list[Detection] = []
    checks: list[dict[str, Any]] = []
    confirmed: dict[int, float] = {}
    sweeps = sonar.sweeps
    plan = sweeps.next_sweep(0, 0.0, sonar.half_sector_rad)  # the sweep under way
    swept = 0
    sweep_start, next_scan = 0.0, sonar.sweep_s(plan)
    last_phase = Phase.TRACK
    keys = ("t", "north", "east", "heading", "r", "phase", "yaw_rate_cmd", "n_moment")
    series: dict[str, list[float]] = {k: [] for k in keys}
    for c in sc.contacts:
        series[f"c{c.id}_north"], series[f"c{c.id}_east"] = [], []
    t = 0.0
    while t < sc.sim.duration_s:
        own = _own(sim.x, t)
        me = own_motion(own)
        states = {c.id: contact_state(c, t) for c in sc.contacts}
        xs = {
            i: np.array(
                [
                    s.north_m,
                    s.east_m,
                    s.speed_mps * math.cos(s.course_rad),
                    s.speed_mps * math.sin(s.course_rad),
                ]
            )
            for i, s in states.items()
        }
        for i, x in xs.items():
            cpa[i] = min(cpa[i], math.hypot(x[0] - me[0], x[1] - me[1]))
        seen = pilot.own_estimate(own, t)  # the own ship as the avoiding core knows it
        if feed == "truth":
            core.contacts = [_truth_estimate(i, x, me, t) for i, x in xs.items()]
        else:
            span = next_scan - sweep_start
            # Drawn even while the avoiding side knows no own ship yet (its detections dropped), so a
            # seed's echoes stay the same draws whatever the feed.
            echoes = _scan_slice(xs, own, t, dt, sonar, rng, plan, sweep_start, span, pose=seen)
            if seen is not None:
                pending += echoes
        if seen is not None and feed != "truth":
            if t >= next_scan:
                for tr in end_sweep(trk, seen, pending, sonar.looked(plan), avoidance.safe_distance_m):
                    _first_confirmations(confirmed, tr.x, xs, t)
                pending = []
                swept += 1
                wanted = brain.sonar_centre_rad(
                    seen,
                    sonar.steer,
                    sonar.half_sector_rad,
                    sonar.max_range_m,
                    unconfirmed(trk, seen),
                    sweeps.keeps_bow,
                    sweeps.looks_back(swept),
                )
                plan = sweeps.next_sweep(swept, sonar.centre_rad(wanted), sonar.half_sector_rad)
                sweep_start, next_scan = next_scan, next_scan + sonar.sweep_s(plan)
            brain.contacts = contacts_at(trk, seen)
        out, decided = pilot.step(own, t)
        phase = decided.phase if decided is not None else Phase.TRACK
        if phase != last_phase:
            if last_phase == Phase.TRACK and feed != "truth":
                checks += cpa_checks(trk.tracks, xs, me, t, trk.params.accel_noise_mps2)
            if last_phase == Phase.TRACK and t0 is None:
                t0 = t
            if last_phase == Phase.TURN and tp is None and t0 is not None:
                tp = t - t0
            last_phase = phase
        if t0 is not None:
            turned = max(turned, abs(math.remainder(own.heading_rad - track_course, 2 * math.pi)))
        if arrival is None and core.guidance is not None and core.guidance.complete:
            arrival = t
            break
        if keep_series:
            for k, v in zip(
                keys,
                (
                    t,
                    own.north_m,
                    own.east_m,
                    own.heading_rad,
                    own.yaw_rate_radps,
                    list(Phase).index(phase),
                    (
                        out.setpoint.yaw_rate_radps
                        if out.setpoint and out.setpoint.yaw_rate_radps is not None
                        else math.nan
                    ),
                    float(out.wrench_demand[2]),
                ),
                strict=True,
            ):
                series[k].append(v)
            for i, s in states.items():
                series[f"c{i}_north"].append(s.north_m)
                series[f"c{i}_east"].append(s.east_m)
        sim.command(out.esc_commands)
        sim.advance()
        t = sim.t_s
    worst = min(cpa.values()) if cpa else math.inf
    pred = brain.avoidance.prediction
    last = sc.track.points[-1]
    prev = sc.track.points[-2] if len(sc.track.points) > 1 else (sc.vehicle.north_m, sc.vehicle.east_m)
    ang = math.atan2(last[1] - prev[1], last[0] - prev[0])
    cross = -(sim.x[0] - prev[0]) * math.sin(ang) + (sim.x[1] - prev[1]) * math.cos(ang)
    return EncounterResult(
        sc.name,
        avoidance.method if avoidance.enabled else "none",
        feed,
        avoidance.safe_distance_m,
        worst,
        cpa,
        any(cpa[i] < radii[i] + OWN_RADIUS_M for i in cpa),
        t0,
        tp,
        math.degrees(turned),
        arrival,
        None if arrival is None or nominal_arrival_s is None else arrival - nominal_arrival_s,
        prediction_row(pred),
        float(cross),
        series if keep_series else {},
        checks,
        confirmed,
    )


def _first_confirmations(
    confirmed: dict[int, float], x: np.ndarray, truths: dict[int, np.ndarray], t: float
) -> None:
    """Records ``t`` for the true contact a confirmed track's state ``x`` lies near, the first time."""
    near = [(math.hypot(*(v[:2] - x[:2])), i) for i, v in truths.items()]
    if near:
        d, i = min(near)
        if d <= CONFIRM_MATCH_M:
            confirmed.setdefault(i, t)


def nominal_arrival(scenario: Scenario, tick_hz: float = 25.0, cruise_mps: float | None = None) -> float:
    """The arrival time on the undisturbed track: the same run with no contacts."""
    r = run_encounter(
        replace(scenario, contacts=[]), AvoidanceParams(enabled=False), tick_hz=tick_hz, cruise_mps=cruise_mps
    )
    if r.arrival_s is None:
        raise RuntimeError(f"{scenario.name}: the track is not completed in {scenario.sim.duration_s} s")
    return r.arrival_s


def _scan_slice(
    xs: dict[int, np.ndarray],
    own: OwnShip,
    t: float,
    dt: float,
    sonar: SyntheticSonar,
    rng: np.random.Generator,
    plan: SweepPlan,
    sweep_start_s: float,
    sweep_s: float,
    pose: OwnShip | None = None,
) -> list[Detection]:
    """Detections whose beam passes during [t, t + dt): the beam crosses the sweep's span once. The
    geometry is the true ``own``'s; each return is stamped with ``pose``, the own ship as the
    tracking side knows it (``own`` if None)."""
    pose = pose or own
    centre_rad, half = plan.centre_rad, plan.half_rad
    span = 2 * half
    phase0 = ((t - sweep_start_s) % sweep_s) / sweep_s
    phase1 = phase0 + dt / sweep_s
    out = []
    for x in xs.values():
        dn, de = x[0] - own.north_m, x[1] - own.east_m
        r = math.hypot(dn, de)
        b = math.remainder(math.atan2(de, dn) - own.heading_rad, 2 * math.pi)
        off = math.remainder(b - centre_rad, 2 * math.pi)  # from the sector's centre
        if r > sonar.max_range_m or abs(off) > half:
            continue
        where = (off + half) / span
        if not phase0 <= where < phase1 or rng.random() > sonar.p_detect:
            continue
        noisy_b = b + rng.normal(0, sonar.bearing_sigma_rad) + rng.normal(0, sonar.heading_sigma_rad)
        noisy_r = r + rng.normal(0, sonar.range_sigma_m)
        out.append(
            detection(
                pose,
                sonar.noise,
                stamp_s=t,
                range_m=noisy_r,
                bearing_rad=math.remainder(noisy_b, 2 * math.pi),
                strength=1.0,
            )
        )
    for _ in range(rng.poisson(sonar.clutter_per_scan * dt / sonar.period_s)):
        b = centre_rad + rng.uniform(-1, 1) * half
        r = rng.uniform(5.0, sonar.max_range_m)
        out.append(detection(pose, sonar.noise, stamp_s=t, range_m=r, bearing_rad=b, strength=0.5))
    return out
