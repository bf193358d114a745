"""Sonar to contact estimates in one process: the Ping360-protocol SITL sonar over loopback UDP, the
client and detector, the tracker, and AIS_VESSEL / COLLISION for ground stations."""

import math
from dataclasses import replace

from autopilot.avoidance.params import AvoidanceParams
from autopilot.config import AutopilotConfig
from sitl.scenario import Scenario, packaged_scenario
from ukwial.demo import InProcessLoop


def in_sector(truth, half_sector_deg=60.0, range_m=120.0) -> bool:
    own, c = truth["own"], truth["contacts"][0]
    dn, de = c["north_m"] - own["north_m"], c["east_m"] - own["east_m"]
    rel = math.degrees(math.remainder(math.atan2(de, dn) - own["heading_rad"], 2 * math.pi))
    return math.hypot(dn, de) <= range_m and abs(rel) <= half_sector_deg


def test_p1_contact_confirmed_within_5_scans_and_converges():
    # Avoidance off: this is about estimation on the collision course itself.
    config = AutopilotConfig(avoidance=AvoidanceParams(enabled=False))
    loop = InProcessLoop(Scenario.load(packaged_scenario("p1")), config)
    try:
        loop.start_auto()
        loop.run_until(125.0)
    finally:
        loop.close()
    app = loop.app
    entered = next(s["t_s"] for s in loop.truth if in_sector(s))
    sweeps_after = [sw for sw in app.sweeps if sw[0] >= entered]
    first = next(i for i, sw in enumerate(sweeps_after) if sw[2])
    print(f"contact in the sector at t = {entered:.1f} s; confirmed on sweep {first + 1} after it")
    assert first + 1 <= 5
    assert len(app.contacts) == 1
    e = app.contacts[0]
    truth = loop.truth[-1]["contacts"][0]
    speed_err = e.speed_mps - truth["speed_mps"]
    course_err = math.remainder(e.course_rad - truth["course_rad"], 2 * math.pi)
    print(
        f"speed {e.speed_mps:.3f} +- {e.sigma['speed_mps']:.3f} (truth 1.0), course "
        f"{math.degrees(e.course_rad):.1f} +- {math.degrees(e.sigma['course_rad']):.1f} deg (truth 270)"
    )
    assert abs(speed_err) < 3 * e.sigma["speed_mps"]
    assert abs(course_err) < 3 * e.sigma["course_rad"]
    assert e.cpa_m < 15.0  # a collision course: the predicted CPA is small
    assert app.sonar.rejected.total() == 0


def test_the_tracker_gets_the_own_ship_and_the_live_safe_distance_each_sweep():
    """Threat confirmation needs the own ship's motion and D_b: the app passes the navigation
    solution's position and velocity and the safe distance in force (a changed AVD_DB included)."""
    config = AutopilotConfig(avoidance=AvoidanceParams(safe_distance_m=30.0))
    loop = InProcessLoop(Scenario.load(packaged_scenario("p1")), config)
    calls = []
    step = loop.app.tracker.step

    def recording(t_s, detections, coverage=None, own=None, threat_distance_m=None):
        calls.append((t_s, own, threat_distance_m))
        return step(t_s, detections, coverage, own, threat_distance_m)

    loop.app.tracker.step = recording
    try:
        loop.start_auto()
        loop.run_until(45.0)  # two sectors and a full circle
        before = len(calls)
        core = loop.app.core
        wider = replace(core.params.avoidance, safe_distance_m=40.0)
        core.apply_params(replace(core.params, avoidance=wider))
        loop.run_until(75.0)
    finally:
        loop.close()
    assert before >= 3 and len(calls) - before >= 2
    for k, (t_s, own, distance) in enumerate(calls):
        assert own is not None and distance == (30.0 if k < before else 40.0)
        truth = min(loop.truth, key=lambda s: abs(s["t_s"] - t_s))["own"]
        assert math.hypot(own[0] - truth["north_m"], own[1] - truth["east_m"]) < 2.0
    assert abs(calls[-1][1][2] - 1.0) < 0.1 and abs(calls[-1][1][3]) < 0.1  # north at 1 m/s
