"""What every single-model filterpy filter (one Gaussian, no modes) does alike behind ``Filter``."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from estimation.filters.base import Modes, Update
from estimation.models import check_covariance


def gaussian_log_likelihood(nis: float, S: np.ndarray) -> float:
    """ln N(y; 0, S) of a 2-D innovation, from its NIS."""
    return -math.log(2 * math.pi) - 0.5 * math.log(max(float(np.linalg.det(S)), 1e-300)) - 0.5 * nis


class SingleModel:
    """A filterpy filter ``kf`` (with ``x``, ``P`` and, after an update, ``y``, ``S``, ``SI``) of one
    nearly-constant-velocity model; subclasses give ``predict`` and ``update``."""

    def __init__(self, kf: Any, x0: np.ndarray, P0: np.ndarray, accel_noise_mps2: float) -> None:
        self.kf = kf
        self.kf.x, self.kf.P = x0, P0
        self.accel_noise_mps2 = accel_noise_mps2

    @property
    def x(self) -> np.ndarray:
        return self.kf.x

    @property
    def cov(self) -> np.ndarray:
        return self.kf.P

    def begin_scan(self) -> None:
        pass

    def updated(self) -> Update:
        """The update filterpy just ran, from the prior innovation and S it keeps."""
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
