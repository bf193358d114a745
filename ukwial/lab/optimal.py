"""The numerical reference: minimum-time passage of an encounter (CasADi, IPOPT, direct collocation).

The kinematic reduction of the vehicle under our controller: position, heading psi, yaw rate r and
speed V, with the controller's limits |r| <= r_max (10 deg/s), |dr/dt| <= the yaw acceleration limit
(15 deg/s^2), 0 <= V <= the cruise speed and |dV/dt| <= the surge acceleration limit. Starting on the
track at cruise, reach the end of the track on it (heading along it, not turning) in minimum time,
never closer to contact j than D_b. Time loss is that time minus the track length over the cruise
speed. Trapezoidal collocation on N intervals with the free final time; the initial guess (and so the
side of each contact the optimum passes on) comes from a run of our method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.contacts import ContactSpec


@dataclass(frozen=True)
class OptimalResult:
    time_s: float
    time_loss_s: float
    cpa_m: float
    heading_change_deg: float
    north: list[float]
    east: list[float]
    solver_status: str


def _contact_xy(ca, spec: ContactSpec, t):
    """Contact position at symbolic time t, piecewise linear over its manoeuvres."""
    n, e = spec.north_m, spec.east_m
    course, speed = math.radians(spec.course_deg), spec.speed_mps
    t0 = 0.0
    pieces = []
    for m in spec.manoeuvres:
        pieces.append((t0, m.t_s, n, e, speed * math.cos(course), speed * math.sin(course)))
        n += speed * math.cos(course) * (m.t_s - t0)
        e += speed * math.sin(course) * (m.t_s - t0)
        t0 = m.t_s
        if m.course_deg is not None:
            course = math.radians(m.course_deg)
        if m.speed_mps is not None:
            speed = m.speed_mps
    last = (t0, math.inf, n, e, speed * math.cos(course), speed * math.sin(course))
    cn = last[2] + last[4] * (t - last[0])
    ce = last[3] + last[5] * (t - last[0])
    for a, b, pn, pe, vn, ve in reversed(pieces):
        cn = ca.if_else(t < b, pn + vn * (t - a), cn)
        ce = ca.if_else(t < b, pe + ve * (t - a), ce)
    return cn, ce


def solve(
    contacts: list[ContactSpec],
    d_b_m: float,
    track_end: tuple[float, float],
    cruise_mps: float,
    guess_t: np.ndarray,
    guess_n: np.ndarray,
    guess_e: np.ndarray,
    guess_psi: np.ndarray,
    *,
    yaw_rate_limit_dps: float = 10.0,
    yaw_accel_limit_dps2: float = 15.0,
    accel_limit_mps2: float = 0.25,
    intervals: int = 200,
) -> OptimalResult:
    import casadi as ca

    N = intervals
    opti = ca.Opti()
    X = opti.variable(5, N + 1)  # n, e, psi, r, V
    U = opti.variable(2, N)  # yaw acceleration, surge acceleration
    T = opti.variable()
    h = T / N
    n, e, psi, r, v = X[0, :], X[1, :], X[2, :], X[3, :], X[4, :]

    def f(x, u):
        return ca.vertcat(x[4] * ca.cos(x[2]), x[4] * ca.sin(x[2]), x[3], u[0], u[1])

    for k in range(N):
        # Trapezoidal collocation with the control held over the interval.
        opti.subject_to(X[:, k + 1] == X[:, k] + h / 2 * (f(X[:, k], U[:, k]) + f(X[:, k + 1], U[:, k])))
    rmax, amax = math.radians(yaw_rate_limit_dps), math.radians(yaw_accel_limit_dps2)
    opti.subject_to(opti.bounded(-rmax, r, rmax))
    opti.subject_to(opti.bounded(-amax, U[0, :], amax))
    opti.subject_to(opti.bounded(-accel_limit_mps2, U[1, :], accel_limit_mps2))
    opti.subject_to(opti.bounded(0.0, v, cruise_mps))
    opti.subject_to(X[:, 0] == ca.vertcat(0.0, 0.0, 0.0, 0.0, cruise_mps))
    course = math.atan2(track_end[1], track_end[0])
    opti.subject_to(n[N] == track_end[0])
    opti.subject_to(e[N] == track_end[1])
    opti.subject_to(psi[N] == course)
    opti.subject_to(r[N] == 0.0)
    opti.subject_to(opti.bounded(1.0, T, 5000.0))
    for spec in contacts:
        for k in range(N + 1):
            cn, ce = _contact_xy(ca, spec, k * h)
            opti.subject_to((n[k] - cn) ** 2 + (e[k] - ce) ** 2 >= d_b_m**2)
    opti.minimize(T)
    # Initial guess from our run, resampled on the collocation grid.
    t_end = float(guess_t[-1])
    grid = np.linspace(0.0, t_end, N + 1)
    opti.set_initial(T, t_end)
    opti.set_initial(n, np.interp(grid, guess_t, guess_n))
    opti.set_initial(e, np.interp(grid, guess_t, guess_e))
    gpsi = np.interp(grid, guess_t, np.unwrap(guess_psi))
    opti.set_initial(psi, gpsi)
    opti.set_initial(r, np.gradient(gpsi, grid))
    opti.set_initial(v, cruise_mps)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "max_iter": 3000, "tol": 1e-8})
    try:
        sol = opti.solve()
        status = "Solve_Succeeded"
        get = sol.value
    except RuntimeError:
        status = opti.stats().get("return_status", "failed")
        get = opti.debug.value
    t_opt = float(get(T))
    nn, ee, pp = np.asarray(get(n)).ravel(), np.asarray(get(e)).ravel(), np.asarray(get(psi)).ravel()
    dist = []
    for spec in contacts:
        for k in range(N + 1):
            cn, ce = _contact_xy(ca, spec, k * t_opt / N)
            dist.append(math.hypot(nn[k] - float(cn), ee[k] - float(ce)))
    length = math.hypot(*track_end)
    return OptimalResult(
        t_opt,
        t_opt - length / cruise_mps,
        min(dist) if dist else math.inf,
        float(np.degrees(np.max(np.abs(pp - course)))),
        nn.tolist(),
        ee.tolist(),
        status,
    )
