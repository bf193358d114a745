"""The avoidance planner: its pieces against closed forms, and each method on the reference encounters
(bus-free runner: the SITL's 3-DOF model, the autopilot's controller, contacts fed as truth)."""

import math
import time
from dataclasses import replace

import numpy as np
import pytest

from autopilot.avoidance.constrained.planner import best_candidate
from autopilot.avoidance.constrained.state import ManoeuvreState
from autopilot.avoidance.forbidden import admissible, cpa_grids, escape, follow_boundary
from autopilot.avoidance.geometry import Encounter, cpa
from autopilot.avoidance.manoeuvre import Avoidance
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.rollout import rollout
from autopilot.avoidance.types import Limits, OwnMotion, Phase, Threat
from autopilot.plan_worker import PlanWorker
from sitl.scenario import Scenario, packaged_scenario
from ukwial.lab.encounter import nominal_arrival, run_encounter

P1 = Encounter(200.0, math.radians(45.0), 1.0, math.radians(270.0))


def test_cpa_grids_match_the_closed_form_cpa():
    courses = np.radians(np.arange(-90.0, 90.0, 7.0))
    threats = [Threat(P1, 25.0, 1), Threat(Encounter(150.0, 0.0, 0.0, 0.0), 25.0, 2)]
    grid, tcpa, _ = cpa_grids(threats, 1.0, courses)
    for j, t in enumerate(threats):
        for k, c in enumerate(courses):
            want, want_t = cpa(t.encounter, 1.0, float(c))
            if tcpa[j, k] > 1.0:
                assert grid[j, k] == pytest.approx(want, abs=1e-6)
                assert tcpa[j, k] == pytest.approx(want_t, abs=1e-6)


def test_admissible_edges_are_where_the_cpa_is_d_b():
    step = math.radians(0.05)
    courses = np.arange(-math.pi, math.pi, step)
    ok, astern, forbidding = admissible(courses, 1.0, [Threat(P1, 25.0, 1)], 600.0)
    assert forbidding == [1] and not ok[len(courses) // 2]
    edge = follow_boundary(ok, len(courses) // 2, 1) if ok[len(courses) // 2] else None
    assert edge is None
    i = next(k for k in range(len(courses) // 2, len(courses)) if ok[k])  # first to starboard
    assert cpa(P1, 1.0, float(courses[i]))[0] == pytest.approx(25.0, abs=0.2)
    assert astern[i]  # turning to starboard passes astern of a contact crossing from starboard


def test_follow_boundary_walks_back_towards_the_centre_without_crossing_a_forbidden_course():
    ok = np.array([True, True, False, True, True, True, True])  # centre index 3
    assert follow_boundary(ok, 6, 1) == 3
    assert follow_boundary(ok, 0, -1) == 1  # index 2 is forbidden: stop before it
    ok = np.array([True, False, False, False, True, True, True])
    assert follow_boundary(ok, 3, 1) == 4  # the held course became forbidden: beyond it, same side


def test_escape_turns_away_from_a_contact_inside_the_safe_circle():
    inside = Threat(Encounter(15.0, 0.0, 0.5, math.pi), 25.0, 1)  # dead ahead, closing
    courses = np.arange(-math.pi, math.pi, math.radians(1.0))
    i, speed, margin = escape(courses, 1.0, [inside], 600.0)
    assert abs(math.remainder(float(courses[i]), 2 * math.pi)) > math.radians(150)  # away from it
    assert speed == 1.0 and margin < 0


def test_rollout_predicts_the_tangent_course_change_for_a_static_object():
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    static = Threat(Encounter(150.0, 0.0, 0.0, 0.0), 25.0, 1)
    loss, cpas, turned = rollout(
        own,
        (400.0, 0.0),
        [static],
        params=AvoidanceParams(),
        limits=Limits(),
        cruise_mps=1.0,
        speed_mps=1.0,
        side=1,
    )
    assert cpas[1] >= 24.5
    assert turned == pytest.approx(math.degrees(math.asin(25.0 / 150.0)), abs=1.5)
    assert 0 < loss < 10


@pytest.mark.parametrize("passing,sign", [("astern", 1), ("ahead", -1)])
def test_plan_p1_side_and_prediction(passing, sign):
    av = Avoidance(AvoidanceParams(passing=passing, sigma_k=0.0))
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    cmd = av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [Threat(P1, 25.0, 1)])
    assert cmd.phase == Phase.TURN and cmd.threats == (1,)
    assert math.copysign(1, cmd.heading_rad) == sign
    assert cmd.prediction is not None and cmd.prediction.cpa_m[1] >= 25.0
    assert any(e.startswith("Avoidance turn") for e in av.events)


def test_a_background_plan_is_the_inline_plan_and_the_track_course_is_held_meanwhile():
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    threats = [Threat(P1, 25.0, 1)]
    inline = Avoidance(AvoidanceParams(sigma_k=0.0)).step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)
    av = Avoidance(AvoidanceParams(sigma_k=0.0), background=True)
    for k in range(3):
        held = av.step(0.02 * k, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)
        assert held.phase == Phase.TRACK and held.heading_rad == 0.0 and not av.events
        assert len(av.waiting()) == 1  # one plan asked for, not one a cycle
    job = av.waiting()[0]
    job.deliver(job.solve())
    cmd = av.step(0.1, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)
    assert cmd.phase == Phase.TURN and cmd.heading_rad == inline.heading_rad
    assert cmd.prediction == inline.prediction and not av.waiting()
    assert any(e.startswith("Avoidance turn") for e in av.events)


def _pump_until_solved(worker: PlanWorker, av: Avoidance) -> None:
    deadline = time.monotonic() + 30.0
    while av.waiting():
        assert time.monotonic() < deadline, "the plan worker never delivered"
        worker.pump(av)
        time.sleep(0.005)


@pytest.mark.parametrize("process", [False, True])
def test_the_plan_worker_solves_the_plan_off_the_loop_and_delivers_it(process):
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    threats = [Threat(P1, 25.0, 1)]
    inline = Avoidance(AvoidanceParams(sigma_k=0.0)).step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)
    worker = PlanWorker(process)
    try:
        av = Avoidance(AvoidanceParams(sigma_k=0.0), background=True)
        assert av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats).phase == Phase.TRACK
        _pump_until_solved(worker, av)
        cmd = av.step(0.02, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)
    finally:
        worker.close()
    assert cmd.phase == Phase.TURN and cmd.prediction == inline.prediction


