"""P1 and P2 over vcan0 and the UDP sonar, with the tracker and avoidance in the loop.

The contact on the paper's collision course is confirmed within five scans, its course and speed
converge inside 3 sigma of the truth (the sigmas from the autopilot's contact log) and reach the ground
station (AIS_VESSEL, COLLISION), the vehicle passes astern at no less
than D_b, announces the manoeuvre, streams its setpoints as POSITION_TARGET_LOCAL_NED and is back on
the preset track at its end. The track is shortened to 200 m (the encounter is over by 160 s) to keep
the suite short; the geometry is the reference one."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import SonarSection
from autopilot.modes import Mode
from autopilot.sonar_schedule import FULL_CIRCLE_RAD, SonarTiming
from ukwial.stack import ROOT

P1 = ROOT / "sitl" / "scenarios" / "p1.toml"
SCAN_S = 8.1  # long-range profile: 45 pings of 120 m (0.16 s round trip, 50 Hz ticks)
TRACK_END = 200.0


def _scenario(tmp_path: Path) -> Path:
    text = P1.read_text().replace("points = [[400.0, 0.0]]", f"points = [[{TRACK_END}, 0.0]]")
    assert f"[[{TRACK_END}, 0.0]]" in text
    path = tmp_path / "encounter.toml"
    path.write_text(text.replace("duration_s = 480.0", "duration_s = 400.0"))
    assert tomllib.loads(path.read_text())["sim"]["duration_s"] == 400.0
    return path


@pytest.mark.parametrize("d_b", [25.0, 50.0], ids=["P1", "P2"])
def test_encounter_over_vcan0(stack_factory, tmp_path, d_b):
    stack = stack_factory(lockstep=True, scenario=_scenario(tmp_path))
    stack.config = tmp_path / "avoidance.toml"
    stack.config.write_text(f"[avoidance]\nsafe_distance_m = {d_b}\n")
    gcs = _armed_in_auto(stack)
    first = stack.wait_for("AIS_VESSEL", 300)
    t_first = stack.sim_time()
    reached = stack.wait_for("MISSION_ITEM_REACHED", 600)
    t_end = stack.sim_time()
    gcs.drain()
    truth = stack.truth()
    entered = next(s["t_s"] for s in truth if _in_sector(s))
    print(f"D_b {d_b}: contact in the sector at {entered:.1f} s, first AIS_VESSEL at about {t_first:.1f} s")
    # Within five scans of the contact: five sweeps that can see it. It can come into the sector just
    # after the beam passed its bearing, and then the first of them ends almost six sweeps before
    # the fifth does (one run over vcan0 confirmed it 45.7 s after it came in, 5.6 sweeps). With the
    # survey schedule two of six sweeps are full circles: 80.6 s (one run of P2 took 62.9 s).
    assert t_first - entered <= six_sweeps_s() + 2.0

    # The contact's most converged estimate (least course sigma) over the tracks that followed it: the
    # estimate is inside 3 sigma of the truth, with the sigmas of the autopilot's contact log
    # (AIS_VESSEL has no field for them), and those sigmas have shrunk from the prior's (1 m/s per
    # axis) to a converged track's. Not only the first track the contact was confirmed as: when a
    # young estimate turns the vehicle away, that track coasts astern, out of the sonar's view, and
    # it is the contact picked up again that converges (one run of P2 over vcan0 went so). The ground
    # station got that track's estimates: its last AIS_VESSEL is the track's last logged estimate.
    def true_at(t_s):
        return min(truth, key=lambda s: abs(s["t_s"] - t_s))

    def follows(c) -> bool:
        s = true_at(c["stamp_s"])
        own, con = s["own"], s["contacts"][0]
        dn, de = con["north_m"] - own["north_m"], con["east_m"] - own["east_m"]
        off = abs(math.remainder(c["bearing_rad"] - math.atan2(de, dn), 2 * math.pi))
        return abs(c["distance_m"] - math.hypot(dn, de)) < 15.0 and off < math.radians(10.0)

    logged = [c for rec in stack.contact_log() for c in rec["contacts"] if follows(c)]
    assert logged, "no logged estimate near the contact"
    best = min(logged, key=lambda c: c["sigma"]["course_rad"])
    track_id = best["track_id"]
    history = [c for c in logged if c["track_id"] == track_id]
    assert len(history) >= 5, f"track {track_id} followed the contact for {len(history)} sweeps"
    true = true_at(best["stamp_s"])["contacts"][0]
    d_course = math.remainder(best["course_rad"] - true["course_rad"], 2 * math.pi)
    d_speed = best["speed_mps"] - true["speed_mps"]
    sig = best["sigma"]
    print(
        f"track {track_id} (first confirmed: {first.MMSI - 970_000_000}), {len(history)} sweeps, at "
        f"{best['stamp_s']:.1f} s: course error {math.degrees(d_course):+.2f} deg (sigma "
        f"{math.degrees(sig['course_rad']):.2f}), speed error {d_speed:+.3f} m/s "
        f"(sigma {sig['speed_mps']:.3f})"
    )
    assert abs(d_course) <= 3 * sig["course_rad"] and abs(d_speed) <= 3 * sig["speed_mps"]
    # Converged: the prior's speed sigma is 1 m/s per axis (course unknown); over vcan0 the best were
    # 3.4-4.4 deg and 0.05-0.07 m/s (the contact is seen on the sector's edge while the vehicle turns).
    assert sig["course_rad"] < math.radians(8.0) and sig["speed_mps"] < 0.15
    # Every logged estimate of the track, near the contact or not: AIS_VESSEL carries each one.
    history = [c for rec in stack.contact_log() for c in rec["contacts"] if c["track_id"] == track_id]
    last = history[-1]
    mmsi = 970_000_000 + track_id
    ais = [m for m in gcs.seen if m.get_type() == "AIS_VESSEL" and mmsi == m.MMSI]
    assert ais, f"no AIS_VESSEL for track {track_id}"
    print(
        f"AIS_VESSEL: last COG {ais[-1].COG / 100:.2f} deg, {ais[-1].velocity / 100:.2f} m/s ({ais[-1].name})"
    )
    # AIS_VESSEL goes out on its own schedule and the log once a sweep: at shutdown the last of each
    # can be a sweep apart, so the last AIS_VESSEL must be one of the track's last logged estimates.
    assert any(
        abs(math.remainder(ais[-1].COG / 100 - math.degrees(c["course_rad"]), 360.0)) <= 0.01
        and abs(ais[-1].velocity / 100 - c["speed_mps"]) <= 0.005
        for c in [last, *history[-3:-1]]
    ), (
        ais[-1].COG / 100,
        ais[-1].velocity / 100,
        [(math.degrees(c["course_rad"]), c["speed_mps"]) for c in history[-3:]],
    )
    # The contact avoided was reported HIGH with the action taken. Not necessarily the first report: a
    # young track's CPA can lie between its safe circle and the alert distance (CI run of stop 35).
    coll = [m for m in gcs.seen if m.get_type() == "COLLISION"]
    assert any(
        m.threat_level == mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH
        and m.action == mavlink.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY
        for m in coll
    ), [(m.id, m.threat_level, m.action, round(m.horizontal_minimum_delta)) for m in coll[:5]]
    texts = [m.text for m in gcs.seen if m.get_type() == "STATUSTEXT"]
    print("STATUSTEXT:", [t for t in texts if "Avoidance" in t])
    assert any(t.startswith("Avoidance turn") for t in texts)
    assert any(t.startswith("Avoidance return") for t in texts)
    targets = [m for m in gcs.seen if m.get_type() == "POSITION_TARGET_LOCAL_NED"]
    yaws = [math.degrees(m.yaw) for m in targets]
    # The avoidance course reached the controller as a setpoint: to starboard, astern of the contact,
    # or to port ahead of it when the contact is confirmed late (inside 1.5 D_b) and the sprint wins.
    assert max(abs(y) for y in yaws) > 10.0
    cpa = min(_distance(s) for s in truth)
    final = truth[-1]["own"]
    print(f"CPA {cpa:.1f} m (D_b {d_b}), turn point reached at {t_end:.0f} s, east {final['east_m']:.2f} m")
    # Both keep D_b. P2 (D_b = 50 m) was held to 0.85 D_b until the sprint could pass ahead of a
    # contact confirmed late: confirmed at 60-85 m, no starboard turn begun inside 1.5 D_b kept 50 m
    # (bench avoidance, bus-free with the tracker: seeds 11 and 17 at 44.9 and 49.2 m; with the late
    # rule all 20 runs at 51.4 m or more; over vcan0 53.4-54.1 m in three runs before it).
    assert cpa >= d_b
    assert reached.seq == 1
    assert abs(final["east_m"]) < 2.5  # back on the preset track (east = 0) at its end
    # It did leave the track to pass, by twice the tolerance it must come back within. Not by a
    # share of D_b: a pass that turns to run parallel keeps D_b with little lateral offset (P2 under
    # load: CPA 66.3 and 53.2 m with 12.26 and 11.73 m east, against the D_b / 4 = 12.5 m once asked).
    assert max(abs(s["own"]["east_m"]) for s in truth) > 2 * 2.5


def six_sweeps_s() -> float:
    """The longest six sweeps in a row of [sonar] schedule's default: with the survey, two of them
    are full circles (the sector's 45 pings against the circle's 134)."""
    timing, half = SonarTiming(), math.radians(60.0)
    circle_s = SCAN_S * timing.pings(FULL_CIRCLE_RAD) / timing.pings(half)
    sweeps = SonarSection().sweeps
    lengths = [circle_s if sweeps.next_sweep(i, 0.0, half).full_circle else SCAN_S for i in range(12)]
    return max(sum(lengths[i : i + 6]) for i in range(6))


def _armed_in_auto(stack):
    """Starts the stack, arms and sets AUTO; returns the ground station."""
    gcs = stack.start()
    stack.wait_sim_time(3.0, 60)
    # Arming and AUTO need the AHRS and a healthy navigation solution (the DVL's TCP link up): a slow
    # start of the autopilot process is retried for a few simulated seconds, not failed.
    for _ in range(20):
        if gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED:
            break
        stack.wait_sim_time(stack.sim_time() + 0.5, 30)
    else:
        raise AssertionError([m.text for m in gcs.seen if m.get_type() == "STATUSTEXT"])
    for _ in range(20):
        ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO)
        if ack.result == mavlink.MAV_RESULT_ACCEPTED:
            break
        stack.wait_sim_time(stack.sim_time() + 0.5, 30)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED, [
        m.text for m in gcs.seen if m.get_type() == "STATUSTEXT"
    ]
    return gcs


def _distance(s) -> float:
    own, c = s["own"], s["contacts"][0]
    return math.hypot(c["north_m"] - own["north_m"], c["east_m"] - own["east_m"])


def _in_sector(s, half_sector_deg=60.0, range_m=120.0) -> bool:
    own, c = s["own"], s["contacts"][0]
    dn, de = c["north_m"] - own["north_m"], c["east_m"] - own["east_m"]
    rel = math.degrees(math.remainder(math.atan2(de, dn) - own["heading_rad"], 2 * math.pi))
    return math.hypot(dn, de) <= range_m and abs(rel) <= half_sector_deg


ABEAM = ROOT / "sitl" / "scenarios" / "abeam.toml"


def _until_opening(stack, by_m: float, sim_s: float) -> list[dict]:
    """The truth once the contact's range has opened ``by_m`` past its least so far."""
    end = stack.sim_time() + sim_s
    while True:
        truth = stack.truth()
        ranges = [_distance(s) for s in truth]
        if ranges and ranges[-1] > min(ranges) + by_m:
            return truth
        if stack.sim_time() > end:
            raise AssertionError(f"range not opening {sim_s:.0f} s after passed: {ranges[-1]:.1f} m")
        stack.wait_sim_time(stack.sim_time() + 5.0, 120)


