"""Steering the sonar's sector along the track: where the autopilot asks it to look, and the bus-free
runner's sonar following the same rule."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from autopilot.vehicle import CoreParams, VehicleCore
from estimation.navigation import OwnShip
from ukwial.encounter import SyntheticSonar, _command, _coverage, _scan_slice


def own(heading_deg, north=0.0, east=0.0):
    h = math.radians(heading_deg)
    return OwnShip(0.0, north, east, math.cos(h), math.sin(h), h, 0.0, 1.0, 0.0, 0.1, True)


def test_the_sector_looks_along_the_leg_in_auto_and_ahead_otherwise():
    core = VehicleCore(CoreParams(), [(100.0, 100.0), (100.0, 300.0)])
    core.step(own(0.0), 0.0)
    assert core.sonar_centre_rad(own(0.0)) == 0.0  # not in AUTO: dead ahead
    for msg in (
        _command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1),
        _command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.AUTO),
    ):
        assert core.handle(msg, 0.0)[0].result == mavlink.MAV_RESULT_ACCEPTED
    core.step(own(0.0), 0.1)
    # The first leg runs 045 from the start; the bow is at 000 (or turned away to 300).
    assert core.sonar_centre_rad(own(0.0)) == pytest.approx(math.radians(45.0), abs=1e-6)
    assert core.sonar_centre_rad(own(-60.0)) == pytest.approx(math.radians(105.0), abs=1e-6)


def test_synthetic_sonar_centre_is_clamped_and_covers_what_it_sweeps():
    sonar = SyntheticSonar(p_detect=1.0, clutter_per_scan=0.0, steer="track")
    assert SyntheticSonar().steer == "bow"  # the default, as [sonar] steer's
    assert sonar.centre_rad(math.radians(30.0)) == pytest.approx(math.radians(30.0))
    assert sonar.centre_rad(math.radians(170.0)) == pytest.approx(math.radians(117.0))
    assert SyntheticSonar().centre_rad(1.0) == 0.0
    me = own(0.0)
    abeam = np.array([0.0, 60.0, 0.0, 0.0])  # 90 deg to starboard, outside a sector on the bow
    assert not _coverage(me, sonar, 0.0).covers(abeam)
    assert _coverage(me, sonar, math.radians(60.0)).covers(abeam)
    rng = np.random.default_rng(1)
    found = []
    for k in range(81):  # one 8.1 s sweep in 0.1 s slices
        found += _scan_slice({1: abeam}, me, k * 0.1, 0.1, sonar, rng, math.radians(60.0))
    assert len(found) == 1 and found[0].bearing_rad == pytest.approx(math.pi / 2, abs=0.1)
    found = []
    for k in range(81):
        found += _scan_slice({1: abeam}, me, k * 0.1, 0.1, sonar, rng, 0.0)
    assert found == []
