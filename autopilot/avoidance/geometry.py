"""The seed paper's kinematics with the safe distance D_b, derived analytically.

With the contact's true bearing N and distance D, own speed and course V_0, psi_0 and the contact's
V_j, psi_j, the relative velocity of the contact is w = V_j e(psi_j) - V_0 e(psi_0), e(a) = (cos a,
sin a) in (north, east). Its components along and across the line of sight give the paper's eq. (2):

    dD/dt = V_j cos(N - psi_j) - V_0 cos(N - psi_0)
    dN/dt = [V_j sin(psi_j - N) - V_0 sin(psi_0 - N)] / D

Advanced bearings, eqs. (6)-(7): N^1 = N - arcsin(D_b / D) (pass ahead of the contact's bow) and
N^2 = N + arcsin(D_b / D) (pass astern). Differentiating, with d/dt arcsin(D_b/D) =
-D_b dD/dt / (D sqrt(D^2 - D_b^2)), eqs. (8)-(9):

    dN^1/dt = dN/dt + D_b dD/dt / (D sqrt(D^2 - D_b^2))
    dN^2/dt = dN/dt - D_b dD/dt / (D sqrt(D^2 - D_b^2))

Since CPA = D |w_perp| / |w| with w_perp = D dN/dt and w_par = dD/dt, CPA = D_b exactly when
|dN/dt| sqrt(D^2 - D_b^2) = D_b |dD/dt|, that is when one advanced-bearing rate is zero: the relative
motion then runs along a tangent of the safe circle (the paper's parallel closing on to the advanced
point). The switching function delta(t) of eq. (14) is that rate for the chosen side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Encounter:
    """One contact as avoidance sees it (angles clockwise from north, radians)."""

    distance_m: float
    bearing_rad: float
    speed_mps: float
    course_rad: float


@dataclass(frozen=True)
class AdvancedBearings:
    n1_rad: float  # pass ahead of the contact's bow
    n2_rad: float  # pass astern
    n1_rate_radps: float
    n2_rate_radps: float
    range_rate_mps: float
    bearing_rate_radps: float


def rates(e: Encounter, own_speed_mps: float, own_course_rad: float) -> tuple[float, float]:
    """(dD/dt, dN/dt) from eq. (2)."""
    n = e.bearing_rad
    d_dot = e.speed_mps * math.cos(n - e.course_rad) - own_speed_mps * math.cos(n - own_course_rad)
    n_dot = (
        e.speed_mps * math.sin(e.course_rad - n) - own_speed_mps * math.sin(own_course_rad - n)
    ) / e.distance_m
    return d_dot, n_dot


def advanced_bearings(
    e: Encounter, own_speed_mps: float, own_course_rad: float, d_b_m: float
) -> AdvancedBearings:
    """Eqs. (6)-(9). Inside the safe circle (D <= D_b) the advanced bearings are undefined: ValueError."""
    if e.distance_m <= d_b_m:
        raise ValueError(f"inside the safe circle: D = {e.distance_m:.1f} m <= D_b = {d_b_m:.1f} m")
    lead = math.asin(d_b_m / e.distance_m)
    d_dot, n_dot = rates(e, own_speed_mps, own_course_rad)
    k = d_b_m * d_dot / (e.distance_m * math.sqrt(e.distance_m**2 - d_b_m**2))
    return AdvancedBearings(e.bearing_rad - lead, e.bearing_rad + lead, n_dot + k, n_dot - k, d_dot, n_dot)


def cpa(e: Encounter, own_speed_mps: float, own_course_rad: float) -> tuple[float, float]:
    """(CPA, TCPA) of straight runs from now; TCPA clamped at 0 for an opening contact."""
    d_dot, n_dot = rates(e, own_speed_mps, own_course_rad)
    w2 = d_dot**2 + (e.distance_m * n_dot) ** 2
    if w2 < 1e-18:
        return e.distance_m, 0.0
    tcpa = max(0.0, -e.distance_m * d_dot / w2)
    # Relative position at TCPA, in line-of-sight coordinates: (D + dD/dt t, D dN/dt t).
    return math.hypot(e.distance_m + d_dot * tcpa, e.distance_m * n_dot * tcpa), tcpa