def test_a_plan_under_way_is_dropped_when_the_threat_goes():
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    av = Avoidance(AvoidanceParams(sigma_k=0.0), background=True)
    av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [Threat(P1, 25.0, 1)])
    job = av.waiting()[0]
    cmd = av.step(0.02, own, 0.0, 1.0, (400.0, 0.0), 0.0, [])
    assert cmd.phase == Phase.TRACK and not av.waiting() and av.phase == Phase.TRACK
    job.deliver(job.solve())  # delivered late, to no one: nothing changes
    assert av.step(0.04, own, 0.0, 1.0, (400.0, 0.0), 0.0, []).phase == Phase.TRACK and not av.events


def test_a_reset_drops_a_replan_in_flight_and_the_worker_never_delivers_it():
    """A new track (``start_track``) resets avoidance mid-manoeuvre: the re-plan the worker is solving
    is for the situation before, and must not start a manoeuvre in the new one."""
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    threats = [Threat(P1, 25.0, 1)]
    worker = PlanWorker(process=True)  # a process: the replan and its drop cross the pipe
    try:
        av = Avoidance(AvoidanceParams(sigma_k=0.0, replan_s=0.02), background=True)
        av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)
        _pump_until_solved(worker, av)
        assert av.step(0.02, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats).phase == Phase.TURN
        av.step(0.1, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)  # the re-plan is due: one asked for
        (replan,) = av.waiting()
        worker.pump(av)  # handed to the worker's thread
        av.reset()
        assert not av.waiting()
        worker.pump(av)  # the worker drops what no one waits for
        assert not worker._running
        replan.deliver(replan.solve())  # however late it comes, it is delivered to no one
        cmd = av.step(0.12, own, 0.0, 1.0, (400.0, 0.0), 0.0, [])
    finally:
        worker.close()
    assert cmd.phase == Phase.TRACK and av.phase == Phase.TRACK


def test_paper_law_turns_at_the_yaw_rate_limit_with_u_sign_delta():
    av = Avoidance(AvoidanceParams(method="paper", sigma_k=0.0))
    cmd = av.step(0.0, OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0), 0.0, 1.0, (400.0, 0.0), 0.0, [Threat(P1, 25.0, 1)])
    # dN2/dt > 0 on a collision course (dN/dt = 0, dD/dt < 0): u = +1, to starboard at the limit.
    assert cmd.phase == Phase.TURN and cmd.heading_rad is None
    assert cmd.yaw_rate_radps == pytest.approx(math.radians(10.0))


def test_no_threat_no_manoeuvre_and_disabled_is_inert():
    opening = Threat(Encounter(200.0, math.radians(90.0), 0.5, math.radians(90.0)), 25.0, 1)
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    assert Avoidance().step(0.0, own, 0.3, 1.0, (400.0, 0.0), 0.0, [opening]).heading_rad == 0.3
    off = Avoidance(AvoidanceParams(enabled=False))
    assert off.step(0.0, own, 0.3, 1.0, (400.0, 0.0), 0.0, [Threat(P1, 25.0, 1)]).phase == Phase.TRACK


def _run(name: str, method: str, d_b: float = 25.0, passing: str = "astern", nominal: float | None = None):
    sc = Scenario.load(packaged_scenario(name))
    sc = replace(sc, sim=replace(sc.sim, duration_s=700.0))
    p = AvoidanceParams(method=method, safe_distance_m=d_b, passing=passing, sigma_k=0.0)
    return run_encounter(sc, p, nominal_arrival_s=nominal)


def test_p5_static_object_truth_fed_cpa_within_a_metre_of_d_b():
    r = _run("p5", "constrained")
    assert 25.0 <= r.cpa_m <= 26.0
    assert r.heading_change_deg == pytest.approx(math.degrees(math.asin(25.0 / 150.0)), abs=1.0)
    assert r.arrival_s is not None and abs(r.final_cross_track_m) < 2.0


