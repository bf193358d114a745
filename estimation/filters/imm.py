"""filterpy's ``IMMEstimator`` over two EKF modes: nearly-constant velocity and a manoeuvring one.

Why an IMM: a contact that turns 20-45 deg at once leaves the gate of a single nearly-constant-velocity
filter, sure of the old velocity after a straight run, and restarts as a new track, late; the second,
manoeuvring mode keeps a gate wide enough to take its next detections (``ukwial bench tracking``,
``manoeuvring_contact``). EKF modes rather than UKF ones: range-bearing at tens of metres with a 1-3 deg
beam is mildly non-linear, the EKF reaches the Cramer-Rao bound there, at a fraction of the cost.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, IMMEstimator

from estimation.filters.base import Modes, Update
from estimation.models import (
    Detection,
    check_covariance,
    innovation,
    jacobian,
    measure,
    noise,
    residual,
    transition,
)
from estimation.params import TrackerParams


class ModeFilter(ExtendedKalmanFilter):
    """One IMM mode: filterpy's EKF with its acceleration noise and the detection it is updated on.
    filterpy's ``IMMEstimator.update(z)`` calls each mode's ``update(z)`` alone, while the range-bearing
    EKF needs the detection's own-ship pose for h(x), its Jacobian and R: the IMM binds it here first."""

    def __init__(self, accel_noise_mps2: float) -> None:
        super().__init__(dim_x=4, dim_z=2)
        self.accel_noise_mps2 = accel_noise_mps2
        self.detection: Detection | None = None

    def update(self, z: np.ndarray) -> None:  # type: ignore[override]
        det = self.detection
        if det is None:
            raise ValueError("mode filter updated without its detection")
        super().update(z, jacobian, measure, R=noise(det), args=(det,), hx_args=(det,), residual=residual)
        # filterpy computes the likelihood lazily through scipy's multivariate_normal, which costs
        # more than the whole update here; for the 2-D innovation it is closed-form from S and S^-1.
        y = np.ravel(self.y)
        det_s = max(float(self.S[0, 0] * self.S[1, 1] - self.S[0, 1] * self.S[1, 0]), 1e-300)
        self._log_likelihood = -math.log(2 * math.pi) - 0.5 * math.log(det_s) - 0.5 * float(y @ self.SI @ y)
        self._likelihood = max(math.exp(self._log_likelihood), sys.float_info.min)

    def predict(self, u: np.ndarray | None = None) -> None:
        # IMMEstimator.predict passes u=None, which the EKF's B u (B empty, u = 0 by default) rejects.
        super().predict()


class ManoeuvreIMM(IMMEstimator):
    """filterpy's IMMEstimator over :class:`ModeFilter` modes, for asynchronous sweeps.

    filterpy mixes on every ``predict``; a track here is predicted to each detection's ping time and
    again to the sweep's end, so the Markov step (mixing) is taken on the first prediction of a scan
    only (``begin_scan``) and later ones just propagate the modes. On a scan without a detection the
    mode probabilities become the predicted ones (``miss``), which filterpy's update would have done.
    """

    def __init__(self, x0: np.ndarray, P0: np.ndarray, params: TrackerParams) -> None:
        filters = []
        for q in (params.accel_noise_mps2, params.manoeuvre_accel_noise_mps2):
            f = ModeFilter(q)
            f.x, f.P = x0.copy(), P0.copy()
            filters.append(f)
        onset, end = params.manoeuvre_onset_probability, params.manoeuvre_end_probability
        M = np.array([[1 - onset, onset], [end, 1 - end]])
        # Born in the stationary mode probabilities of M.
        super().__init__(filters, np.array([end, onset]), M)
        self.mix_pending = False
        self.log_likelihood = 0.0

    def begin_scan(self) -> None:
        self.mix_pending = True

    def predict_dt(self, dt: float) -> None:
        for f in self.filters:
            f.F, f.Q = transition(dt, f.accel_noise_mps2)
        if self.mix_pending:
            self.mix_pending = False
            self.predict()
        else:
            for f in self.filters:
                f.predict()
            self._compute_state_estimate()

    def update_detection(self, z: np.ndarray, det: Detection) -> None:
        """The update, and the log likelihood of ``det`` under the mode mixture (for the track score)."""
        prior = np.maximum(self.cbar, 1e-300)
        for f in self.filters:
            f.detection = det
        self.update(z)
        ell = np.log(prior) + np.array([f.log_likelihood for f in self.filters])
        self.log_likelihood = float(np.logaddexp.reduce(ell))

    def miss(self) -> None:
        self.mu = self.cbar.copy()
        self._compute_mixing_probabilities()

    def modes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Each mode as the association sees it, without changing anything: its predicted probability,
        the state and covariance it starts this scan's prediction from (mixed, if the scan's mixing is
        still to come), and its acceleration noise."""
        qs = np.array([f.accel_noise_mps2 for f in self.filters])
        if not self.mix_pending:
            return (
                self.cbar.copy(),
                np.array([f.x for f in self.filters]),
                np.array([f.P for f in self.filters]),
                qs,
            )
        xs = np.einsum("ij,ik->jk", self.omega, np.array([f.x for f in self.filters]))
        Ps = []
        for j in range(self.N):
            P = np.zeros((4, 4))
            for i, f in enumerate(self.filters):
                d = f.x - xs[j]
                P += self.omega[i, j] * (f.P + np.outer(d, d))
            Ps.append(P)
        return self.cbar.copy(), xs, np.array(Ps), qs

    def reset(self, x0: np.ndarray, P0: np.ndarray) -> None:
        for f in self.filters:
            f.x, f.P = x0.copy(), P0.copy()
        self._compute_state_estimate()


class Imm:
    """A :class:`ManoeuvreIMM` as a tracker's filter; its combined estimate is the track's."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, params: TrackerParams) -> None:
        self.imm = ManoeuvreIMM(x0, P0, params)

    @property
    def x(self) -> np.ndarray:
        return self.imm.x

    @property
    def cov(self) -> np.ndarray:
        return self.imm.P

    @property
    def mode_probabilities(self) -> np.ndarray:
        """(straight, manoeuvring), after the last update or miss."""
        return self.imm.mu.copy()

    def begin_scan(self) -> None:
        self.imm.begin_scan()

    def predict(self, dt: float) -> None:
        # The modes are checked where they can break, in the update; a prediction adds Q to them.
        self.imm.predict_dt(dt)
        self.imm.P = check_covariance(self.imm.P)

    def update(self, det: Detection) -> Update:
        y, S = innovation(self.imm.x, self.imm.P, det)
        nis = float(y @ np.linalg.solve(S, y))
        self.imm.update_detection(np.array([det.range_m, det.bearing_rad]), det)
        return Update(nis, self.imm.log_likelihood)

    def check(self) -> None:
        for f in self.imm.filters:
            f.P = check_covariance(f.P)
        self.imm.P = check_covariance(self.imm.P)

    def miss(self) -> None:
        self.imm.miss()

    def modes(self) -> Modes:
        return Modes(*self.imm.modes())

    def reset(self, x: np.ndarray, P: np.ndarray) -> None:
        self.imm.reset(x, P)
