"""filterpy's ``UnscentedKalmanFilter`` on Merwe scaled sigma points, the bearing averaged on the circle."""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from estimation.filters.base import Update
from estimation.filters.single import SingleModel
from estimation.models import Detection, check_covariance, measure, noise, residual, transition
from estimation.params import TrackerParams


def bearing_mean(sigmas: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted mean of (range, bearing) sigma points, the bearing as a circular mean (UKF z_mean_fn)."""
    r = float(np.dot(weights, sigmas[:, 0]))
    b = math.atan2(float(np.dot(weights, np.sin(sigmas[:, 1]))), float(np.dot(weights, np.cos(sigmas[:, 1]))))
    return np.array([r, b])


def make_ukf() -> UnscentedKalmanFilter:
    def fx(x: np.ndarray, dt: float) -> np.ndarray:
        F, _ = transition(dt, 0.0)
        return F @ x

    points = MerweScaledSigmaPoints(4, alpha=0.5, beta=2.0, kappa=-1.0)
    return UnscentedKalmanFilter(
        dim_x=4, dim_z=2, dt=1.0, hx=None, fx=fx, points=points, residual_z=residual, z_mean_fn=bearing_mean
    )


class Ukf(SingleModel):
    """Range-bearing UKF on (n, e, vn, ve); its update is not in Joseph form, so ``check`` matters."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, params: TrackerParams) -> None:
        super().__init__(make_ukf(), x0, P0, params.accel_noise_mps2)

    def predict(self, dt: float) -> None:
        self.kf.Q = transition(dt, self.accel_noise_mps2)[1]
        self.kf.predict(dt=dt)
        self.kf.P = check_covariance(self.kf.P)

    def update(self, det: Detection) -> Update:
        # The sigma points must be those of the current state (a predict may have been a no-op).
        self.kf.sigmas_f = self.kf.points_fn.sigma_points(self.kf.x, self.kf.P)
        self.kf.update(np.array([det.range_m, det.bearing_rad]), R=noise(det), hx=lambda x: measure(x, det))
        return self.updated()