def test_p1_lead_compensation_removes_the_overshoot_of_the_papers_switch():
    sc = Scenario.load(packaged_scenario("p1"))
    nominal = nominal_arrival(replace(sc, sim=replace(sc.sim, duration_s=700.0)))
    paper = _run("p1", "paper", nominal=nominal)
    lead = _run("p1", "paper_lead", nominal=nominal)
    ours = _run("p1", "constrained", nominal=nominal)
    print(
        f"P1 CPA / time loss: paper {paper.cpa_m:.1f} m {paper.time_loss_s:.1f} s, "
        f"lead {lead.cpa_m:.1f} m {lead.time_loss_s:.1f} s, ours {ours.cpa_m:.1f} m {ours.time_loss_s:.1f} s"
    )
    assert paper.cpa_m > 27.0  # switching when the rate reaches zero overshoots the heading
    assert 25.0 <= lead.cpa_m <= 26.5
    assert 25.0 <= ours.cpa_m <= 26.0
    assert ours.time_loss_s < lead.time_loss_s < paper.time_loss_s  # the mirrored return costs most


def test_a_vehicle_that_stopped_inside_a_slow_contacts_circle_goes_on_around_it():
    """A contact found late, inside D_b and drawing slowly away along the track: the vehicle stops (no
    course keeps D_b), and once the range opens it goes on at cruise around the contact instead of
    waiting behind it for ever."""
    from sitl.contacts import ContactSpec
    from sitl.scenario import SimSpec, TrackSpec, VehicleStart

    sc = Scenario(
        name="slow-ahead",
        vehicle=VehicleStart(speed_mps=1.0),
        track=TrackSpec([(350.0, 0.0)]),
        sim=SimSpec(duration_s=900.0, seed=1),
        contacts=[ContactSpec(1, 20.0, 0.0, 0.0, 0.11, 1.0)],
    )
    r = run_encounter(sc, AvoidanceParams(safe_distance_m=34.0, sigma_k=0.0), tick_hz=10.0)
    assert r.arrival_s is not None and r.arrival_s < 700.0
    assert not r.collision and r.cpa_m > 15.0


def test_a_young_tracks_inflated_circle_does_not_send_the_vehicle_running_alongside_for_ever():
    """P2 with the tracker (seed 4 of the bench): confirmed at 85 m with the CPA's sigma inflating
    D_b to 71 m, a contact faster than us has no course left on the astern side but one that runs
    alongside it, which never passes it; stopping lets it cross ahead at more than D_b."""
    own = OwnMotion(81.0, 0.0, 0.0, 1.0, 0.0)
    young = Threat(Encounter(85.2, math.radians(45.0), 1.1, math.radians(-87.0)), 71.4, 10)
    # At the sprint speed the circles' edge beats stopping (test_a_late_contact_...); without it:
    av = Avoidance(AvoidanceParams(safe_distance_m=50.0, sprint_speed_mps=0.0))
    cmd = av.step(0.0, own, 0.0, 1.0, (200.0, 0.0), 0.0, [young])
    assert cmd.prediction is not None and math.isfinite(cmd.prediction.time_loss_s)
    assert cmd.prediction.cpa_m[10] >= 50.0
    # And the vehicle does stop, heading held: no course keeps the inflated circle stopped, which
    # once sent it escaping at cruise on the course running alongside (the plan's prediction lost).
    assert cmd.prediction.speed_mps == 0.0
    for k in range(1, 4):
        held = av.step(0.1 * k, own, 0.0, 1.0, (200.0, 0.0), 0.0, [young])
        assert held.speed_mps == 0.0 and held.heading_rad == own.heading_rad
        assert held.phase in (Phase.TURN, Phase.CLOSING)


def _plan(params: AvoidanceParams, own: OwnMotion, desired_rad: float, threats: list[Threat]):
    """(side, speed, prediction) of the plan from track following to (350, 0) at 1 m/s."""
    c = best_candidate(own, desired_rad, 1.0, (350.0, 0.0), threats, params, Limits(), {})
    assert c is not None
    return c.plan.side, c.plan.speed_mps, c.plan.prediction


def test_a_plan_short_of_the_circles_at_cruise_is_weighed_at_the_sprint_speed():
    """Campaign seed 803 at 142 s: five contacts, and the best plan at cruise falls 1.7 m short of D_b
    itself and loses 303 s. At 1.3 m/s the other side is short by 1.0 m and loses 49 s: taken (the
    run went from 0.88 to 0.90 D_b). Seed 635 at 123 s: two contacts, D_b kept at cruise but a young
    track's inflated circle 10 m short; the sprint on the configured side is short by less."""
    own = OwnMotion(141.93, 14.89, 0.0942, 1.0026, 0.1745)
    five = [
        Threat(Encounter(73.14, -0.4039, 0.613, 0.5018), 52.11, 1),
        Threat(Encounter(39.05, -1.0256, 0.907, -1.3063), 27.36, 2),
        Threat(Encounter(26.85, -1.1761, 0.965, 2.1174), 30.53, 5),
        Threat(Encounter(81.94, -0.0387, 0.786, -2.5739), 38.88, 10),
        Threat(Encounter(80.68, -0.6510, 1.078, 1.9052), 45.39, 11),
    ]
    plans = {}
    for sprint in (1.3, 0.0):
        plans[sprint] = _plan(
            AvoidanceParams(safe_distance_m=25.90, sprint_speed_mps=sprint), own, -0.0714, five
        )
    (s_fast, v_fast, fast), (s_cruise, v_cruise, cruise) = plans[1.3], plans[0.0]
    assert v_cruise == 1.0 and v_fast == 1.3 and s_fast != s_cruise
    short = {
        k: max(25.90 - 0.5 - min(pr.cpa_m.values()), 0.0) for k, pr in (("fast", fast), ("cruise", cruise))
    }
    assert short["fast"] < short["cruise"] and fast.time_loss_s < cruise.time_loss_s

    own = OwnMotion(123.10, -26.12, -0.2761, 1.0, -0.0036)
    two = [
        Threat(Encounter(56.82, 0.2271, 0.754, -0.3175), 65.72, 6),
        Threat(Encounter(50.73, 0.0551, 0.668, 0.8395), 38.24, 17),
    ]
    for sprint, want in ((1.3, 1.3), (0.0, 1.0)):
        _, speed, pr = _plan(
            AvoidanceParams(safe_distance_m=32.71, sprint_speed_mps=sprint), own, 0.1146, two
        )
        assert speed == want and min(pr.cpa_m.values()) >= 32.71


