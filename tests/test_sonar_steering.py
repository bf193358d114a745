"""Steering the sonar's sector along the track or towards closing contacts: where the autopilot asks
it to look, and the bus-free runner's sonar following the same rule."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.commands import arm_then_auto
from autopilot.config import SonarSection
from autopilot.sonar_schedule import SectorOnly, Survey, SweepPlan
from autopilot.sonar_steering import look_back_centre, sector_centre, watch_centre
from autopilot.vehicle import CoreParams, VehicleCore
from estimation.contacts import ContactEstimate
from estimation.navigation import OwnShip
from ukwial.lab.encounter import SyntheticSonar, _scan_slice


def own(heading_deg, north=0.0, east=0.0):
    h = math.radians(heading_deg)
    return OwnShip(0.0, north, east, math.cos(h), math.sin(h), h, 0.0, 1.0, 0.0, 0.1, True)


def test_the_sector_looks_along_the_leg_in_auto_and_ahead_otherwise():
    core = VehicleCore(CoreParams(), [(100.0, 100.0), (100.0, 300.0)])
    core.step(own(0.0), 0.0)
    assert core.sonar_centre_rad(own(0.0)) == 0.0  # not in AUTO: dead ahead
    for msg in arm_then_auto():
        assert core.handle(msg, 0.0)[0].result == mavlink.MAV_RESULT_ACCEPTED
    core.step(own(0.0), 0.1)
    # The first leg runs 045 from the start; the bow is at 000 (or turned away to 300, when the
    # leg's course is 105 deg off: the sector goes as far as keeps the bow 5 deg inside it).
    assert core.sonar_centre_rad(own(0.0), "track") == pytest.approx(math.radians(45.0), abs=1e-6)
    assert core.sonar_centre_rad(own(-60.0), "track") == pytest.approx(math.radians(55.0), abs=1e-6)


def test_synthetic_sonar_centre_is_clamped_and_covers_what_it_sweeps():
    sonar = SyntheticSonar(p_detect=1.0, clutter_per_scan=0.0, steer="track")
    assert SyntheticSonar().steer == SonarSection().steer == "watch"  # the default, as [sonar] steer's
    assert SyntheticSonar().schedule == SonarSection().schedule == "sector"
    assert sonar.centre_rad(math.radians(30.0)) == pytest.approx(math.radians(30.0))
    assert sonar.centre_rad(math.radians(170.0)) == pytest.approx(math.radians(117.0))
    assert SyntheticSonar(steer="bow").centre_rad(1.0) == 0.0
    me = own(0.0)
    abeam = np.array([0.0, 60.0, 0.0, 0.0])  # 90 deg to starboard, outside a sector on the bow
    assert not sonar.sector(0.0).coverage(me).covers(abeam)
    assert sonar.sector(math.radians(60.0)).coverage(me).covers(abeam)
    rng = np.random.default_rng(1)
    half = sonar.half_sector_rad
    found = []
    for k in range(81):  # one 8.1 s sweep in 0.1 s slices
        found += _scan_slice(
            {1: abeam}, me, k * 0.1, 0.1, sonar, rng, SweepPlan(math.radians(60.0), half), 0.0, 8.1
        )
    assert len(found) == 1 and found[0].bearing_rad == pytest.approx(math.pi / 2, abs=0.1)
    found = []
    for k in range(81):
        found += _scan_slice({1: abeam}, me, k * 0.1, 0.1, sonar, rng, SweepPlan(0.0, half), 0.0, 8.1)
    assert found == []


def contact(bearing_deg, distance_m=60.0, range_rate=-1.0, track_id=1):
    return ContactEstimate(
        track_id, 0.0, distance_m, math.radians(bearing_deg), 1.0, 0.0, range_rate, 0.0, 10.0, 60.0, {}, 1.0
    )


def test_watch_turns_the_sector_towards_a_closing_contact_and_keeps_the_bow_in_it():
    half, rng = math.radians(60.0), 120.0
    heading = math.radians(45.0)
    assert watch_centre(heading, [], half, rng) == 0.0
    # Dead ahead: no need to turn the sector.
    assert watch_centre(heading, [contact(45.0)], half, rng) == 0.0
    # 86 deg to port of the bow: the sector turns just enough to hold it 8 deg inside its edge.
    c = watch_centre(heading, [contact(45.0 - 86.0)], half, rng)
    assert math.degrees(c) == pytest.approx(-34.0, abs=1.5)
    # 150 deg to port: out of reach with the bow kept inside (55 deg at most), so the sector goes as
    # far as a closer contact asks and no further.
    assert watch_centre(heading, [contact(45.0 - 150.0)], half, rng) == 0.0
    # Beyond the sonar's range, or opening against closing ones on the other side.
    assert watch_centre(heading, [contact(45.0 - 86.0, distance_m=150.0)], half, rng) == 0.0
    both = [contact(45.0 - 86.0, range_rate=0.5, track_id=1), contact(45.0 + 80.0, track_id=2)]
    assert math.degrees(watch_centre(heading, both, half, rng)) == pytest.approx(28.0, abs=1.5)
    # The bow stays within 5 deg of the sector's edge whatever is asked.
    many = [contact(45.0 - 100.0 - k, track_id=k) for k in range(5)]
    assert abs(watch_centre(heading, many, half, rng)) <= math.radians(55.0) + 1e-9


def test_the_core_steers_by_the_configured_rule():
    core = VehicleCore(CoreParams(), [(100.0, 100.0)])
    core.contacts = [contact(-86.0)]
    assert core.sonar_centre_rad(own(0.0), "bow") == 0.0
    assert core.sonar_centre_rad(own(0.0), "track") == 0.0  # not in AUTO
    assert math.degrees(core.sonar_centre_rad(own(0.0), "watch")) == pytest.approx(-34.0, abs=1.5)
    assert SyntheticSonar(steer="watch").centre_rad(math.radians(-34.0)) == pytest.approx(math.radians(-34.0))


def test_watch_looks_towards_the_leg_with_what_closing_contacts_leave_free():
    half, rng = math.radians(60.0), 120.0
    heading = math.radians(-40.0)  # avoidance has turned the bow 40 deg to port of the leg (000)
    leg = math.radians(40.0)
    # Nothing to watch: the centre nearest the bow that keeps the leg 50 deg inside the sector.
    assert watch_centre(heading, [], half, rng, leg_rad=leg) == pytest.approx(math.radians(30.0))
    assert watch_centre(heading, [], half, rng) == 0.0  # no leg (not in AUTO): the bow
    # The leg beyond reach: as far towards it as keeps the bow 5 deg inside the sector.
    far = watch_centre(heading, [], half, rng, leg_rad=math.radians(90.0))
    assert far == pytest.approx(math.radians(55.0))
    # The contact being avoided, 5 deg off the bow, is covered by every centre from -47 to +57 deg:
    # of those, the leg's (the old rule took the bow's, 0, and lost the starboard side).
    near_bow = [contact(-40.0 + 5.0)]
    assert watch_centre(heading, near_bow, half, rng, leg_rad=leg) == pytest.approx(math.radians(30.0))
    # A closing contact comes first: 50 deg to port of the bow keeps the sector on it, as near the
    # leg as that allows.
    c = watch_centre(heading, [contact(-40.0 - 50.0)], half, rng, leg_rad=leg)
    assert c == pytest.approx(math.radians(2.0), abs=math.radians(1.5))
    # The leg before a contact drawing away (campaign seed 565: a passed contact 93 deg to starboard
    # drew the sector off a closing one, unseen, 42 deg to port of a bow 6 deg off the leg).
    heading = math.radians(6.0)
    passed = [contact(6.0 + 93.0, range_rate=0.5)]
    assert watch_centre(heading, passed, half, rng) > math.radians(40.0)
    assert watch_centre(heading, passed, half, rng, leg_rad=math.radians(-6.0)) == 0.0


def test_the_core_watches_towards_the_leg_in_auto():
    core = VehicleCore(CoreParams(), [(100.0, 0.0)])
    core.step(own(-40.0), 0.0)
    for msg in arm_then_auto():
        assert core.handle(msg, 0.0)[0].result == mavlink.MAV_RESULT_ACCEPTED
    # The bow turned 40 deg to port of the leg (000), the contact being avoided 5 deg off it: the
    # sector turns towards the leg as far as keeps it 50 deg inside, 30 deg (the old rule: 0).
    core.step(own(-40.0), 0.1)
    core.contacts = [contact(-35.0)]
    assert math.degrees(core.sonar_centre_rad(own(-40.0), "watch")) == pytest.approx(30.0, abs=1e-6)
    # Turned 6 deg off the leg, the leg is well inside a sector on the bow: that stays where it was
    # (campaign seed 313: the sector turned 6 deg to the leg lost a contact 55 deg to port).
    assert core.sonar_centre_rad(own(-6.0), "watch") == pytest.approx(0.0, abs=1e-9)
    # Nothing to watch: the same rule.
    core.contacts = []
    assert math.degrees(core.sonar_centre_rad(own(-40.0), "watch")) == pytest.approx(30.0, abs=1e-6)


def test_a_look_back_sweep_leaves_the_bow_for_a_confirmed_contact_out_of_reach():
    half, rng = math.radians(60.0), 120.0
    heading = math.radians(277.0)
    # P2 over vcan0: confirmed at 89 m, then 128 deg off the bow to starboard once the vehicle ran west.
    quarter = [contact(45.0, distance_m=82.0, range_rate=-0.02)]
    kept = sector_centre("watch", heading, None, quarter, half, rng)
    assert abs(math.remainder(math.radians(45.0) - heading - kept, 2 * math.pi)) > half  # unseen
    back = sector_centre("watch", heading, None, quarter, half, rng, look_back=True)
    off = math.remainder(math.radians(45.0) - heading - back, 2 * math.pi)
    assert abs(off) <= half - math.radians(8.0)
    assert abs(back) <= math.pi - half - math.radians(3.0)  # short of the stern, as the driver clamps
    # Nothing out of the bow-keeping sector's reach (or out of range): the look-back sweep is a sector.
    ahead = [contact(277.0 + 30.0), contact(45.0, distance_m=150.0, track_id=2)]
    assert look_back_centre(heading, 0.0, ahead, half, rng) is None
    assert sector_centre("watch", heading, None, ahead, half, rng, look_back=True) == sector_centre(
        "watch", heading, None, ahead, half, rng
    )
    # Only "watch" looks back; a schedule whose circles revisit the bow has no need to.
    assert sector_centre("bow", heading, None, quarter, half, rng, look_back=True) == 0.0
    free = sector_centre("watch", heading, None, quarter, half, rng, keep_bow=False, look_back=True)
    assert free == sector_centre("watch", heading, None, quarter, half, rng, keep_bow=False)


def test_the_sector_schedule_looks_back_every_other_sweep_as_configured():
    assert [SectorOnly().looks_back(i) for i in range(6)] == [False, True] * 3
    assert [SectorOnly(3).looks_back(i) for i in range(6)] == [False, False, True] * 2
    assert not any(SectorOnly(0).looks_back(i) for i in range(6))
    assert not any(Survey().looks_back(i) for i in range(6))
    assert SonarSection().sweeps.looks_back(1) and not SonarSection(look_back_every=0).sweeps.looks_back(1)
    with pytest.raises(ValueError, match="look_back_every"):
        SonarSection(look_back_every=-1).validate()
    with pytest.raises(ValueError, match="look_back_every"):
        SectorOnly(21)
    assert SyntheticSonar().sweeps.looks_back(1)  # the runner's sonar as the autopilot's default
