"""What avoidance needs of a contact: D, N, V, psi, the rates of D and N, CPA and TCPA, with sigmas."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from estimation.angles import wrap
from estimation.models import transition


class TrackState(Protocol):
    """What an estimate is made from: a tracker's track, or the loop's view of one."""

    track_id: int
    stamp_s: float

    @property
    def x(self) -> np.ndarray: ...

    @property
    def cov(self) -> np.ndarray: ...

    def quality(self) -> float: ...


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
    track: TrackState, own: np.ndarray, t_s: float | None = None, accel_noise: float = 0.0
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