def test_the_sprint_crosses_ahead_only_of_a_contact_first_reported_late():
    """Tracked P2, bench seed 17: two missed sweeps, the contact confirmed at 63 m with D_b 50 m (61.9
    m inflated). At cruise, astern, only fleeing keeps D_b (176 deg of turn, 50.0 m predicted, and the
    run had 49.2 m). First reported inside 1.5 D_b, that is a late contact: the sprint may cross
    ahead of it, and a 78 deg turn at 1.3 m/s keeps 57.7 m and loses less. The same estimate of a
    contact first reported at 90 m (the SITL's P2 over vcan0) keeps the configured side, as it does
    with ``late_within_db = 0``; with ``passing = "fastest"`` the sprint may cross ahead anyway."""
    own = OwnMotion(97.2, 0.0, 0.0, 1.0, 0.0)
    late = Threat(Encounter(63.34, 0.8003, 1.024, -1.5646), 61.85, 8)
    cmds = {}
    for case, passing, within, first_m in (
        ("late", "astern", 1.5, None),
        ("seen at 90 m", "astern", 1.5, 90.0),
        ("rule off", "astern", 0.0, None),
        ("fastest", "fastest", 1.5, 90.0),
    ):
        av = Avoidance(AvoidanceParams(safe_distance_m=50.0, passing=passing, late_within_db=within))
        if first_m is not None:
            av.state.first_seen_m = {8: first_m}
        cmds[case] = av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [late]).prediction
        assert av.state.first_seen_m == {8: first_m or 63.34}
    for case in ("seen at 90 m", "rule off"):
        kept = cmds[case]
        assert kept.speed_mps == 1.0 and kept.heading_change_deg > 170.0 and 49.5 <= kept.cpa_m[8] < 50.5
    for case in ("late", "fastest"):
        ahead = cmds[case]
        assert ahead.speed_mps == 1.3 and ahead.heading_change_deg < 90.0 and ahead.cpa_m[8] > 55.0
        assert ahead.side == "port" and ahead.time_loss_s < cmds["rule off"].time_loss_s
    # The sprint is only for plans that fall short: P1 at cruise keeps its circle and stays at cruise.
    av = Avoidance(AvoidanceParams(sigma_k=0.0))
    p1 = av.step(0.0, OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0), 0.0, 1.0, (400.0, 0.0), 0.0, [Threat(P1, 25.0, 1)])
    assert p1.speed_mps == 1.0
    with pytest.raises(ValueError):
        AvoidanceParams(sprint_speed_mps=1.6).validate()
    with pytest.raises(ValueError):
        AvoidanceParams(late_within_db=-1.0).validate()


def _under_way(params: AvoidanceParams, phase: Phase, side: int, goal, held_rad, threats, planned_s):
    """An avoidance with a constrained manoeuvre under way at cruise, as a run had it."""
    av = Avoidance(params)
    av.state = ManoeuvreState(
        phase=phase,
        side=side,
        speed_mps=1.0,
        goal=goal,
        held_rad=held_rad,
        threats=threats,
        planned_s=planned_s,
    )
    return av


def _mid_turn(held_deg: float, planned_s: float, track_id: int) -> Avoidance:
    """A starboard manoeuvre under way for ``track_id`` (the state the tracked P2 runs were in)."""
    p = AvoidanceParams(safe_distance_m=50.0)
    return _under_way(p, Phase.TURN, 1, (400.0, 0.0), math.radians(held_deg), (track_id,), planned_s)


def test_a_turn_is_not_reversed_back_through_the_contact():
    """Tracked P2, seed 12 of the bench, at 89.16 s: turning to starboard at the rate limit through
    78.7 deg for 185 deg, a missed sweep has grown the circle (D_b 50 m inflated to 71.7 m, at 71 m
    range), and the edge sought is now 267 deg. The short way there is to port, back through north
    and the contact's bearing (43 deg), which passed at 43 m; going on to starboard keeps D_b."""
    own = OwnMotion(86.906, 4.593, math.radians(78.66), 1.0, math.radians(10.0))
    grown = Threat(Encounter(70.96, math.radians(43.26), 1.009, math.radians(-97.66)), 71.66, 11)
    av = _mid_turn(-174.83, 89.0, 11)
    cmd = av.step(89.16, own, math.radians(-37.4), 1.0, (400.0, 0.0), 4.59, [grown])
    assert cmd.phase in (Phase.TURN, Phase.CLOSING) and cmd.heading_rad is not None
    assert math.remainder(cmd.heading_rad - own.heading_rad, 2 * math.pi) > math.radians(90.0)
    # Decided once per reversal: the next cycle turns on to starboard on the decision kept.
    assert av.state.way == 1
    turned = replace(own, heading_rad=own.heading_rad + math.radians(0.4))
    again = av.step(89.2, turned, math.radians(-37.4), 1.0, (400.0, 0.0), 4.59, [grown])
    assert math.remainder(again.heading_rad - turned.heading_rad, 2 * math.pi) > math.radians(90.0)
    assert av.state.way == 1


