"""The sonar's schedule (sectors and full circles), its revisit bounds, and the whole-space oracle."""

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.config import SonarSection
from autopilot.sonar_schedule import FULL_CIRCLE_RAD, SectorOnly, SonarTiming, Survey, schedule
from autopilot.sonar_steering import watch_centre
from estimation.coverage import SectorCoverage
from estimation.models import Detection
from estimation.params import TrackerParams
from estimation.tracker import Tracker
from sitl.contacts import ContactSpec
from ukwial.lab.encounter import SyntheticSonar, _scan_slice
from ukwial.lab.oracle import confirmation_times, judge
from ukwial.lab.revisit import measured_gaps
from ukwial.lab.space import CLASSES, MAX_CONTACT_MPS, draw_class

from .test_sonar_steering import own


def test_the_survey_puts_a_full_circle_after_every_n_sectors():
    s = Survey(2)
    plans = [s.next_sweep(i, 0.3, math.radians(60.0)) for i in range(6)]
    assert [p.full_circle for p in plans] == [False, False, True, False, False, True]
    assert plans[0].centre_rad == 0.3 and plans[2].half_rad == FULL_CIRCLE_RAD
    assert not any(SectorOnly().next_sweep(i, 0.3, 1.0).full_circle for i in range(6))
    with pytest.raises(ValueError):
        schedule("spiral")
    with pytest.raises(ValueError):
        SonarSection(schedule="spiral").validate()
    assert SonarSection().sweeps == SectorOnly() and SonarSection(schedule="survey").sweeps == Survey(2, True)


def test_revisit_bounds_come_from_the_acoustic_round_trip_and_hold_in_the_runner():
    t = SonarTiming(range_m=120.0, overhead_s=0.0)
    assert t.ping_s == pytest.approx(0.16)  # 2R/c
    assert t.pings(math.radians(60.0)) == 45 and t.pings(math.pi) == 134
    sonar = SyntheticSonar(schedule="survey", survey_sectors=2)
    b = sonar.sweeps.revisit_bounds(sonar.timing, sonar.half_sector_rad)
    assert b.sector_s == pytest.approx(8.1) and b.circle_s == pytest.approx(
        sonar.sweep_s(Survey().next_sweep(2, 0, 1))
    )
    gaps = measured_gaps(sonar, 0.0)
    assert np.isfinite(gaps).all() and gaps.max() <= b.any_bearing_s + 1e-9
    # Sectors only: the quarters and the stern are never looked at, whatever the bound on the bow.
    only = replace(sonar, schedule="sector")
    assert math.isinf(only.sweeps.revisit_bounds(only.timing, only.half_sector_rad).any_bearing_s)
    assert np.isinf(measured_gaps(only, 0.0)).sum() > 200


def test_the_runners_circle_sees_a_contact_astern_once():
    sonar = SyntheticSonar(p_detect=1.0, clutter_per_scan=0.0, schedule="survey")
    circle = sonar.sweeps.next_sweep(2, 0.0, sonar.half_sector_rad)
    length = sonar.sweep_s(circle)
    astern = {1: np.array([-80.0, 5.0, 0.0, 0.0])}
    rng = np.random.default_rng(1)
    found = []
    for k in range(round(length / 0.1)):
        found += _scan_slice(astern, own(0.0), k * 0.1, 0.1, sonar, rng, circle, 0.0, length)
    assert len(found) == 1 and abs(found[0].bearing_rad) > math.radians(170.0)
    assert SectorCoverage(0, 0, 0, 0, FULL_CIRCLE_RAD, 120.0).covers(np.array([-80.0, 1.0, 0, 0]))


def _det(t, n, e):
    r, b = math.hypot(n, e), math.atan2(e, n)
    return Detection(
        stamp_s=t,
        range_m=r,
        bearing_rad=b,
        strength=1.0,
        own_north_m=0.0,
        own_east_m=0.0,
        own_heading_rad=0.0,
        range_sigma_m=0.3,
        bearing_sigma_rad=math.radians(1.0),
        heading_sigma_rad=0.0,
    )


def test_a_tentative_track_outside_the_sweeps_coasts_then_is_dropped():
    p = TrackerParams()
    trk = Tracker(p)
    astern = SectorCoverage(0.0, 0.0, 0.0, 0.0, math.radians(60.0), 120.0)  # ahead only
    trk.step(0.0, [_det(0.0, -80.0, 5.0)], SectorCoverage(0, 0, 0, 0, FULL_CIRCLE_RAD, 120.0))
    for k in range(1, 6):  # sectors ahead: they could not see it, so it misses nothing
        trk.step(8.0 * k, [], astern)
    assert len(trk.tracks) == 1 and trk.tracks[0].misses == 0
    trk.step(p.tentative_coast_s + 1.0, [], astern)
    assert trk.tracks == []  # unseen for longer than tentative_coast_s


