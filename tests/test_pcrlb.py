"""The PCRLB recursion is the information form of the Riccati recursion linearised at the truth."""

import math

import numpy as np
import pytest

from estimation.contacts import relative_kinematics
from estimation.models import jacobian, noise, transition
from estimation.pcrlb import information_recursion, kinematics_bound
from estimation.sweep import MeasurementNoise, PingPose, detection


def test_information_form_equals_the_covariance_form():
    times = [3.0 * k for k in range(12)]
    truth = [np.array([100.0 - 0.5 * t, 20.0 + 0.3 * t, -0.5, 0.3]) for t in times]
    own = [np.array([1.0 * t, 0.0, 1.0, 0.0]) for t in times]
    noise_ = MeasurementNoise(0.3, math.radians(1.0), math.radians(0.2))
    dets = [
        detection(PingPose(o[0], o[1], 0.1), noise_, stamp_s=t, range_m=0.0, bearing_rad=0.0, strength=1.0)
        for t, o in zip(times, own, strict=True)
    ]
    P0 = np.diag([4.0, 4.0, 1.0, 1.0])
    bound = information_recursion(truth, dets, times, P0, accel_noise=0.02)
    P = P0
    for k in range(1, len(times)):
        F, Q = transition(times[k] - times[k - 1], 0.02)
        P = F @ P @ F.T + Q
        H = jacobian(truth[k], dets[k])
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + noise(dets[k]))
        P = (np.eye(4) - K @ H) @ P
        assert bound[k] == pytest.approx(P, rel=1e-6, abs=1e-12)


def test_missed_scans_add_no_information():
    t = [0.0, 3.0]
    x = [np.array([50.0, 0.0, 0.0, 0.0])] * 2
    d = [
        detection(
            PingPose(0.0, 0.0), MeasurementNoise(0.3, 0.02), stamp_s=s, range_m=0, bearing_rad=0, strength=1
        )
        for s in t
    ]
    P0 = np.eye(4)
    no_info = information_recursion(x, d, t, P0, 0.02, p_detect=0.0)[-1]
    F, Q = transition(3.0, 0.02)
    assert no_info == pytest.approx(F @ P0 @ F.T + Q)


def test_kinematics_bound_of_range_is_the_position_bound_along_the_line_of_sight():
    own = np.array([0.0, 0.0, 0.0, 0.0])
    x = np.array([30.0, 40.0, 0.5, 0.0])
    cov = np.diag([1.0, 4.0, 0.01, 0.01])
    sd = kinematics_bound(cov, x, own)
    assert sd[0] == pytest.approx(math.sqrt(0.36 * 1 + 0.64 * 4))
    assert relative_kinematics(x, own)[0] == pytest.approx(50.0)