def test_a_reversal_weighed_after_the_last_contact_is_gone_goes_back_the_short_way():
    """The threat of a manoeuvre under way can be deleted while the bow swings the long way round
    (heading 150, turning to starboard, the goal north): both ways are still rolled out, against no
    contact at all, and the shorter way back wins. Until 2026-12 scoring them took max() of nothing
    and raised: a 1000-run campaign with threats confirmed on two detections died of it."""
    own = OwnMotion(86.906, 4.593, math.radians(150.0), 1.0, math.radians(10.0))
    av = _mid_turn(-174.83, 89.0, 11)
    cmd = av.step(89.16, own, math.radians(-37.4), 1.0, (400.0, 0.0), 4.59, [])
    assert cmd.heading_rad is not None and av.state.way == -1
    assert math.remainder(cmd.heading_rad - own.heading_rad, 2 * math.pi) < 0  # to port, back to north


def test_a_turn_is_reversed_when_the_short_way_is_the_safer():
    """Tracked P2, seed 17, at 98.88 s: confirmed late (61 m), turning to starboard through 13.9 deg,
    the edge sought has become 269 deg, alongside the contact. Round to starboard that is 254 deg of
    turn; back to port it is 105, and the rollouts say port is the safer."""
    own = OwnMotion(98.868, 0.149, math.radians(13.89), 1.0, math.radians(9.76))
    late = Threat(Encounter(60.85, math.radians(45.75), 1.024, math.radians(-89.65)), 60.62, 8)
    av = _mid_turn(-177.28, 97.2, 8)
    cmd = av.step(98.88, own, math.radians(-1.42), 1.0, (400.0, 0.0), 0.15, [late])
    assert cmd.heading_rad is not None
    assert math.remainder(cmd.heading_rad - own.heading_rad, 2 * math.pi) < math.radians(-90.0)


def test_a_rollout_can_go_on_turning_the_long_way_round():
    """The rollout that weighs a reversal: ``way`` turns on that way while the course sought lies more
    than a right angle the other way, then follows the circles' edge as before."""
    own = OwnMotion(86.906, 4.593, math.radians(78.66), 1.0, math.radians(10.0))
    grown = Threat(Encounter(70.96, math.radians(43.26), 1.009, math.radians(-97.66)), 71.96, 11)
    kw = dict(
        params=AvoidanceParams(safe_distance_m=50.0), limits=Limits(), cruise_mps=1.0, speed_mps=1.0, side=1
    )
    back = rollout(own, (400.0, 0.0), [grown], **kw, held_rad=math.radians(-174.83))
    on = rollout(own, (400.0, 0.0), [grown], **kw, way=1, held_rad=math.radians(-174.83))
    assert on[1][11] > back[1][11] + 10.0  # round to starboard passes far wider
    assert on[2] == pytest.approx(180.0, abs=3.0)  # to the half turn, then back to the track


def test_alongside_a_contact_as_fast_as_we_are_the_re_plan_turns_away_and_holds_until_clear():
    """Campaign seed 429 at 81 s: a contact crossing from port at our speed (estimated 1.02 m/s on
    099, at 54 m; its circle inflated to 52.4 m as it leaves the sonar's sector). The circles' edge
    to starboard runs on 096 beside it, and never ends: it ran so for 180 s, until the track was
    forgotten and the return crossed its path at 20 m of 26. The edge to port turns 179 deg and
    loses minutes. Turning on to about 170 and holding it lets the contact draw ahead, and the way
    back passes astern of it."""
    goal = (350.0, 0.0)
    own = OwnMotion(78.746, 4.589, 1.37268, 1.0, 0.17455)
    seen = Threat(Encounter(53.931, -0.98634, 1.01528, 1.72899), 52.08, 10)
    p = AvoidanceParams(safe_distance_m=26.04)
    av = _under_way(p, Phase.TURN, 1, goal, 1.67642, (10,), 72.9)
    inflated = [replace(seen, d_b_m=seen.d_b_m + p.margin_m)]
    edge = rollout(own, goal, inflated, params=p, limits=av.limits, cruise_mps=1.0, speed_mps=1.0, side=1)
    assert not edge[0] <= p.endless_loss_s  # going on along the edge never ends
    desired = math.atan2(goal[1] - own.east_m, goal[0] - own.north_m)
    cmd = av.step(81.0, own, desired, 1.0, goal, own.east_m, [seen])
    pr = av.prediction
    assert pr is not None and pr.hold_course_rad is not None
    assert 150.0 < math.degrees(pr.hold_course_rad) < 190.0
    assert pr.time_loss_s <= p.endless_loss_s and pr.cpa_m[10] >= seen.d_b_m
    assert any("holds course" in e for e in av.events)
    assert cmd.heading_rad is not None
    assert math.remainder(cmd.heading_rad - pr.hold_course_rad, 2 * math.pi) == pytest.approx(0.0, abs=0.005)
    # Held on the next cycles, not walked back to the circle's edge near 096.
    on = replace(own, heading_rad=own.heading_rad + math.radians(10.0))
    again = av.step(82.0, on, desired, 1.0, goal, own.east_m, [seen])
    assert again.heading_rad == pytest.approx(cmd.heading_rad, abs=1e-6)


