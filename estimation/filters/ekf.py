"""One nearly-constant-velocity EKF (filterpy's ``ExtendedKalmanFilter``): the Joseph-form update."""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from estimation.filters.base import Modes, Update
from estimation.models import Detection, check_covariance, jacobian, measure, noise, residual, transition
from estimation.params import TrackerParams


def gaussian_log_likelihood(nis: float, S: np.ndarray) -> float:
    """ln N(y; 0, S) of a 2-D innovation, from its NIS."""
    return -math.log(2 * math.pi) - 0.5 * math.log(max(float(np.linalg.det(S)), 1e-300)) - 0.5 * nis


class Ekf:
    """Range-bearing EKF on (n, e, vn, ve); filterpy keeps the update's prior innovation and S."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, params: TrackerParams) -> None:
        self.kf = ExtendedKalmanFilter(dim_x=4, dim_z=2)
        self.kf.x, self.kf.P = x0, P0
        self.accel_noise_mps2 = params.accel_noise_mps2

    @property
    def x(self) -> np.ndarray:
        return self.kf.x

    @property
    def cov(self) -> np.ndarray:
        return self.kf.P

    def begin_scan(self) -> None:
        pass

    def predict(self, dt: float) -> None:
        self.kf.F, self.kf.Q = transition(dt, self.accel_noise_mps2)
        self.kf.predict()
        self.kf.P = check_covariance(self.kf.P)

    def update(self, det: Detection) -> Update:
        z = np.array([det.range_m, det.bearing_rad])
        self.kf.update(z, jacobian, measure, R=noise(det), args=(det,), hx_args=(det,), residual=residual)
        y = np.ravel(self.kf.y)
        nis = float(y @ self.kf.SI @ y)
        return Update(nis, gaussian_log_likelihood(nis, self.kf.S))

    def check(self) -> None:
        self.kf.P = check_covariance(self.kf.P)

    def miss(self) -> None:
        pass

    def modes(self) -> Modes:
        return Modes(np.array([1.0]), self.kf.x[None], self.kf.P[None], np.array([self.accel_noise_mps2]))

    def reset(self, x: np.ndarray, P: np.ndarray) -> None:
        self.kf.x, self.kf.P = x, P
