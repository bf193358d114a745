"""Multi-contact tracking from range-bearing detections: one filterpy IMM (two EKF modes) per contact.

Roles as in Stone Soup, composed in :meth:`Tracker.step`: predict (nearly-constant velocity,
earth-fixed north/east), associate (chi-square gate, global nearest neighbour by
``scipy.optimize.linear_sum_assignment``),
update (EKF in Joseph form, as filterpy's ``ExtendedKalmanFilter.update`` computes it; then symmetrised
and checked positive definite), initiate (a tentative track per unassociated detection), confirm
(a sequential track score, or M of N) and delete (misses or covariance growth).

Confirmation by track score (Blackman and Popoli, *Design and Analysis of Modern Tracking Systems*,
6.2): the log-likelihood ratio of "contact" against "false echoes" adds, per sweep that could have
seen the track, ln(P_d / beta_FA) - ln(2 pi) - ln|S| / 2 - NIS / 2 for a hit (beta_FA the false-echo
density in range-bearing space) and ln(1 - P_d) for a miss; the track confirms when the score passes
ln((1 - beta) / alpha), Wald's sequential test with a false-confirmation probability alpha. A contact
whose returns fit a straight run confirms on its third or fourth detection whatever the pattern of
misses between them, where 4-of-5 waits, sometimes for ever, on a pattern such as 1101011. The two
errors do not cost the same everywhere: a track that would pass inside the safe distance, if real,
confirms at a larger alpha (after at least three detections), since missing it costs a pass inside
D_b and confirming clutter only a needless manoeuvre.

Measurement: range and bearing relative to the vehicle's bow, taken from the own-ship pose at ping
time, h(x) = (|p - p_own|, atan2(e - e_own, n - n_own) - psi_own). The heading's variance adds to the
bearing's, since a heading error rotates every bearing alike.

Why an IMM: the campaign's manoeuvring contacts turn 20-45 deg at once. One nearly-constant-velocity
filter, sure of the old velocity after a straight run, gates the next detections out and the contact
restarts as a new track, late (``ukwial bench tracking``, ``manoeuvring_contact``: lost after the turn
in 9 % of runs, 2.5 % with the IMM). A second, manoeuvring mode keeps a gate wide enough to take them.

Why EKF modes rather than UKF ones: range-bearing at tens of metres with a 1-3 deg beam is mildly
non-linear, the EKF reaches the Cramer-Rao bound there (``ukwial bench tracking``), and it costs a
fraction of the UKF's sigma-point updates per scan.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, IMMEstimator, MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.optimize import linear_sum_assignment
from scipy.special import logsumexp
from scipy.stats import chi2

from estimation.angles import wrap
from estimation.coverage import SectorCoverage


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


@dataclass(frozen=True)
class TrackerParams:
    accel_noise_mps2: float = 0.02  # nearly-constant velocity: white acceleration, m/s^2 per sqrt(Hz)
    # Per axis: the RMS speed of this prior (sigma sqrt 2 = 1.41 m/s) is about the fastest contact
    # expected (1.5 m/s). A wider one (1.5 per axis was the default) spreads a one-detection track's
    # gate over false echoes and scores a contact's early detections low, so it confirms later.
    initial_speed_sigma_mps: float = 1.0
    max_speed_mps: float = 2.0  # of any contact worth tracking underwater (the two-point speed gate)
    # "imm": filterpy's IMMEstimator over two EKF modes, this nearly-constant velocity and a
    # manoeuvring one of higher acceleration noise, so a contact that changes course is followed
    # within a sweep or two instead of leaving the gate of a filter sure of its old velocity; "ekf"
    # (the single nearly-constant-velocity filter) or "ukf" (filterpy's UnscentedKalmanFilter, Merwe
    # sigma points) otherwise.
    filter: str = "imm"
    # 0.2 m/s^2 per sqrt(Hz) gives 0.57 m/s of velocity sigma per axis over an 8 s sweep: a 45 deg
    # turn at 0.7 m/s. Mode changes per scan: straight to manoeuvring, and back. The onset trades
    # turns followed against the width of every track (CPA sigma, so D_b's inflation and time lost):
    # docs/decisions.md has the campaigns that chose it.
    manoeuvre_accel_noise_mps2: float = 0.2
    manoeuvre_onset_probability: float = 0.01
    manoeuvre_end_probability: float = 0.25
    gate_probability: float = 0.999
    confirmation: str = "score"  # or "m_of_n"
    # Track score: the detection probability and false-echo density the test assumes (a sonar with
    # about two false echoes per sweep of 125 m x 120 deg), and Wald's error probabilities.
    design_p_detect: float = 0.85
    clutter_density_per_m_rad: float = 0.008
    # alpha: a tentative track of false echoes confirming. A false contact costs a needless
    # manoeuvre, a late real one a pass inside D_b: 1e-2 against 1e-3 confirms about one sweep
    # sooner and doubles the false contacts per hour (ukwial bench tracking, ukwial campaign).
    false_track_probability: float = 1e-2
    missed_track_probability: float = 0.01  # beta: a real contact's tentative track dropped
    # A tentative track that, if real, would pass inside the safe distance confirms on weaker evidence:
    # at least threat_min_hits detections (so that its velocity is measured, not the prior's) and a
    # score that passes Wald's threshold at this false-confirmation probability. Missing a real
    # contact there costs a pass inside D_b; confirming clutter, a needless manoeuvre.
    threat_false_track_probability: float = 0.2
    threat_min_hits: int = 3
    threat_sigma_k: float = 2.0  # "inside": predicted CPA minus k sigma below the safe distance
    confirm_m: int = 4  # m_of_n: 3 of 5 lets clutter at one or two false echoes per scan form tracks
    confirm_n: int = 5
    delete_misses: int = 6  # P(6 misses in a row) at P_d = 0.8 is 6e-5; 4 lost tracks in the benchmark
    tentative_misses: int = 2
    max_position_sigma_m: float = 30.0
    # A confirmed contact outside the sonar's sector (abeam after a turn) is still there: it coasts
    # this far before it is forgotten, so avoidance keeps it, with its uncertainty, meanwhile.
    max_coast_sigma_m: float = 90.0

    def validate(self) -> None:
        if not 0 < self.gate_probability < 1 or self.confirm_m > self.confirm_n:
            raise ValueError("gate probability in (0, 1) and confirm_m <= confirm_n")
        if self.filter not in ("ekf", "ukf", "imm"):
            raise ValueError("filter must be ekf, ukf or imm")
        if not self.manoeuvre_accel_noise_mps2 > self.accel_noise_mps2:
            raise ValueError("manoeuvre_accel_noise_mps2 must be above accel_noise_mps2")
        if not (0 < self.manoeuvre_onset_probability < 1 and 0 < self.manoeuvre_end_probability < 1):
            raise ValueError("manoeuvre onset and end probabilities in (0, 1)")
        if self.max_coast_sigma_m < self.max_position_sigma_m:
            raise ValueError("max_coast_sigma_m must not be below max_position_sigma_m")
        if self.confirmation not in ("score", "m_of_n"):
            raise ValueError("confirmation must be score or m_of_n")
        if not (0 < self.design_p_detect < 1 and self.clutter_density_per_m_rad > 0):
            raise ValueError("design_p_detect in (0, 1) and clutter_density_per_m_rad positive")
        if not (0 < self.false_track_probability < 0.5 and 0 < self.missed_track_probability < 0.5):
            raise ValueError("false and missed track probabilities in (0, 0.5)")
        if not self.false_track_probability <= self.threat_false_track_probability < 0.5:
            raise ValueError("threat_false_track_probability in [false_track_probability, 0.5)")
        if self.threat_min_hits < 2 or self.threat_sigma_k < 0:
            raise ValueError("threat_min_hits at least 2 (a velocity), threat_sigma_k not negative")

    @property
    def confirm_score(self) -> float:
        return math.log((1 - self.missed_track_probability) / self.false_track_probability)

    @property
    def threat_confirm_score(self) -> float:
        return math.log((1 - self.missed_track_probability) / self.threat_false_track_probability)

    @property
    def drop_score(self) -> float:
        return math.log(self.missed_track_probability / (1 - self.false_track_probability))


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


@dataclass
class Track:
    track_id: int
    ekf: ExtendedKalmanFilter | UnscentedKalmanFilter | ManoeuvreIMM
    stamp_s: float
    hits: list[bool] = field(default_factory=list)  # per scan since birth, newest last
    confirmed: bool = False
    misses: int = 0
    last_nis: float | None = None
    score: float = 0.0  # log-likelihood ratio, contact against false echoes (0 at birth)
    coasting: bool = False  # confirmed, and outside what the last sweep could see

    @property
    def x(self) -> np.ndarray:
        return self.ekf.x

    @property
    def cov(self) -> np.ndarray:
        return self.ekf.P

    def set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        if isinstance(self.ekf, ManoeuvreIMM):
            self.ekf.reset(x, P)
        else:
            self.ekf.x, self.ekf.P = x, P

    def quality(self) -> float:
        recent = self.hits[-10:]
        return sum(recent) / len(recent) if recent else 0.0


def innovation(track: Track, det: Detection) -> tuple[np.ndarray, np.ndarray]:
    """The prior innovation y and its covariance S of ``det`` against ``track`` as it stands (predict
    it to the detection's time first): one pair of what ``Tracker.associate`` computes for all."""
    H = jacobian(track.x, det)
    S = H @ track.cov @ H.T + noise(det)
    return residual(np.array([det.range_m, det.bearing_rad]), measure(track.x, det)), S


@dataclass
class Tracker:
    params: TrackerParams = field(default_factory=TrackerParams)
    tracks: list[Track] = field(default_factory=list)
    next_id: int = 1
    deleted: int = 0
    covariance_resets: int = 0

    gate: float = field(init=False)

    def __post_init__(self) -> None:
        self.gate = float(chi2.ppf(self.params.gate_probability, 2))

    def predict(self, track: Track, t_s: float) -> None:
        dt = t_s - track.stamp_s
        if dt <= 0:
            return
        if isinstance(track.ekf, ManoeuvreIMM):
            # The modes are checked where they can break, in the update; a prediction adds Q to them.
            track.ekf.predict_dt(dt)
        elif isinstance(track.ekf, UnscentedKalmanFilter):
            track.ekf.Q = transition(dt, self.params.accel_noise_mps2)[1]
            track.ekf.predict(dt=dt)
        else:
            track.ekf.F, track.ekf.Q = transition(dt, self.params.accel_noise_mps2)
            track.ekf.predict()
        track.ekf.P = check_covariance(track.ekf.P)
        track.stamp_s = t_s

    def associate(
        self, detections: list[Detection], coverage: SectorCoverage | None = None, t_s: float | None = None
    ) -> dict[int, int]:
        """Track index -> detection index, by GNN over gated pairs (cost: NIS + log det S).

        With the sweep's ``coverage``, the cost and the gated statistic also carry -2 ln P_in, P_in
        the probability that the track (predicted to the sweep's end ``t_s``) was inside what the
        sweep saw: a detection's likelihood of coming from a track is P_in N(y; 0, S).

        The innovation of every track against every detection, vectorised over both: for
        a track (n, e) and a detection from (n_o, e_o, psi_o), H = [[dn/r, de/r], [-de/r^2, dn/r^2]]
        on the position block, S = H P_pos H^T + R, and the 2x2 inverse in closed form.
        """
        if not self.tracks or not detections:
            return {}
        big = 1e9
        own = np.array([[d.own_north_m, d.own_east_m, d.own_heading_rad] for d in detections])
        z = np.array([[d.range_m, d.bearing_rad] for d in detections])
        r_var = np.array([d.range_sigma_m**2 for d in detections])
        b_var = np.array([d.bearing_sigma_rad**2 + d.heading_sigma_rad**2 for d in detections])
        stamps = np.array([d.stamp_s for d in detections])
        end = float(stamps.max()) if t_s is None else t_s
        X = np.array([t.x for t in self.tracks])  # (T, 4)
        P = np.array([t.cov for t in self.tracks])  # (T, 4, 4)
        born = np.array([t.stamp_s for t in self.tracks])
        one_hit = np.array([sum(t.hits) == 1 for t in self.tracks])
        q2 = np.full(len(self.tracks), self.params.accel_noise_mps2**2)

        def position_block(dt: np.ndarray, P: np.ndarray = P, q2: np.ndarray = q2) -> np.ndarray:
            """Each track's position covariance predicted dt ahead: dt (T, K) -> (T, K, 2, 2)."""
            cross = (P[:, :2, 2:] + P[:, 2:, :2])[:, None]
            return (
                P[:, None, :2, :2]
                + dt[..., None, None] * cross
                + (dt * dt)[..., None, None] * P[:, None, 2:, 2:]
                + (q2[:, None] * dt**3 / 3)[..., None, None] * np.eye(2)
            )

        outside = np.zeros(len(self.tracks))
        p_in = np.ones(len(self.tracks))
        if coverage is not None:
            ahead = np.maximum(end - born, 0.0)
            p_in = coverage.probabilities(
                X[:, :2] + X[:, 2:] * ahead[:, None], position_block(ahead[:, None])[:, 0]
            )
            outside = -2.0 * np.log(np.maximum(p_in, 1e-12))
        # An IMM track enters once per mode, with the state its mode starts the scan from and its
        # predicted probability: the pair's likelihood is the mixture's, sum_j mu_j N(y; 0, S_j), and
        # the gate is any mode's. On the combined covariance alone, a manoeuvre's first detections
        # would fall outside a gate that the straight mode, nearly all of the mixture, keeps narrow.
        rows, mX, mP, mq2, mw = [], [], [], [], []
        for i, t in enumerate(self.tracks):
            if isinstance(t.ekf, ManoeuvreIMM):
                w, xs, Ps, qs = t.ekf.modes()
                for k in range(len(w)):
                    rows.append(i)
                    mX.append(xs[k])
                    mP.append(Ps[k])
                    mq2.append(qs[k] ** 2)
                    mw.append(w[k])
            else:
                rows.append(i)
                mX.append(X[i])
                mP.append(P[i])
                mq2.append(q2[i])
                mw.append(1.0)
        row = np.array(rows)
        RX, RP, Rq2 = np.array(mX), np.array(mP), np.array(mq2)
        # Each detection of a sweep has its own ping time: predict each track's position block to it.
        dt = np.maximum(stamps[None, :] - born[row][:, None], 0.0)  # (R, M)
        pn = RX[:, 0:1] + RX[:, 2:3] * dt
        pe = RX[:, 1:2] + RX[:, 3:4] * dt
        Ppp = position_block(dt, RP, Rq2)  # (R, M, 2, 2)
        dn, de = pn - own[None, :, 0], pe - own[None, :, 1]
        r2 = np.maximum(dn * dn + de * de, 1e-9)
        r = np.sqrt(r2)
        y0 = z[None, :, 0] - r
        y1 = np.remainder(z[None, :, 1] - (np.arctan2(de, dn) - own[None, :, 2]) + np.pi, 2 * np.pi) - np.pi
        h = np.stack([np.stack([dn / r, de / r], -1), np.stack([-de / r2, dn / r2], -1)], -2)  # (R, M, 2, 2)
        S = h @ Ppp @ np.swapaxes(h, -1, -2)
        S[..., 0, 0] += r_var[None]
        S[..., 1, 1] += b_var[None]
        det_r = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
        nis_r = (
            S[..., 1, 1] * y0 * y0 - (S[..., 0, 1] + S[..., 1, 0]) * y0 * y1 + S[..., 0, 0] * y1 * y1
        ) / det_r
        if len(row) == len(self.tracks):
            nis, det = nis_r, det_r
            ok = nis <= self.gate
        else:
            # -2 ln sum_j mu_j N_j, as "nis + ln det" of one equivalent Gaussian (det 1). Every
            # track of a tracker has the same filter, so the rows are K modes per track in order.
            K = len(row) // len(self.tracks)
            if K * len(self.tracks) != len(row):
                raise RuntimeError("tracks of one tracker must share one filter kind")
            ell = np.log(np.maximum(np.array(mw), 1e-300))[:, None] - 0.5 * (nis_r + np.log(det_r))
            nis = -2.0 * logsumexp(ell.reshape(len(self.tracks), K, -1), axis=1)
            det = np.ones_like(nis)
            ok = (nis_r <= self.gate).reshape(len(self.tracks), K, -1).any(axis=1)
        nis = nis + outside[:, None]
        ok &= np.isfinite(nis)
        if one_hit.any():
            # A track born from one detection has no velocity yet: also bound the speed its second
            # detection implies, or a false echo's tentative track captures the real contact.
            bt = z[:, 1] + own[:, 2]
            zn, ze = own[:, 0] + z[:, 0] * np.cos(bt), own[:, 1] + z[:, 0] * np.sin(bt)
            spread = (P[:, 0, 0] + P[:, 1, 1])[:, None] + r_var[None]
            reach = self.params.max_speed_mps * np.maximum(stamps[None, :] - born[:, None], 0.0)
            reach = reach + 3.0 * np.sqrt(spread)
            near = np.hypot(zn[None] - X[:, 0:1], ze[None] - X[:, 1:2]) <= reach
            ok &= near | ~one_hit[:, None]
        # A pair is taken only where the detection is likelier from the track than a false echo with
        # the track missed: P_d P_in N(y; 0, S) > lambda (1 - P_d P_in). Without this, a track that
        # has coasted out of the sector (its S wide, every echo inside its gate) takes the first false
        # echo when it comes back into view and is dragged off the contact.
        pd = self.params.design_p_detect
        keep_cost = 2.0 * math.log(pd / (2 * math.pi * self.params.clutter_density_per_m_rad)) - 2.0 * np.log(
            np.maximum(1.0 - pd * np.clip(p_in, 0.0, 1.0), 1e-12)
        )
        # Cost: NIS + log det S (the negative log likelihood), less what keeping the pair must beat.
        cost = np.where(ok, nis + np.log(np.where(ok, det, 1.0)) - keep_cost[:, None], big)
        # Tracks with two or more detections are assigned first, one-detection tracks then share out
        # what is left. A one-detection track has no velocity, so its gate is wide and cheap to
        # enter: left to compete, the contact's own fresh track (started from its second detection,
        # below) takes its third detection from the track that holds the first two whenever that
        # track's two-point velocity is off by a sigma or two, and the contact's history restarts.
        pairs: dict[int, int] = {}
        taken: set[int] = set()
        for rows_sel in (np.flatnonzero(~one_hit).tolist(), np.flatnonzero(one_hit).tolist()):
            cols_sel = [j for j in range(len(detections)) if j not in taken]
            if not rows_sel or not cols_sel:
                continue
            # Each track also has its own "missed" column at cost 0, so leaving it unassigned is an
            # option and the assignment maximises the summed log likelihood ratio, not the count.
            sub = cost[np.ix_(rows_sel, cols_sel)]
            miss = np.full((len(rows_sel), len(rows_sel)), big)
            np.fill_diagonal(miss, 0.0)
            sub = np.hstack([sub, miss])
            for a, b in zip(*linear_sum_assignment(sub), strict=True):
                if b < len(cols_sel) and sub[a, b] < 0.0:
                    pairs[rows_sel[a]] = cols_sel[b]
                    taken.add(cols_sel[b])
        return pairs

    def update(self, track: Track, det: Detection) -> None:
        z = np.array([det.range_m, det.bearing_rad])
        p = self.params
        if isinstance(track.ekf, ManoeuvreIMM):
            y, S = innovation(track, det)
            track.last_nis = float(y @ np.linalg.solve(S, y))
            track.ekf.update_detection(z, det)
            track.score += math.log(p.design_p_detect / p.clutter_density_per_m_rad)
            track.score += track.ekf.log_likelihood
            try:
                for f in track.ekf.filters:
                    f.P = check_covariance(f.P)
                track.ekf.P = check_covariance(track.ekf.P)
            except CovarianceError:
                self.covariance_resets += 1
                track.set_state(*initial_state(det, p.initial_speed_sigma_mps))
            return
        if isinstance(track.ekf, UnscentedKalmanFilter):
            # filterpy's UKF update is not in Joseph form and never symmetrises: check_covariance below.
            # The sigma points must be those of the current state (predict may have been a no-op).
            track.ekf.sigmas_f = track.ekf.points_fn.sigma_points(track.ekf.x, track.ekf.P)
            track.ekf.update(z, R=noise(det), hx=lambda x: measure(x, det))
        else:
            track.ekf.update(
                z, jacobian, measure, R=noise(det), args=(det,), hx_args=(det,), residual=residual
            )
        # filterpy keeps the prior innovation and its covariance (and inverse) of the update it ran.
        y, S, SI = np.ravel(track.ekf.y), track.ekf.S, track.ekf.SI
        track.last_nis = float(y @ SI @ y)
        track.score += (
            math.log(p.design_p_detect / p.clutter_density_per_m_rad)
            - math.log(2 * math.pi)
            - 0.5 * math.log(max(float(np.linalg.det(S)), 1e-300))
            - 0.5 * track.last_nis
        )
        try:
            track.ekf.P = check_covariance(track.ekf.P)
        except CovarianceError:
            # Keep the track but restart its uncertainty from this detection.
            self.covariance_resets += 1
            track.set_state(*initial_state(det, self.params.initial_speed_sigma_mps))

    def _threatens(self, track: Track, own: np.ndarray, distance_m: float) -> bool:
        """Enough evidence for a contact that, if real, passes inside ``distance_m`` of ``own``."""
        p = self.params
        if sum(track.hits) < p.threat_min_hits or track.score < p.threat_confirm_score:
            return False
        e = estimate(track, own)
        return e.tcpa_s > 0 and e.cpa_m - p.threat_sigma_k * e.sigma["cpa_m"] < distance_m

    def initiate(self, det: Detection) -> Track:
        x0, P0 = initial_state(det, self.params.initial_speed_sigma_mps)
        ekf: ExtendedKalmanFilter | UnscentedKalmanFilter | ManoeuvreIMM
        if self.params.filter == "imm":
            ekf = ManoeuvreIMM(x0, P0, self.params)
        else:
            ekf = make_ukf() if self.params.filter == "ukf" else ExtendedKalmanFilter(dim_x=4, dim_z=2)
            ekf.x, ekf.P = x0, P0
        track = Track(self.next_id, ekf, det.stamp_s, hits=[True])
        self.next_id += 1
        return track

    def step(
        self,
        t_s: float,
        detections: list[Detection],
        coverage: SectorCoverage | None = None,
        own: np.ndarray | None = None,
        threat_distance_m: float | None = None,
    ) -> list[Track]:
        """One scan (a sonar sweep) ending at ``t_s``. Detections keep their own ping times: the
        association predicts each track to each detection's time, each update happens at its
        detection's time, and then every track is predicted to ``t_s``. ``coverage`` says whether the
        sweep could have seen a track: a confirmed one outside the sonar's sector or range (a contact
        abeam after a turn) coasts without counting misses, until its covariance grows too large;
        tentative tracks count every miss, so clutter still dies in two sweeps. With ``own`` (the own
        ship's n, e, vn, ve at ``t_s``) and ``threat_distance_m`` (the safe distance), a tentative
        track whose predicted CPA comes inside that distance confirms on the weaker evidence of
        ``threat_false_track_probability``."""
        p = self.params
        for t in self.tracks:
            if isinstance(t.ekf, ManoeuvreIMM):
                t.ekf.begin_scan()
        pairs = self.associate(detections, coverage, t_s)
        # A detection that gives a one-detection track its second point also starts a track of its
        # own: with a single point the velocity is unknown, so a false echo's fresh track can take a
        # contact's detection, and without this the contact would lose that detection to it.
        used = {j for i, j in pairs.items() if sum(self.tracks[i].hits) > 1}
        for i, t in enumerate(self.tracks):
            if i in pairs:
                d = detections[pairs[i]]
                self.predict(t, d.stamp_s)
                self.update(t, d)
                t.hits.append(True)
                t.misses = 0
            t.coasting = i not in pairs and coverage is not None and t.confirmed and not coverage.covers(t.x)
            if i not in pairs:
                t.last_nis = None
                if not t.coasting:
                    t.hits.append(False)
                    t.misses += 1
                    t.score += math.log(1 - p.design_p_detect)
            self.predict(t, t_s)
            if i not in pairs and isinstance(t.ekf, ManoeuvreIMM):
                t.ekf.miss()  # after the scan's mixing, which used the probabilities before it
            if not t.confirmed:
                if p.confirmation == "score":
                    t.confirmed = t.score >= p.confirm_score
                else:
                    t.confirmed = sum(t.hits[-p.confirm_n :]) >= p.confirm_m
            if not t.confirmed and own is not None and threat_distance_m is not None:
                t.confirmed = self._threatens(t, own, threat_distance_m)
        keep = []
        for t in self.tracks:
            sigma = math.sqrt(max(t.cov[0, 0] + t.cov[1, 1], 0.0))
            # A tentative track dies on two consecutive misses: a real contact at P_d = 0.8 survives
            # single misses, clutter does not. With the track score, one that has shown a run (two or
            # more detections) lives until its score says false echoes.
            if p.confirmation == "score" and sum(t.hits) > 1:
                tentative_dead = not t.confirmed and t.score <= p.drop_score
            else:
                tentative_dead = not t.confirmed and t.misses >= p.tentative_misses
            # Covariance growth says a track has lost its contact; a single detection has no
            # velocity yet and grows by the full speed prior, so it dies on its misses alone.
            limit = p.max_coast_sigma_m if t.coasting else p.max_position_sigma_m
            grown = sum(t.hits) > 1 and sigma > limit
            if t.misses >= p.delete_misses or grown or tentative_dead:
                self.deleted += 1
            else:
                keep.append(t)
        self.tracks = keep + [self.initiate(d) for j, d in enumerate(detections) if j not in used]
        return [t for t in self.tracks if t.confirmed]


@dataclass(frozen=True)
class ContactEstimate:
    """What avoidance needs of contact j, with one-sigma uncertainties (linearised)."""

    track_id: int
    stamp_s: float
    distance_m: float
    bearing_rad: float  # true bearing from the own vehicle, clockwise from north
    speed_mps: float
    course_rad: float
    range_rate_mps: float
    bearing_rate_radps: float
    cpa_m: float
    tcpa_s: float
    sigma: dict[str, float]
    quality: float


def relative_kinematics(x: np.ndarray, own: np.ndarray) -> np.ndarray:
    """(D, N, V, psi, dD/dt, dN/dt, CPA, TCPA) of contact state x seen from own = (n, e, vn, ve).

    dD/dt = p.w / D and dN/dt = (p_n w_e - p_e w_n) / D^2 for relative position p and velocity w;
    TCPA = -p.w / |w|^2 (clamped at 0: a contact already past has its CPA now), CPA = |p + w TCPA|.
    """
    p = x[:2] - own[:2]
    w = x[2:4] - own[2:4]
    D = math.hypot(p[0], p[1])
    N = math.atan2(p[1], p[0])
    V = math.hypot(x[2], x[3])
    psi = math.atan2(x[3], x[2])
    Ddot = float(p @ w) / D
    Ndot = float(p[0] * w[1] - p[1] * w[0]) / (D * D)
    w2 = float(w @ w)
    tcpa = max(0.0, -float(p @ w) / w2) if w2 > 1e-12 else 0.0
    cpa = float(np.hypot(*(p + w * tcpa)))
    return np.array([D, N, V, psi, Ddot, Ndot, cpa, tcpa])


KINEMATICS = (
    "distance_m",
    "bearing_rad",
    "speed_mps",
    "course_rad",
    "range_rate_mps",
    "bearing_rate_radps",
    "cpa_m",
    "tcpa_s",
)
ANGLES = (1, 3)


def kinematics_jacobian(x: np.ndarray, own: np.ndarray) -> np.ndarray:
    """d(relative_kinematics)/dx in closed form (rows D, N, V, psi, dD/dt, dN/dt, CPA, TCPA).

    With p and w the relative position and velocity: dD/dp = p/D; dN/dp = (-p_e, p_n)/D^2;
    dV/dv = v/V; dpsi/dv = (-v_e, v_n)/V^2; d(dD/dt)/dp = w/D - (p.w) p/D^3, d(dD/dt)/dw = p/D;
    with c = p_n w_e - p_e w_n, d(dN/dt)/dp = (w_e, -w_n)/D^2 - 2 c p/D^4, d(dN/dt)/dw = (-p_e, p_n)/D^2;
    TCPA = -p.w/|w|^2 gives dTCPA/dp = -w/|w|^2, dTCPA/dw = -p/|w|^2 + 2 (p.w) w/|w|^4; and at the
    closest point CPA = |c|/|w|, so dCPA/dp = sign(c) (w_e, -w_n)/|w| and
    dCPA/dw = sign(c) ((-p_e, p_n)/|w| - c w/|w|^3). A clamped TCPA (contact already past) has
    CPA = D and no TCPA derivative.
    """
    p = x[:2] - own[:2]
    w = x[2:4] - own[2:4]
    v = x[2:4]
    D2 = float(p @ p)
    D = math.sqrt(D2)
    J = np.zeros((8, 4))
    if D < 1e-9:
        return J
    J[0, :2] = p / D
    J[1, :2] = np.array([-p[1], p[0]]) / D2
    V2 = float(v @ v)
    if V2 > 1e-18:
        J[2, 2:] = v / math.sqrt(V2)
        J[3, 2:] = np.array([-v[1], v[0]]) / V2
    pw = float(p @ w)
    J[4, :2] = w / D - pw * p / (D2 * D)
    J[4, 2:] = p / D
    c = float(p[0] * w[1] - p[1] * w[0])
    J[5, :2] = np.array([w[1], -w[0]]) / D2 - 2 * c * p / (D2 * D2)
    J[5, 2:] = np.array([-p[1], p[0]]) / D2
    w2 = float(w @ w)
    tcpa = -pw / w2 if w2 > 1e-12 else 0.0
    if tcpa > 0:
        # CPA = |m|, m = c / |w| the signed miss distance; its gradient stays defined on a collision
        # course (m = 0), where that of |r| does not, and there it gives the CPA's honest spread.
        wn = math.sqrt(w2)
        sign = 1.0 if c >= 0 else -1.0
        J[6, :2] = sign * np.array([w[1], -w[0]]) / wn
        J[6, 2:] = sign * (np.array([-p[1], p[0]]) / wn - c * w / (w2 * wn))
        J[7, :2] = -w / w2
        J[7, 2:] = -p / w2 + 2 * pw * w / (w2 * w2)
    else:
        J[6] = J[0]
    return J


def kinematics_jacobian_numeric(x: np.ndarray, own: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """d(relative_kinematics)/dx by central differences (exact to O(eps^2) for these smooth maps);
    the check on :func:`kinematics_jacobian`."""
    J = np.zeros((8, 4))
    for k in range(4):
        d = np.zeros(4)
        d[k] = eps * max(1.0, abs(x[k]))
        f1, f0 = relative_kinematics(x + d, own), relative_kinematics(x - d, own)
        diff = f1 - f0
        for a in ANGLES:
            diff[a] = wrap(diff[a])
        J[:, k] = diff / (2 * d[k])
    return J


def estimate(
    track: Track, own: np.ndarray, t_s: float | None = None, accel_noise: float = 0.0
) -> ContactEstimate:
    """The contact seen from ``own`` (n, e, vn, ve); predicted to ``t_s`` when given (between sweeps)."""
    x, P = track.x, track.cov
    if t_s is not None and t_s > track.stamp_s:
        F, Q = transition(t_s - track.stamp_s, accel_noise)
        x, P = F @ x, F @ P @ F.T + Q
    k = relative_kinematics(x, own)
    J = kinematics_jacobian(x, own)
    cov = J @ P @ J.T
    sig = {name: float(math.sqrt(max(cov[i, i], 0.0))) for i, name in enumerate(KINEMATICS)}
    return ContactEstimate(
        track.track_id,
        track.stamp_s if t_s is None else max(t_s, track.stamp_s),
        *(float(v) for v in k),
        sigma=sig,
        quality=track.quality(),
    )