def test_a_rollout_that_holds_a_course_keeps_it_until_the_way_back_is_clear():
    """``hold``: the course held is kept while admissible, where the edge would walk back to the
    goal's course; past the contact, straight to the goal."""
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    static = [Threat(Encounter(100.0, 0.0, 0.0, 0.0), 25.3, 1)]
    kw = dict(params=AvoidanceParams(), limits=Limits(), cruise_mps=1.0, speed_mps=1.0, side=1)
    edge = rollout(own, (400.0, 0.0), static, **kw)
    held = rollout(own, (400.0, 0.0), static, **kw, held_rad=math.radians(60.0), hold=True)
    assert edge[2] == pytest.approx(math.degrees(math.asin(25.3 / 100.0)), abs=2.0)
    assert held[2] == pytest.approx(60.0, abs=1.0)
    assert held[1][1] >= 25.3 - 0.5 and edge[0] < held[0] < math.inf


@pytest.mark.parametrize("replan_s", [8.0, 0.0])
def test_a_manoeuvre_that_stops_ending_is_re_planned(replan_s):
    """Passing ahead of a contact first estimated slower than us (0.8 m/s); a sweep later it is
    faster (1.2 m/s), and the ahead side now runs alongside it for ever (the tracked P3 met its
    contact at 0.5-6.4 m so). The re-plan, a sweep into the manoeuvre, lets it cross ahead instead."""
    av = Avoidance(AvoidanceParams(passing="ahead", sigma_k=0.0, replan_s=replan_s))
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    slow = Threat(Encounter(120.0, math.radians(45.0), 0.8, math.radians(270.0)), 25.0, 1)
    first = av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [slow])
    assert first.phase == Phase.TURN and first.prediction is not None and first.prediction.side == "port"
    fast = Threat(Encounter(110.0, math.radians(45.0), 1.2, math.radians(270.0)), 25.0, 1)
    av.events.clear()
    early = av.step(4.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [fast])
    assert early.prediction == first.prediction and not any("re-plan" in e for e in av.events)
    cmd = av.step(8.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [fast])
    if replan_s == 0.0:
        assert cmd.prediction == first.prediction and cmd.heading_rad < math.radians(-60.0)
        return
    assert any(e.startswith("Avoidance re-plan") for e in av.events)
    assert cmd.prediction is not None and cmd.prediction != first.prediction
    assert math.isfinite(cmd.prediction.time_loss_s) and cmd.prediction.cpa_m[1] >= 25.0
    assert cmd.speed_mps < 1.0 or cmd.prediction.side != "port"


def test_a_re_plan_runs_in_the_background_like_the_first_plan():
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    slow = Threat(Encounter(120.0, math.radians(45.0), 0.8, math.radians(270.0)), 25.0, 1)
    fast = Threat(Encounter(110.0, math.radians(45.0), 1.2, math.radians(270.0)), 25.0, 1)
    worker = PlanWorker()
    try:
        av = Avoidance(AvoidanceParams(passing="ahead", sigma_k=0.0), background=True)
        av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [slow])
        _pump_until_solved(worker, av)
        first = av.step(0.02, own, 0.0, 1.0, (400.0, 0.0), 0.0, [slow])
        held = av.step(8.1, own, 0.0, 1.0, (400.0, 0.0), 0.0, [fast])
        assert av.waiting() and held.prediction == first.prediction
        _pump_until_solved(worker, av)
        cmd = av.step(8.2, own, 0.0, 1.0, (400.0, 0.0), 0.0, [fast])
    finally:
        worker.close()
    assert not av.waiting() and cmd.prediction != first.prediction
    assert any(e.startswith("Avoidance re-plan") for e in av.events)


def test_a_return_that_would_pass_inside_d_b_is_re_planned():
    """Campaign seed 369 at 121 s: the manoeuvre for contact 1 is passed and the vehicle is on its way
    back to the track, following the edge of the circles on the starboard side, when contacts of a
    group ahead close in; going on that way is predicted 3 m inside D_b. The return is planned again
    (it was only for the turn and the parallel closing: this run came within 0.29 D_b)."""
    d_b = 30.96
    own = OwnMotion(111.95, 36.19, 1.4022, 1.0, 0.0254)
    threats = [
        Threat(Encounter(48.64, -2.1158, 0.474, 1.9267), 36.94, 1),
        Threat(Encounter(48.30, -1.1775, 0.574, 2.3283), 33.40, 4),
        Threat(Encounter(42.36, -1.1724, 1.042, 1.4874), 61.93, 5),
        Threat(Encounter(62.57, -1.0281, 0.641, 1.7206), 33.32, 6),
        Threat(Encounter(47.37, -2.1155, 0.496, 1.8312), 37.16, 8),
        Threat(Encounter(77.58, -0.0700, 0.421, -1.8523), 34.70, 12),
    ]
    goal = (350.0, 0.0)
    params = AvoidanceParams(safe_distance_m=d_b)
    for replan_s in (8.0, 0.0):
        # The state at that moment: returning, on the starboard side, at cruise.
        av = _under_way(replace(params, replan_s=replan_s), Phase.RETURN, 1, goal, 1.4378, (1,), 100.0)
        _, cpas, _ = rollout(
            own, goal, threats, params=av.params, limits=av.limits, cruise_mps=1.0, speed_mps=1.0, side=1
        )
        assert min(cpas.values()) < d_b - 1.0  # going on is predicted inside D_b
        cmd = av.step(121.0, own, -1.4065, 1.0, goal, 36.19, threats)
        replanned = any(e.startswith("Avoidance re-plan") for e in av.events)
        assert replanned == (replan_s > 0)
        if replanned:
            assert cmd.prediction is not None and min(cmd.prediction.cpa_m.values()) >= d_b - 0.5


