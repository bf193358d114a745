"""Avoidance as a course constraint: closed-form cases, and P1 end to end in one process."""

import math

import pytest

from autopilot.avoidance.constrain import AvoidanceParams, Threat, constrain
from autopilot.avoidance.geometry import Encounter, cpa
from autopilot.config import AutopilotConfig
from sitl.scenario import Scenario, packaged_scenario
from ukwial.demo import InProcessLoop


def test_static_object_dead_ahead_needs_the_tangent_course():
    e = Encounter(150.0, 0.0, 0.0, 0.0)
    c = constrain(0.0, 1.0, [Threat(e, 25.0, 1)], AvoidanceParams(course_step_deg=0.01))
    assert c.active and c.threats == (1,)
    assert abs(c.course_rad) == pytest.approx(math.asin(25.0 / 150.0), abs=math.radians(0.02))
    assert cpa(e, 1.0, c.course_rad)[0] >= 25.0 - 1e-6


def test_p1_passes_astern_by_turning_to_starboard():
    e = Encounter(200.0, math.radians(45.0), 1.0, math.radians(270.0))
    c = constrain(0.0, 1.0, [Threat(e, 25.0, 1)], AvoidanceParams(passing="astern"))
    assert c.active and c.course_rad > 0  # starboard
    assert cpa(e, 1.0, c.course_rad)[0] >= 25.0 - 1e-6
    ahead = constrain(0.0, 1.0, [Threat(e, 25.0, 1)], AvoidanceParams(passing="ahead"))
    assert ahead.course_rad < 0  # to port, crossing ahead of the contact's bow


def test_no_threat_leaves_the_course_alone():
    e = Encounter(200.0, math.radians(90.0), 0.5, math.radians(90.0))  # abeam, opening
    c = constrain(0.3, 1.0, [Threat(e, 25.0, 1)], AvoidanceParams())
    assert not c.active and c.course_rad == 0.3


def test_surrounded_means_no_admissible_course():
    threats = [
        Threat(Encounter(30.0, math.radians(a), 1.5, math.radians(a + 180)), 25.0, i)
        for i, a in enumerate(range(0, 360, 20))
    ]
    assert constrain(0.0, 1.0, threats, AvoidanceParams()).no_admissible_course


def test_p1_end_to_end_cpa_at_least_d_b_and_back_on_the_track():
    loop = InProcessLoop(Scenario.load(packaged_scenario("p1")), AutopilotConfig())
    try:
        loop.start_auto()
        while not (loop.app.core.guidance and loop.app.core.guidance.complete) and loop.runner.sim.t_s < 450:
            loop.run_until(loop.runner.sim.t_s + 1.0)
    finally:
        loop.close()
    dist = [
        math.hypot(
            s["contacts"][0]["north_m"] - s["own"]["north_m"], s["contacts"][0]["east_m"] - s["own"]["east_m"]
        )
        for s in loop.truth
    ]
    print(
        f"P1 with the tracker in the loop: CPA {min(dist):.1f} m (D_b 25 m), "
        f"largest cross-track {max(abs(s['own']['east_m']) for s in loop.truth):.1f} m"
    )
    assert min(dist) >= 25.0
    # The return runs straight to the end of the track: reached, and on the track (east = 0) there.
    assert loop.app.core.reached == [0]
    assert abs(loop.truth[-1]["own"]["east_m"]) < 2.0
