"""The measurement and motion models every filter shares: a range-bearing detection, h(x), its Jacobian
and noise, the nearly-constant-velocity transition, a track's first state, and the covariance check.

Measurement: range and bearing relative to the vehicle's bow, taken from the own-ship pose at ping
time, h(x) = (|p - p_own|, atan2(e - e_own, n - n_own) - psi_own). The heading's variance adds to the
bearing's, since a heading error rotates every bearing alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimation.angles import wrap


@dataclass(frozen=True, kw_only=True)
class Detection:
    """One sonar return, stamped with the own-ship pose at ping time."""

    stamp_s: float
    range_m: float
    bearing_rad: float  # relative to the bow, clockwise
    strength: float
    own_north_m: float
    own_east_m: float
    own_heading_rad: float
    range_sigma_m: float
    bearing_sigma_rad: float
    heading_sigma_rad: float = 0.0


def transition(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """F and the exact discretisation of continuous white acceleration (spectral density q^2)."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    b = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]) * q * q
    Q = np.zeros((4, 4))
    Q[np.ix_([0, 2], [0, 2])] = b
    Q[np.ix_([1, 3], [1, 3])] = b
    return F, Q


def measure(x: np.ndarray, det: Detection) -> np.ndarray:
    dn, de = x[0] - det.own_north_m, x[1] - det.own_east_m
    return np.array([math.hypot(dn, de), wrap(math.atan2(de, dn) - det.own_heading_rad)])


def jacobian(x: np.ndarray, det: Detection) -> np.ndarray:
    """d(range, bearing)/d(n, e, vn, ve)."""
    dn, de = x[0] - det.own_north_m, x[1] - det.own_east_m
    r2 = dn * dn + de * de
    r = math.sqrt(r2)
    return np.array([[dn / r, de / r, 0.0, 0.0], [-de / r2, dn / r2, 0.0, 0.0]])


def noise(det: Detection) -> np.ndarray:
    return np.diag([det.range_sigma_m**2, det.bearing_sigma_rad**2 + det.heading_sigma_rad**2])


def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    y = np.asarray(a, float) - np.asarray(b, float)
    y[1] = wrap(y[1])
    return y


def initial_state(det: Detection, speed_sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Position from the polar measurement (its covariance by the conversion's Jacobian), velocity 0."""
    b = det.own_heading_rad + det.bearing_rad
    n = det.own_north_m + det.range_m * math.cos(b)
    e = det.own_east_m + det.range_m * math.sin(b)
    G = np.array([[math.cos(b), -det.range_m * math.sin(b)], [math.sin(b), det.range_m * math.cos(b)]])
    P = np.zeros((4, 4))
    P[:2, :2] = G @ noise(det) @ G.T
    P[2, 2] = P[3, 3] = speed_sigma**2
    return np.array([n, e, 0.0, 0.0]), P


class CovarianceError(ArithmeticError):
    """A covariance that stopped being finite, symmetric and positive definite."""


def check_covariance(P: np.ndarray) -> np.ndarray:
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        raise CovarianceError("non-finite covariance")
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError as err:
        raise CovarianceError("covariance not positive definite") from err
    return P


def innovation(x: np.ndarray, P: np.ndarray, det: Detection) -> tuple[np.ndarray, np.ndarray]:
    """The prior innovation y and its covariance S of ``det`` against the state (x, P) as it stands
    (predicted to the detection's time): one pair of what the association computes for all."""
    H = jacobian(x, det)
    S = H @ P @ H.T + noise(det)
    return residual(np.array([det.range_m, det.bearing_rad]), measure(x, det)), S
