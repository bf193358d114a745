"""The contact tracker against hand-computed equations, and on simulated detections."""

import copy
import math

import numpy as np
import pytest

from estimation.contacts import (
    estimate,
    kinematics_jacobian,
    kinematics_jacobian_numeric,
    relative_kinematics,
)
from estimation.coverage import SectorCoverage
from estimation.models import (
    Detection,
    check_covariance,
    initial_state,
    innovation,
    jacobian,
    measure,
    transition,
)
from estimation.params import TrackerParams
from estimation.tracker import Tracker

ONE_DEG = math.radians(1.0)
EVERYWHERE = SectorCoverage(0.0, 0.0, 0.0, 0.0, math.pi, 1e6)
NOWHERE = SectorCoverage(0.0, 0.0, 0.0, 0.0, math.pi, 0.0)


def det(r, b, *, t=0.0, own=(0.0, 0.0, 0.0), sr=0.5, sb=ONE_DEG):
    return Detection(
        stamp_s=t,
        range_m=r,
        bearing_rad=b,
        strength=1.0,
        own_north_m=own[0],
        own_east_m=own[1],
        own_heading_rad=own[2],
        range_sigma_m=sr,
        bearing_sigma_rad=sb,
        heading_sigma_rad=0.0,
    )


def test_measurement_and_jacobian_by_hand():
    x = np.array([30.0, 40.0, 0.0, 0.0])
    d = det(0, 0, own=(0.0, 0.0, math.radians(10.0)))
    assert measure(x, d) == pytest.approx([50.0, math.atan2(40, 30) - math.radians(10.0)])
    assert jacobian(x, d) == pytest.approx(np.array([[0.6, 0.8, 0, 0], [-40 / 2500, 30 / 2500, 0, 0]]))


def test_transition_is_the_exact_white_acceleration_model():
    F, Q = transition(2.0, 0.1)
    assert F[0, 2] == 2.0 and F[1, 3] == 2.0
    assert (
        Q[0, 0] == pytest.approx(0.01 * 8 / 3)
        and Q[0, 2] == pytest.approx(0.01 * 2)
        and Q[2, 2] == pytest.approx(0.02)
    )


def test_relative_kinematics_head_on():
    own = np.array([0.0, 0.0, 1.0, 0.0])
    k = relative_kinematics(np.array([100.0, 0.0, -1.0, 0.0]), own)
    D, N, V, psi, Ddot, Ndot, cpa, tcpa = k
    assert (D, N, V, abs(psi), Ddot, Ndot, cpa, tcpa) == pytest.approx((100, 0, 1, math.pi, -2, 0, 0, 50))


def test_relative_kinematics_abeam_and_opening():
    own = np.array([0.0, 0.0, 1.0, 0.0])
    D, N, V, _, Ddot, Ndot, cpa, tcpa = relative_kinematics(np.array([0.0, 100.0, 0.0, 0.0]), own)
    assert (D, N, V, Ddot, Ndot, cpa, tcpa) == pytest.approx((100, math.pi / 2, 0, 0, 0.01, 100, 0))


def test_collision_course_has_zero_bearing_rate_and_cpa():
    # The paper's P1: own north at 1 m/s, contact at (141.42, 141.42) heading west at 1 m/s.
    own = np.array([0.0, 0.0, 1.0, 0.0])
    x = np.array([141.42, 141.42, 0.0, -1.0])
    _, _, _, _, Ddot, Ndot, cpa, tcpa = relative_kinematics(x, own)
    assert Ndot == pytest.approx(0.0, abs=1e-12) and cpa == pytest.approx(0.0, abs=1e-6)
    assert tcpa == pytest.approx(141.42) and Ddot == pytest.approx(-math.sqrt(2))


def test_estimate_sigmas_match_the_analytic_propagation():
    own = np.array([0.0, 0.0, 1.0, 0.0])
    tracker = Tracker()
    t = tracker.initiate(det(50.0, math.atan2(40, 30)))
    e = estimate(t, own)
    g_d = np.array([0.6, 0.8, 0, 0])
    g_n = np.array([-40 / 2500, 30 / 2500, 0, 0])
    assert e.sigma["distance_m"] == pytest.approx(math.sqrt(g_d @ t.cov @ g_d), rel=1e-5)
    assert e.sigma["bearing_rad"] == pytest.approx(math.sqrt(g_n @ t.cov @ g_n), rel=1e-5)
    assert e.sigma["distance_m"] == pytest.approx(0.5, rel=1e-6)  # initial: the range noise itself