def test_a_contact_on_a_collision_course_from_abeam_is_seen_and_avoided_over_vcan0(stack_factory, tmp_path):
    """The contact keeps a bearing of 090 (never inside a bow sector): the survey's full circle
    finds it, the sectors go to it, it is confirmed and passed at no less than D_b."""
    d_b = 25.0
    stack = stack_factory(lockstep=True, scenario=ABEAM)
    stack.config = tmp_path / "avoidance.toml"
    stack.config.write_text(f'[avoidance]\nsafe_distance_m = {d_b}\n[sonar]\nschedule = "survey"\n')
    gcs = _armed_in_auto(stack)
    stack.wait_for("AIS_VESSEL", 300)
    t_first = stack.sim_time()
    # The range opening 5 m past its least after "passed" ends the encounter (the return to the track
    # is P1's and P2's to check). The return itself may close the range further, so "passed" is not
    # enough: one run's least range came 20 s after it.
    stack.wait_for("STATUSTEXT", 600, lambda m: m.text.startswith("Avoidance return"))
    truth = _until_opening(stack, by_m=5.0, sim_s=300.0)
    gcs.drain()
    # It was abeam, outside the bow's sector, until it was confirmed.
    before = [s for s in truth if s["t_s"] <= t_first]
    assert before and not any(_in_sector(s) for s in before[: len(before) // 2])
    texts = [m.text for m in gcs.seen if m.get_type() == "STATUSTEXT"]
    assert any(t.startswith("Avoidance") for t in texts), texts
    cpa = min(_distance(s) for s in truth)
    print(
        f"abeam: first AIS_VESSEL at about {t_first:.1f} s, CPA {cpa:.1f} m (D_b {d_b}),"
        f" {_distance(truth[-1]):.1f} m at {truth[-1]['t_s']:.0f} s"
    )
    assert cpa >= d_b
