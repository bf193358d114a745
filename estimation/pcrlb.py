"""The posterior Cramer-Rao lower bound for the tracker's own geometry (a moving sensor).

Tichavsky's information recursion for additive Gaussian noise,
    J_{k+1} = (Q_k + F_k J_k^{-1} F_k^T)^{-1} + P_d E[H_{k+1}^T R_{k+1}^{-1} H_{k+1}],
with the expectation taken at the true state (the usual approximation) and the measurement Jacobian
evaluated from the own-ship pose at each ping, which Stone Soup's static-sensor PCRB cannot do. P_d
scales the measurement information (the information-reduction-factor bound for missed detections,
without clutter). The bound on g(x) = (D, N, V, psi) is G J^{-1} G^T with G = dg/dx at the truth.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from estimation.contacts import kinematics_jacobian
from estimation.models import Detection, jacobian, noise, transition


def information_recursion(
    truth: Sequence[np.ndarray],
    detections: Sequence[Detection],
    times: Sequence[float],
    P0: np.ndarray,
    accel_noise: float,
    p_detect: float = 1.0,
) -> list[np.ndarray]:
    """Bound covariances J_k^{-1} at each measurement time (``truth`` and ``detections`` aligned)."""
    J = np.linalg.inv(P0)
    out = [np.linalg.inv(J)]
    for k in range(1, len(times)):
        F, Q = transition(times[k] - times[k - 1], accel_noise)
        prior = Q + F @ np.linalg.inv(J) @ F.T
        H = jacobian(truth[k], detections[k])
        J = np.linalg.inv(prior) + p_detect * H.T @ np.linalg.inv(noise(detections[k])) @ H
        J = 0.5 * (J + J.T)
        out.append(np.linalg.inv(J))
    return out


def kinematics_bound(cov: np.ndarray, truth: np.ndarray, own: np.ndarray) -> np.ndarray:
    """Bound standard deviations of (D, N, V, psi) from the Cartesian bound ``cov``."""
    G = kinematics_jacobian(truth, own)[:4]
    return np.sqrt(np.maximum(np.diag(G @ cov @ G.T), 0.0))