def test_a_return_is_not_re_planned_only_because_it_is_predicted_never_to_end():
    """Campaign seed 242 at 379 s (a parallel encounter): on the way back, a young track 35 m ahead
    runs on at 1.4 m/s, and following its circle's edge is predicted never to reach the goal, though
    inside no D_b. In the return that alone does not re-plan: taken, the plan to stop and let it by
    cost 196 s against 35 s for going on."""
    d_b = 16.73
    own = OwnMotion(345.71, -86.72, -0.8668, 1.0, -0.0006)
    threats = [
        Threat(Encounter(133.73, 2.1672, 0.378, 0.4400), 33.46, 6),
        Threat(Encounter(35.22, 0.1735, 1.403, -1.1374), 33.46, 51),
    ]
    goal = (350.0, 0.0)
    av = _under_way(AvoidanceParams(safe_distance_m=d_b), Phase.RETURN, -1, goal, -0.8662, (6,), 360.0)
    loss, cpas, _ = rollout(
        own, goal, threats, params=av.params, limits=av.limits, cruise_mps=1.0, speed_mps=1.0, side=-1
    )
    assert not math.isfinite(loss) and min(cpas.values()) >= d_b  # never ends, keeps D_b
    desired = math.atan2(goal[1] - own.east_m, goal[0] - own.north_m)
    plan = best_candidate(own, desired, 1.0, goal, threats, av.params, av.limits, {})
    assert plan is not None and math.isfinite(plan.plan.prediction.time_loss_s)  # a plan that ends exists
    cmd = av.step(379.1, own, 1.5017, 1.0, goal, -86.72, threats)
    assert not any(e.startswith("Avoidance re-plan") for e in av.events)
    assert cmd.phase == Phase.RETURN


def test_a_return_beside_a_contact_astern_that_keeps_pace_is_re_planned_on_never_ending():
    """Campaign seed 243 at 227 s: on the way back, a contact at our speed (1.01 m/s on 114) is 43 m
    off, abaft the port beam; following its circle's edge runs beside it on 112 and never ends. The
    return went on so for 170 s, the contact out of the sonar's sector, until its track was
    forgotten, and the way back crossed its path at 11 m of 24. A contact astern that keeps pace
    makes "never ends" count in the return: the plan that ends (to port, behind it) is taken."""
    d_b = 24.41
    margin = AvoidanceParams().margin_m
    own = OwnMotion(199.600, 34.098, 1.17948, 1.0, 0.17457)
    seen = [
        (114.831, -2.29781, 0.51519, -1.54802, 49.119, 4),
        (115.282, -2.47178, 0.71283, -2.49510, 49.119, 24),
        (52.451, -1.65506, 0.84263, -2.22111, 29.735, 35),
        (42.740, -0.85191, 1.01436, 1.98673, 39.832, 47),
    ]
    threats = [Threat(Encounter(d, b, v, c), r - margin, i) for d, b, v, c, r, i in seen]
    goal = (350.0, 0.0)
    av = _under_way(
        AvoidanceParams(safe_distance_m=d_b), Phase.RETURN, 1, goal, 1.94626, (4, 24, 35, 47), 218.8
    )
    inflated = [replace(t, d_b_m=t.d_b_m + margin) for t in threats]
    edge = rollout(
        own, goal, inflated, params=av.params, limits=av.limits, cruise_mps=1.0, speed_mps=1.0, side=1
    )
    assert not math.isfinite(edge[0]) and min(edge[1][i] for i in (4, 24, 35)) >= d_b
    desired = math.atan2(goal[1] - own.east_m, goal[0] - own.north_m)
    av.step(226.9, own, desired, 1.0, goal, own.east_m, threats)
    assert any(e.startswith("Avoidance re-plan: port") for e in av.events)
    pr = av.prediction
    assert pr is not None and pr.time_loss_s <= av.params.endless_loss_s and pr.cpa_m[47] >= d_b


def test_a_new_contact_on_the_way_back_is_planned_for_at_once_on_time_loss_too():
    """Campaign seed 579 at 146 s: returning from a starboard manoeuvre for contact 3, a second
    contact (11) is confirmed 90 m off the port bow, faster than us, and forbids the way back. Going
    on along the starboard side's edge runs alongside it for ever (predicted never to end, 34 m from
    it against its inflated 40 m): held to that side, this run met it at 9.9 m 500 s later. A new
    contact is a new encounter: it is planned for at once, not at the re-plan timer, and on every
    key, time loss included; a contact already planned for is not."""
    d_b = 20.04
    own = OwnMotion(137.29, 21.41, -0.1003, 1.0, 0.0)
    threats = [
        Threat(Encounter(49.84, -2.2576, 0.834, -2.0770), 27.85, 3),
        Threat(Encounter(90.39, -0.7751, 1.084, 1.3732), 40.08, 11),
    ]
    goal = (350.0, 0.0)
    for known in ((3,), (3, 11)):
        p = AvoidanceParams(safe_distance_m=d_b)
        av = _under_way(p, Phase.RETURN, 1, goal, -0.1003, known, 145.8)  # the timer is not due
        margin = [replace(t, d_b_m=t.d_b_m + av.params.margin_m) for t in threats]
        loss, cpas, _ = rollout(
            own, goal, margin, params=av.params, limits=av.limits, cruise_mps=1.0, speed_mps=1.0, side=1
        )
        assert not math.isfinite(loss) and cpas[11] >= d_b  # going on: never ends, outside D_b
        cmd = av.step(145.9, own, -1.2976, 1.0, goal, 21.41, threats)
        replanned = any(e.startswith("Avoidance re-plan") for e in av.events)
        assert replanned == (known == (3,))
        if replanned:
            pr = cmd.prediction
            assert pr is not None and pr.side == "port" and math.isfinite(pr.time_loss_s)
            assert min(pr.cpa_m.values()) >= d_b and cmd.heading_rad < own.heading_rad
            assert set(av.state.threats) == {3, 11}


