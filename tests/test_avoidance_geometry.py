"""The advanced-bearing geometry against closed forms."""

import math

import numpy as np
import pytest

from autopilot.avoidance.geometry import Encounter, advanced_bearings, cpa, rates
from estimation.contacts import relative_kinematics


def test_rates_match_the_cartesian_kinematics():
    rng = np.random.default_rng(5)
    for _ in range(200):
        own = np.array([0.0, 0.0, *rng.uniform(-1.5, 1.5, 2)])
        x = np.array([*rng.uniform(-150, 150, 2), *rng.uniform(-1.5, 1.5, 2)])
        D, N, V, psi, d_dot, n_dot, cpa_c, tcpa_c = relative_kinematics(x, own)
        v0, psi0 = math.hypot(own[2], own[3]), math.atan2(own[3], own[2])
        e = Encounter(D, N, V, psi)
        assert rates(e, v0, psi0) == pytest.approx((d_dot, n_dot), abs=1e-9)
        assert cpa(e, v0, psi0) == pytest.approx((cpa_c, tcpa_c), rel=1e-7, abs=1e-6)


def test_static_object_dead_ahead_needs_arcsin_db_over_d_of_course_change():
    e = Encounter(150.0, 0.0, 0.0, 0.0)
    change = math.asin(25.0 / 150.0)
    assert math.degrees(change) == pytest.approx(9.594, abs=1e-3)
    for side in (1, -1):
        c, _ = cpa(e, 1.0, side * change)
        assert c == pytest.approx(25.0, abs=1e-9)
        ab = advanced_bearings(e, 1.0, side * change, 25.0)
        assert min(abs(ab.n1_rate_radps), abs(ab.n2_rate_radps)) == pytest.approx(0.0, abs=1e-12)
    assert cpa(e, 1.0, 0.0)[0] == pytest.approx(0.0)


def test_advanced_bearing_rate_is_zero_exactly_when_cpa_equals_db():
    # P1: collision course. Sweep own course; wherever a rate crosses zero the CPA is D_b.
    e = Encounter(200.0, math.radians(45.0), 1.0, math.radians(270.0))
    d_b = 25.0
    courses = np.radians(np.linspace(-60.0, 60.0, 24001))
    r2 = np.array([advanced_bearings(e, 1.0, c, d_b).n2_rate_radps for c in courses])
    r1 = np.array([advanced_bearings(e, 1.0, c, d_b).n1_rate_radps for c in courses])
    crossings = []
    for r in (r1, r2):
        idx = np.nonzero(np.diff(np.sign(r)))[0]
        crossings += [
            float(courses[i] - r[i] * (courses[i + 1] - courses[i]) / (r[i + 1] - r[i])) for i in idx
        ]
    assert crossings, "no course gives CPA = D_b?"
    for c in crossings:
        value, tcpa = cpa(e, 1.0, c)
        if tcpa > 0:
            assert value == pytest.approx(d_b, abs=1e-3)
    # On the collision course itself the bearing does not move and both advanced bearings do.
    ab = advanced_bearings(e, 1.0, 0.0, d_b)
    assert ab.bearing_rate_radps == pytest.approx(0.0, abs=1e-12) and ab.range_rate_mps < 0
    assert ab.n1_rate_radps < 0 < ab.n2_rate_radps


def test_inside_the_safe_circle_is_an_error():
    with pytest.raises(ValueError):
        advanced_bearings(Encounter(20.0, 0.0, 0.0, 0.0), 1.0, 0.0, 25.0)
