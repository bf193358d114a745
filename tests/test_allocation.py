"""Allocation round trip within saturation, and yaw priority when surge saturates."""

import numpy as np
import pytest

from autopilot.allocation import Allocator
from drivers.thrusters import ThrusterLayout, command_to_thrust, thrust_to_command


@pytest.fixture
def allocator() -> Allocator:
    return Allocator(ThrusterLayout())


def test_round_trip_wrench_thrust_wrench_within_saturation(allocator):
    rng = np.random.default_rng(3)
    tried = 0
    for _ in range(2000):
        wrench = rng.uniform([-500, -500, -400], [500, 500, 400])
        f = np.linalg.pinv(allocator.matrix) @ wrench
        if np.any(f > 220.0) or np.any(f < -171.6):
            continue  # outside the attainable set
        tried += 1
        a = allocator.allocate(wrench)
        assert not a.saturated
        assert np.allclose(a.achieved, wrench, atol=1e-9)
        assert np.allclose(allocator.matrix @ a.thrust_n, wrench, atol=1e-9)
    assert tried > 200


def test_yaw_is_kept_when_surge_saturates(allocator):
    a = allocator.allocate(np.array([622.0, 0.0, 150.0]))
    assert a.saturated
    assert a.achieved[2] == pytest.approx(150.0, abs=1e-6)
    assert 0.0 < a.achieved[0] < 622.0
    assert np.all(a.thrust_n <= 220.0 + 1e-9) and np.all(a.thrust_n >= -171.6 - 1e-9)


def test_yaw_alone_beyond_the_limit_is_scaled_not_clipped_per_thruster(allocator):
    a = allocator.allocate(np.array([0.0, 0.0, 2000.0]))
    assert a.yaw_scale < 1.0
    assert a.achieved[0] == pytest.approx(0.0, abs=1e-6) and a.achieved[1] == pytest.approx(0.0, abs=1e-6)


def test_non_finite_wrench_gives_zero_thrust(allocator):
    a = allocator.allocate(np.array([np.nan, 0.0, 0.0]))
    assert np.all(a.thrust_n == 0.0)


@pytest.mark.parametrize("thrust", [0.0, 10.0, 110.0, 220.0, -5.0, -100.0, -171.6])
def test_esc_command_round_trip(thrust):
    lay = ThrusterLayout()
    assert command_to_thrust(thrust_to_command(thrust, lay), lay) == pytest.approx(thrust, abs=0.06)