def test_a_return_with_the_way_back_clear_goes_straight_back_across_a_forbidden_band():
    """Campaign seed 740 at 225 s: returning on 114 deg, on the track already, with the goal's course
    (000) admissible, but the courses 074-083 and 109-113 forbidden between the two (contacts 60-70
    deg off, 94 and 105 m away). The rollout that chose the plan turns straight through them, as
    holding one of those courses for seconds costs no D_b; the executor held to what it could reach
    without crossing one and ran east beside the contacts for 400 s, never arriving."""
    own = OwnMotion(32.0, 0.2, math.radians(114.0), 1.0, 0.0)
    goal = (350.0, 0.0)
    threats = [
        Threat(Encounter(94.0, math.radians(64.0), 0.95, math.radians(122.0)), 41.3, 17),
        Threat(Encounter(105.0, math.radians(48.0), 0.76, math.radians(91.0)), 24.4, 3),
    ]
    params = AvoidanceParams(safe_distance_m=20.5)
    courses = np.radians(np.arange(0.0, 360.0, 0.25))
    ok, _, _ = admissible(courses, 1.0, threats, params.horizon_s)
    assert ok[0] and not ok[int(78 / 0.25)] and ok[int(100 / 0.25)]  # a band between held and goal
    _, cpas, _ = rollout(
        own,
        goal,
        threats,
        params=params,
        limits=Avoidance(params).limits,
        cruise_mps=1.0,
        speed_mps=1.0,
        side=1,
    )
    assert min(cpas[t.track_id] - t.d_b_m for t in threats) > 0  # the way straight back keeps them
    av = _under_way(params, Phase.RETURN, 1, goal, math.radians(114.0), (3, 17), 220.0)
    cmd = av.step(225.0, own, 0.0, 1.0, goal, 0.2, threats)
    assert cmd.phase == Phase.TRACK and cmd.heading_rad == pytest.approx(0.0, abs=1e-9)
    # Off the track, the same: the command is the goal's course, not the held side of the band.
    av = _under_way(params, Phase.RETURN, 1, goal, math.radians(114.0), (3, 17), 220.0)
    off = OwnMotion(32.0, 20.0, math.radians(114.0), 1.0, 0.0)
    cmd = av.step(225.0, off, 0.0, 1.0, goal, 20.0, threats)
    back = math.atan2(goal[1] - off.east_m, goal[0] - off.north_m)
    assert cmd.phase == Phase.RETURN and cmd.heading_rad == pytest.approx(back, abs=math.radians(0.3))


def test_a_manoeuvre_predicted_to_lose_minutes_counts_as_one_that_never_ends():
    """Campaign seed 803 at 200 s: the vehicle runs on 105 deg ahead of contact 10, which follows on
    nearly the same course, faster (1.21 m/s). Going on (astern of contact 1, as configured) is
    predicted to end, but after 584 s; passing the other way round ends in 62 s, every CPA above its
    inflated circle. Counted as ending, the run went on for 250 s, the contact astern and out of the
    sonar's sector, lost its track, and turned back into it (CPA 0.1 D_b)."""
    own = OwnMotion(160.75, 64.55, 1.8384, 1.000, 0.0006)
    threats = [
        Threat(Encounter(93.82, -0.8013, 0.558, 0.5741), 32.03, 1),
        Threat(Encounter(117.08, -1.4943, 0.913, -1.3458), 32.77, 2),
        Threat(Encounter(80.36, -1.0448, 0.768, -2.4984), 32.74, 9),
        Threat(Encounter(64.63, -0.9091, 1.209, 1.7354), 51.81, 10),
    ]
    goal = (350.0, 0.0)
    for endless in (180.0, math.inf):  # the default, and the rule before
        params = AvoidanceParams(safe_distance_m=25.90, endless_loss_s=endless)
        av = _under_way(params, Phase.CLOSING, 1, goal, 1.8403, (1, 2, 9, 10), 194.5)
        loss, _, _ = rollout(
            own, goal, threats, params=params, limits=av.limits, cruise_mps=1.0, speed_mps=1.0, side=1
        )
        assert 180.0 < loss < math.inf
        cmd = av.step(202.6, own, -1.4781, 1.0, goal, 64.55, threats)
        replanned = any(e.startswith("Avoidance re-plan") for e in av.events)
        assert replanned == (endless == 180.0)
        if replanned:
            pr = cmd.prediction
            assert pr is not None and pr.time_loss_s < 180.0
            assert all(pr.cpa_m[t.track_id] >= t.d_b_m for t in threats if t.track_id in pr.cpa_m)
    with pytest.raises(ValueError):
        AvoidanceParams(endless_loss_s=0.0).validate()