def test_the_watch_turns_to_a_tentative_track_and_past_the_bow_when_allowed():
    half, rng = math.radians(60.0), 120.0
    abeam = [(math.radians(85.0), 70.0)]
    c = watch_centre(0.0, [], half, rng, leg_rad=0.0, tentative=abeam)
    assert math.radians(85.0 - 52.0) - 1e-6 <= c <= math.radians(55.0) + 1e-6  # covers it, bow kept
    astern = [(math.radians(160.0), 70.0)]
    assert watch_centre(0.0, [], half, rng, leg_rad=0.0, tentative=astern) == 0.0  # out of reach
    far = watch_centre(0.0, [], half, rng, leg_rad=0.0, tentative=astern, reach_rad=math.radians(117.0))
    assert math.radians(100.0) <= far <= math.radians(117.0)


def test_every_class_draws_the_space_it_names():
    for cls in CLASSES:
        for seed in range(12):
            d = draw_class(seed * len(CLASSES), cls)
            assert cls.own_mps[0] <= d.own_mps <= cls.own_mps[1] and 15.0 <= d.d_b_m <= 50.0
            assert 0.7 <= d.sonar.p_detect <= 0.95 and 0.0 <= d.sonar.clutter_per_scan <= 3.0
            assert cls.count[0] <= len(d.scenario.contacts) <= cls.count[1]
            for c in d.scenario.contacts:
                assert c.speed_mps <= MAX_CONTACT_MPS
                if cls.bearing_deg is not None:
                    b = abs(math.degrees(math.atan2(c.east_m, c.north_m)))
                    assert cls.bearing_deg[0] <= b <= cls.bearing_deg[1]
                if cls.static:
                    assert c.speed_mps == 0.0


def _abeam(own_mps=1.0, t_c=150.0):
    # Crossing from starboard at right angles: constant bearing 45 deg at equal speeds.
    return ContactSpec(1, own_mps * t_c, own_mps * t_c, 270.0, own_mps, 1.0)


def test_the_oracle_sees_an_abeam_contact_only_with_the_circle():
    c = _abeam()
    survey = confirmation_times([c], 1.0, SyntheticSonar(p_detect=0.9, schedule="survey"), 3, 300.0)
    assert survey[1] is not None and survey[1] < 150.0
    # A constant bearing of 45 deg stays in the bow's sector: that one the sector sees too.
    sector = confirmation_times([c], 1.0, SyntheticSonar(p_detect=0.9, schedule="sector"), 3, 300.0)
    assert sector[1] is not None
    quarter = ContactSpec(1, -100.0, 40.0, 0.0, 1.0, 1.0)  # keeping station on the quarter, 158 deg
    assert confirmation_times([quarter], 1.0, SyntheticSonar(schedule="sector"), 3, 300.0)[1] is None
    assert confirmation_times([quarter], 1.0, SyntheticSonar(schedule="survey"), 3, 300.0)[1] is not None


def test_the_oracle_calls_an_early_contact_feasible_and_a_late_one_beyond_the_sensor():
    head_on = ContactSpec(1, 300.0, 0.0, 180.0, 0.5, 1.0)
    o = judge([head_on], 1.0, 25.0, SyntheticSonar(p_detect=0.9), 3, 350.0)
    assert o.feasible and o.largest_cpa_m > 25.0 and 0.0 < o.min_time_loss_s < 60.0
    assert o.threats == (1,) and o.latest_start_s[1] is not None and o.start_s < o.latest_start_s[1]
    # A 30 m sonar and D_b = 50 m: confirmed inside D_b, no manoeuvre keeps it.
    short = SyntheticSonar(p_detect=0.9, max_range_m=30.0)
    late = judge([head_on], 1.0, 50.0, short, 3, 350.0)
    assert not late.feasible and late.min_time_loss_s is None and late.largest_cpa_m < 50.0


def test_the_schedule_bench_reports_bounds_beside_measured_gaps(tmp_path):
    from ukwial.lab.revisit import bench_schedule

    rows = bench_schedule(tmp_path)["rows"]
    sector = [r for r in rows if r["schedule"] == "sector"]
    survey = [r for r in rows if r["schedule"].startswith("survey")]
    assert all(r["bound_any_bearing_s"] == "never" and r["bearings_never_seen"] > 200 for r in sector)
    for r in survey:
        assert r["bearings_never_seen"] == 0 and r["measured_any_bearing_s"] <= r["bound_any_bearing_s"]
        assert r["measured_threat_s"] <= r["bound_threat_s"]
    assert "never" in (tmp_path / "schedule.md").read_text()
