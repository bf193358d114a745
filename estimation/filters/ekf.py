"""One nearly-constant-velocity EKF (filterpy's ``ExtendedKalmanFilter``): the Joseph-form update."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from estimation.filters.base import Update
from estimation.filters.single import SingleModel
from estimation.models import Detection, check_covariance, jacobian, measure, noise, residual, transition
from estimation.params import TrackerParams


class Ekf(SingleModel):
    """Range-bearing EKF on (n, e, vn, ve)."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, params: TrackerParams) -> None:
        super().__init__(ExtendedKalmanFilter(dim_x=4, dim_z=2), x0, P0, params.accel_noise_mps2)

    def predict(self, dt: float) -> None:
        self.kf.F, self.kf.Q = transition(dt, self.accel_noise_mps2)
        self.kf.predict()
        self.kf.P = check_covariance(self.kf.P)

    def update(self, det: Detection) -> Update:
        z = np.array([det.range_m, det.bearing_rad])
        self.kf.update(z, jacobian, measure, R=noise(det), args=(det,), hx_args=(det,), residual=residual)
        return self.updated()