def test_initial_covariance_is_the_polar_conversion():
    x, P = initial_state(det(100.0, 0.0), 1.5)
    assert x == pytest.approx([100, 0, 0, 0])
    assert P[0, 0] == pytest.approx(0.25) and P[1, 1] == pytest.approx((100 * math.radians(1.0)) ** 2)


def simulate(tracker, *, scans=40, period=4.0, seed=1, clutter=0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(scans):
        t = k * period
        own = np.array([t * 1.0, 0.0, 1.0, 0.0])
        truth = np.array([141.42 - 0.0 * t, 141.42 - 1.0 * t, 0.0, -1.0])
        dn, de = truth[0] - own[0], truth[1] - own[1]
        dets = [
            det(
                math.hypot(dn, de) + rng.normal(0, 0.5),
                math.atan2(de, dn) + rng.normal(0, math.radians(1)),
                t=t,
                own=(own[0], own[1], 0.0),
            )
        ]
        for _ in range(clutter):
            dets.append(det(rng.uniform(5, 120), rng.uniform(-1, 1), t=t, own=(own[0], own[1], 0.0)))
        confirmed = tracker.step(t, dets)
        out.append((t, own, truth, confirmed))
    return out


def test_collision_course_contact_is_confirmed_fast_and_converges():
    tracker = Tracker()
    run = simulate(tracker)
    first = next(k for k, (_, _, _, c) in enumerate(run) if c)
    assert first <= 3  # confirmed by the fourth scan (track score; 4 of 5 gives the fourth)
    _, own, truth, confirmed = run[-1]
    (track,) = confirmed
    e = estimate(track, own)
    true_k = relative_kinematics(truth, own)
    assert abs(e.speed_mps - 1.0) < 3 * e.sigma["speed_mps"] + 1e-9
    assert abs(math.remainder(e.course_rad - true_k[3], 2 * math.pi)) < 3 * e.sigma["course_rad"]
    assert abs(e.distance_m - true_k[0]) < 3 * e.sigma["distance_m"]


@pytest.mark.parametrize("kind", ["ekf", "imm"])
def test_clutter_does_not_become_confirmed_tracks(kind):
    tracker = Tracker(TrackerParams(filter=kind))
    run = simulate(tracker, clutter=3, seed=4)
    assert all(len(c) == 1 for _, _, _, c in run[5:])


def test_covariance_stays_healthy_over_many_random_updates():
    rng = np.random.default_rng(9)
    tracker = Tracker(TrackerParams(delete_misses=10**9, max_position_sigma_m=1e9))
    track = tracker.initiate(det(60.0, 0.3))
    tracker.tracks = [track]
    t = 0.0
    for _ in range(20_000):
        t += rng.uniform(0.01, 10.0)
        tracker.predict(track, t)
        d = det(
            rng.uniform(0.5, 300.0),
            rng.uniform(-math.pi, math.pi),
            t=t,
            own=(rng.normal(0, 50), rng.normal(0, 50), rng.uniform(-math.pi, math.pi)),
            sr=rng.uniform(0.01, 5.0),
            sb=rng.uniform(1e-4, 0.2),
        )
        tracker.update(track, d)
        P = track.cov
        assert np.all(np.isfinite(P)) and np.allclose(P, P.T)
        check_covariance(P)


def test_ekf_and_ukf_agree_on_a_near_linear_case():
    """Far contact, small noise: range-bearing is nearly linear there, so the two filters must agree."""
    out = {}
    for kind in ("ekf", "ukf"):
        tracker = Tracker(TrackerParams(filter=kind))
        track = tracker.initiate(det(800.0, 0.2, sr=0.5, sb=math.radians(0.2)))
        for k in range(1, 6):
            tracker.predict(track, 4.0 * k)
            tracker.update(
                track, det(800.0 - 4.0 * k, 0.2 + 1e-4 * k, t=4.0 * k, sr=0.5, sb=math.radians(0.2))
            )
        out[kind] = (track.x.copy(), track.cov.copy())
    (xe, Pe), (xu, Pu) = out["ekf"], out["ukf"]
    assert np.allclose(xe[:2], xu[:2], atol=0.05) and np.allclose(xe[2:], xu[2:], atol=0.005)
    assert np.allclose(np.sqrt(np.diag(Pe)), np.sqrt(np.diag(Pu)), rtol=0.02)


@pytest.mark.parametrize("kind", ["ukf", "imm"])
def test_ukf_and_imm_trackers_converge_on_the_collision_course(kind):
    tracker = Tracker(TrackerParams(filter=kind))
    run = simulate(tracker)
    _, own, truth, confirmed = run[-1]
    (track,) = confirmed
    e = estimate(track, own)
    assert abs(e.speed_mps - 1.0) < 3 * e.sigma["speed_mps"]
    assert (
        abs(math.remainder(e.course_rad - relative_kinematics(truth, own)[3], 2 * math.pi))
        < 3 * e.sigma["course_rad"]
    )


def crossing_scans(pattern, *, period=8.0, seed=3, lag=0.0):
    """Scans of the collision-course contact in which it is detected where ``pattern`` says 1: the
    ping at k * period, the sweep ending ``lag`` seconds later."""
    rng = np.random.default_rng(seed)
    for k, hit in enumerate(pattern):
        t = k * period
        own = (t * 1.0, 0.0, 0.0)
        truth = (141.42, 141.42 - 1.0 * t)
        dn, de = truth[0] - own[0], truth[1] - own[1]
        dets = []
        if hit == "1":
            r = math.hypot(dn, de) + rng.normal(0, 0.3)
            dets.append(det(r, math.atan2(de, dn) + rng.normal(0, ONE_DEG), t=t, own=own, sr=0.3))
        yield t + lag, dets


@pytest.mark.parametrize("pattern", ["1101011", "11010101", "10101011"])
def test_track_score_confirms_through_misses_where_4_of_5_never_does(pattern):
    """Single misses between detections (P_d = 0.8) never give 4 hits in 5 scans here; the score does
    not care where the misses fall."""
    confirmed_at = {}
    for rule in ("score", "m_of_n"):
        tracker = Tracker(TrackerParams(confirmation=rule))
        for k, (t, dets) in enumerate(crossing_scans(pattern)):
            if tracker.step(t, dets) and rule not in confirmed_at:
                confirmed_at[rule] = k
    assert "m_of_n" not in confirmed_at
    assert "score" in confirmed_at


def test_track_score_adds_the_log_likelihood_ratio_of_each_hit_and_miss():
    p = TrackerParams(filter="ekf")
    scans = list(crossing_scans("1101"))
    tracker = Tracker(p)
    tracker.step(*scans[0])
    (track,) = tracker.tracks
    assert track.score == 0.0
    t1, (d1,) = scans[1]
    probe = copy.deepcopy(tracker)
    probe.predict(probe.tracks[0], d1.stamp_s)
    y, S = innovation(probe.tracks[0].x, probe.tracks[0].cov, d1)
    nis = float(y @ np.linalg.solve(S, y))
    tracker.step(t1, [d1])
    track = next(t for t in tracker.tracks if t.track_id == 1)
    expected = (
        math.log(p.design_p_detect / p.clutter_density_per_m_rad)
        - math.log(2 * math.pi)
        - 0.5 * math.log(np.linalg.det(S))
        - 0.5 * nis
    )
    assert track.score == pytest.approx(expected, rel=1e-9)
    tracker.step(*scans[2])  # a miss: ln(1 - P_d)
    assert track.score == pytest.approx(expected + math.log(1 - p.design_p_detect), rel=1e-9)
    before = track.score
    tracker.step(*scans[3])
    # The third detection, predicted with a velocity, is worth more than the second.
    assert track.score - before > expected > 0


def test_a_second_detection_also_starts_its_own_track_a_later_one_does_not():
    """A one-detection track has no velocity, so a false echo's fresh track can take a contact's
    second detection: that detection also starts a track of its own. A detection given to a track
    with a velocity (two or more detections) starts nothing."""
    scans = list(crossing_scans("111"))
    tracker = Tracker()
    tracker.step(*scans[0])
    tracker.step(*scans[1])
    assert sorted(sum(t.hits) for t in tracker.tracks) == [1, 2]
    assert {t.stamp_s for t in tracker.tracks if sum(t.hits) == 1} == {scans[1][1][0].stamp_s}
    tracker.step(*scans[2])
    assert sorted(t.hits for t in tracker.tracks) == [[True, False], [True, True, True]]


def test_a_track_with_a_velocity_is_assigned_before_a_one_detection_track():
    """A contact closes 3 m in one scan and then stops. Its third detection is nearer, by NIS + log
    det S, to the fresh track its second detection started (which sits on it) than to the track that
    holds its first two (whose two-point velocity overshoots). The track with the history keeps it."""
    tracker = Tracker()
    tracker.step(0.0, [det(100.0, 0.0, t=0.0)])
    tracker.step(3.0, [det(97.0, 0.0, t=3.0)])
    third = det(97.0, 0.0, t=6.0)
    costs = {}
    for t in tracker.tracks:
        c = copy.deepcopy(t)
        tracker.predict(c, third.stamp_s)
        y, S = innovation(c.x, c.cov, third)
        costs[sum(t.hits)] = float(y @ np.linalg.solve(S, y)) + math.log(np.linalg.det(S))
    assert costs[1] < costs[2] < tracker.gate  # alone on cost the fresh track would win
    tracker.step(6.0, [third])
    assert sorted(t.hits for t in tracker.tracks) == [[True, False], [True, True, True]]


def test_one_detection_track_is_not_dropped_by_its_speed_prior_before_its_second_miss():
    """A sweep ends up to a period after its ping: after one miss a one-detection track has coasted
    nearly two periods on a 1.5 m/s (per axis) speed prior, past the covariance limit, and must still
    live."""
    scans = list(crossing_scans("101", period=8.1, lag=7.0))
    p = TrackerParams(initial_speed_sigma_mps=1.5)
    tracker = Tracker(p)
    for t, dets in scans[:2]:
        tracker.step(t, dets)
    (track,) = tracker.tracks
    assert math.sqrt(track.cov[0, 0] + track.cov[1, 1]) > p.max_position_sigma_m
    tracker.step(*scans[2])
    assert any(sum(t.hits) == 2 for t in tracker.tracks)


def _confirmed_crossing(p):
    tracker = Tracker(p)
    for t, dets in crossing_scans("11111"):
        tracker.step(t, dets)
    (track,) = tracker.tracks
    assert track.confirmed
    return tracker


def test_a_confirmed_contact_outside_the_sector_coasts_to_the_longer_limit():
    p = TrackerParams()
    # Seven empty sweeps: misses count only where the sonar could have seen the contact.
    for coverage, survives in ((EVERYWHERE, False), (NOWHERE, True)):
        tracker = _confirmed_crossing(p)
        for k in range(5, 12):
            tracker.step(k * 8.0, [], coverage)
        assert bool(tracker.tracks) == survives
    tracker = _confirmed_crossing(p)
    k, sigma = 5, 0.0
    while tracker.tracks:
        sigma = math.sqrt(tracker.tracks[0].cov[0, 0] + tracker.tracks[0].cov[1, 1])
        assert sigma <= p.max_coast_sigma_m
        tracker.step(k * 8.0, [], NOWHERE)
        k += 1
    assert sigma > p.max_position_sigma_m  # it outlived the in-coverage limit


def test_a_track_that_would_pass_inside_the_safe_distance_confirms_on_weaker_evidence():
    """10101 on the collision course scores between the threat threshold (alpha 0.2) and the normal
    one (alpha 0.01) at its third detection: it confirms there when its CPA from the own ship, less
    2 sigma, is inside the safe distance, and not when the own ship would pass far from it or is not
    given. Two detections never do, whatever their score: their velocity is mostly the prior's."""
    p = TrackerParams()

    def run(pattern, own_velocity, distance_m=25.0):
        tracker = Tracker(p)
        for t, dets in crossing_scans(pattern):
            own = None if own_velocity is None else np.array([t, 0.0, own_velocity, 0.0])
            tracker.step(t, dets, None, own, distance_m)
        return min(tracker.tracks, key=lambda tr: tr.track_id)

    on_course = run("10101", 1.0)
    assert p.threat_confirm_score <= on_course.score < p.confirm_score
    assert on_course.confirmed
    assert not run("10101", None).confirmed
    assert not run("10101", 0.0).confirmed  # at a standstill: it would pass about 80 m ahead
    pair = run("11", 1.0)
    assert pair.score >= p.threat_confirm_score and not pair.confirmed


def test_track_score_parameters_are_validated():
    with pytest.raises(ValueError):
        TrackerParams(confirmation="2-of-3").validate()
    with pytest.raises(ValueError):
        TrackerParams(false_track_probability=0.0).validate()
    with pytest.raises(ValueError):
        TrackerParams(max_coast_sigma_m=10.0).validate()
    p = TrackerParams()
    assert p.confirm_score == pytest.approx(math.log(0.99 / 1e-2))
    assert p.drop_score == pytest.approx(math.log(0.01 / 0.99))
    assert p.threat_confirm_score == pytest.approx(math.log(0.99 / 0.2))
    with pytest.raises(ValueError):
        TrackerParams(threat_false_track_probability=1e-3).validate()
    with pytest.raises(ValueError):
        TrackerParams(threat_min_hits=1).validate()


@pytest.mark.parametrize(
    "x,own",
    [
        ((141.42, 131.42, 0.0, -1.0), (0.0, 0.0, 1.0, 0.0)),  # P1 displaced: CPA 7 m
        ((150.0, 20.0, 0.3, 0.0), (0.0, 0.0, 1.0, 0.0)),  # overtaking, CPA ahead
        ((-40.0, 60.0, 0.2, 0.9), (5.0, -3.0, 0.7, 0.4)),  # abaft the beam, opening: TCPA clamped
        ((80.0, -30.0, -0.5, 0.6), (10.0, 2.0, 0.0, 1.2)),
    ],
)
def test_kinematics_jacobian_closed_form_matches_central_differences(x, own):
    x, own = np.array(x), np.array(own)
    assert np.allclose(kinematics_jacobian(x, own), kinematics_jacobian_numeric(x, own), atol=1e-6, rtol=1e-5)


def test_cpa_sigma_on_a_collision_course_is_the_miss_distance_spread():
    """At CPA = 0 |r| has no gradient (central differences give about 0, a false certainty); the
    closed form takes the signed miss distance's, whose spread is the CPA's."""
    x, own = np.array([141.42, 141.42, 0.0, -1.0]), np.array([0.0, 0.0, 1.0, 0.0])
    g = kinematics_jacobian(x, own)[6]
    # A 1 m shift across the line of sight moves the miss distance by cos 45 deg... of either axis.
    assert np.allclose(np.abs(g[:2]), [math.sqrt(0.5), math.sqrt(0.5)])
    assert np.abs(g[2:]).max() > 50  # and a 1 m/s velocity error by about TCPA x sin 45 deg
    assert np.abs(kinematics_jacobian_numeric(x, own)[6, :2]).max() < 1e-3


def test_sector_coverage_probability_and_covers():
    sweep = SectorCoverage(0.0, 0.0, math.radians(30.0), 0.0, math.radians(60.0), 120.0)
    cov = np.diag([4.0, 4.0, 0.1, 0.1])

    def at(b_deg, r=50.0):
        return np.array([r * math.cos(math.radians(b_deg)), r * math.sin(math.radians(b_deg)), 0, 0])

    assert sweep.probability(at(30.0), cov) == pytest.approx(1.0, abs=1e-6)
    assert sweep.probability(at(90.0), cov) == pytest.approx(0.5, abs=1e-6)  # on the edge
    assert sweep.probability(at(30.0, 120.0), cov) == pytest.approx(0.5, abs=1e-6)  # at full range
    assert sweep.probability(at(-60.0), cov) < 1e-6  # abeam to port of a bow at 30 deg
    assert sweep.covers(at(88.0)) is False  # inside the sector, but within the turn margin
    assert sweep.covers(at(80.0)) and not sweep.covers(at(30.0, 130.0))


def test_a_coasting_track_abeam_does_not_take_a_false_echo_inside_the_sector():
    """A confirmed contact left abeam after a turn coasts with a growing covariance. A false echo
    inside the sector but inside that track's gate is not an update of it: the sweep could hardly
    have seen the contact there."""
    p = TrackerParams()
    sweep = SectorCoverage(0.0, 0.0, 0.0, 0.0, math.radians(60.0), 120.0)
    results = {}
    for coverage in (None, sweep):
        tracker = Tracker(p)
        x = np.array([0.0, -40.0, 0.0, 0.0])  # abeam to port, 40 m
        track = tracker.initiate(det(40.0, -math.pi / 2))
        track.set_state(x, np.diag([60.0, 60.0, 0.3, 0.3]))
        track.confirmed, track.hits = True, [True] * 6
        tracker.tracks = [track]
        echo = det(38.0, math.radians(-59.0), t=1.0)
        y, S = innovation(track.x, track.cov, echo)
        assert float(y @ np.linalg.solve(S, y)) < tracker.gate  # the plain gate lets it in
        tracker.step(1.0, [echo], coverage)
        results[coverage is None] = sum(track.hits)
        assert track in tracker.tracks
    assert results == {True: 7, False: 6}


def test_a_track_with_a_wide_covariance_takes_an_echo_only_where_it_beats_a_false_one():
    """A contact tracked from three detections, then out of the sector for minutes, comes back into
    view with a position sigma of 40 m per axis. A false echo 67 m off its mean is inside the
    chi-square gate, but it is likelier a false echo with the contact missed (P_d N(y; 0, S) below
    lambda (1 - P_d)), and is not taken: taken, it drags the track off the contact (campaign seed
    460 hit the contact that way). The contact's own echo, 18 m off, is still taken."""
    p = TrackerParams()
    results = {}
    for north, east in ((30.0, -30.0), (80.0, -15.0)):
        tracker = Tracker(p)
        track = tracker.initiate(det(90.0, 0.0))
        track.set_state(np.array([90.0, 0.0, 0.3, -1.0]), np.diag([1600.0, 1600.0, 0.2, 0.2]))
        track.confirmed, track.hits = True, [True] * 3
        tracker.tracks = [track]
        echo = det(math.hypot(north, east), math.atan2(east, north))
        y, S = innovation(track.x, track.cov, echo)
        nis = float(y @ np.linalg.solve(S, y))
        assert nis < tracker.gate  # the plain gate lets both in
        ratio = p.design_p_detect * math.exp(-nis / 2) / (2 * math.pi * math.sqrt(np.linalg.det(S)))
        ratio /= p.clutter_density_per_m_rad * (1 - p.design_p_detect)
        tracker.step(0.0, [echo])
        results[north] = (ratio > 1.0, sum(track.hits))
    assert results == {30.0: (False, 3), 80.0: (True, 4)}


def turning_contact_scans(seed, *, period=8.0, turn_s=80.0, courses=(142.0, 98.0), speed=0.8):
    """Sweeps of a contact that turns 44 deg at ``turn_s`` (campaign seed 622's geometry, 56 m away
    at the turn, there at 0.65 m/s), seen from a vehicle running 21 deg at 0.97 m/s; P_d = 1, no
    clutter. At 0.8 m/s the single EKF loses it in 19 of 20 seeds, the IMM in one."""
    rng = np.random.default_rng(seed)
    a0, a1 = (math.radians(c) for c in courses)
    start = np.array([167.0, -41.0])
    turn_at = start + speed * turn_s * np.array([math.cos(a0), math.sin(a0)])
    for k in range(20):
        t = k * period
        if t < turn_s:
            pos = start + speed * t * np.array([math.cos(a0), math.sin(a0)])
        else:
            pos = turn_at + speed * (t - turn_s) * np.array([math.cos(a1), math.sin(a1)])
        own = (0.9 * t, 0.35 * t, 0.0)
        dn, de = pos[0] - own[0], pos[1] - own[1]
        d = det(
            math.hypot(dn, de) + rng.normal(0, 0.3), math.atan2(de, dn) + rng.normal(0, ONE_DEG), t=t, own=own
        )
        yield t, pos, d


def follow_turning_contact(filter_kind, seed):
    """(the contact's track was lost or replaced after confirmation, its worst position error)."""
    tracker = Tracker(TrackerParams(filter=filter_kind))
    ids, worst = set(), 0.0
    for t, pos, d in turning_contact_scans(seed):
        confirmed = tracker.step(t, [d])
        if t > 40.0:
            ids |= {c.track_id for c in confirmed}
            if not confirmed:
                return True, math.inf
            worst = max(worst, min(math.hypot(*(c.x[:2] - pos)) for c in confirmed))
    return len(ids) != 1, worst


def test_imm_keeps_a_turning_contact_that_the_single_ekf_loses():
    """A 44 deg turn: the nearly-constant-velocity EKF, sure of the old velocity, gates the next
    detections out and the contact restarts as a new track; the IMM's manoeuvring mode takes them."""
    ekf = [follow_turning_contact("ekf", s) for s in range(20)]
    imm = [follow_turning_contact("imm", s) for s in range(20)]
    assert sum(lost for lost, _ in ekf) >= 15  # 19 of 20: the case is one that needs the IMM
    assert sum(lost for lost, _ in imm) <= 1  # 1 at the default onset probability, 9 at 0.002
    assert max(worst for lost, worst in imm if not lost) < 5.0


@pytest.mark.parametrize("seed", range(4))
def test_imm_raises_its_manoeuvre_mode_on_the_turn_and_drops_it_after(seed):
    tracker = Tracker(TrackerParams(filter="imm"))
    mu = {}
    for t, _, d in turning_contact_scans(seed):
        tracker.step(t, [d])
        (track,) = [tr for tr in tracker.tracks if sum(tr.hits) > 3] or [None]
        if track is not None:
            mu[t] = track.filter.mode_probabilities[1]
    straight = max(m for t, m in mu.items() if 56.0 <= t < 80.0)
    turning = max(m for t, m in mu.items() if 80.0 < t <= 104.0)
    settled = max(m for t, m in mu.items() if t >= 128.0)
    assert straight < 0.05 and turning > 0.3 and settled < 0.05


def test_imm_track_score_adds_the_log_of_the_mode_mixture_likelihood():
    """ln(P_d / lambda) + ln sum_j mu_j N(y_j; 0, S_j), the modes' predicted probabilities mu_j, each
    mode's innovation from its own mixed and predicted state."""
    p = TrackerParams(filter="imm")
    scans = list(crossing_scans("11"))
    tracker = Tracker(p)
    tracker.step(*scans[0])
    t1, (d1,) = scans[1]
    probe = copy.deepcopy(tracker)
    probe.tracks[0].filter.begin_scan()
    probe.predict(probe.tracks[0], d1.stamp_s)
    modes = probe.tracks[0].filter.modes()  # mixed and predicted: what the update starts from
    z = np.array([d1.range_m, d1.bearing_rad])
    terms = []
    for mu, x, P in zip(modes.weights, modes.states, modes.covariances, strict=True):
        H = jacobian(x, d1)
        S = H @ P @ H.T + np.diag([d1.range_sigma_m**2, d1.bearing_sigma_rad**2])
        y = z - measure(x, d1)
        y[1] = math.remainder(y[1], 2 * math.pi)
        terms.append(
            math.log(mu)
            - math.log(2 * math.pi)
            - 0.5 * math.log(np.linalg.det(S))
            - 0.5 * y @ np.linalg.solve(S, y)
        )
    expected = math.log(p.design_p_detect / p.clutter_density_per_m_rad) + float(np.logaddexp(*terms))
    tracker.step(t1, [d1])
    track = next(t for t in tracker.tracks if t.track_id == 1)
    assert track.score == pytest.approx(expected, rel=1e-9)


def test_imm_score_is_the_mode_mixture_likelihood():
    """With both modes equal (a fresh track, no prediction yet) the mixture's likelihood is each
    mode's: the IMM track's score must add exactly what the single EKF's does."""
    scores = {}
    for kind in ("ekf", "imm"):
        tracker = Tracker(TrackerParams(filter=kind))
        track = tracker.initiate(det(60.0, 0.1))
        tracker.update(track, det(60.4, 0.1 + 0.5 * ONE_DEG))
        scores[kind] = track.score
    assert scores["imm"] == pytest.approx(scores["ekf"], rel=1e-9)


@pytest.mark.parametrize(
    "change",
    [
        {"manoeuvre_accel_noise_mps2": 0.01},
        {"manoeuvre_onset_probability": 0.0},
        {"manoeuvre_end_probability": 1.0},
        {"filter": "imm2"},
    ],
)
def test_imm_parameters_are_validated(change):
    with pytest.raises(ValueError):
        TrackerParams(**change).validate()
