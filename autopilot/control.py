"""Heading, yaw-rate, surge and sway control: setpoint -> wrench (X, Y, N).

Cascade for yaw: heading error -> yaw-rate reference (P, limited to the vehicle's turn-rate limit and
to a yaw acceleration limit) -> yaw moment (PI on rate plus model feedforward: inertia times the
reference's rate of change, damping and the Munk moment). Surge and sway: PI on body velocity with
model feedforward. The controller's model is its own (``ControlParams``), not the simulator's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from estimation.angles import wrap


@dataclass(frozen=True)
class ControlParams:
    heading_kp: float = 0.8  # 1/s: yaw-rate reference per radian of heading error
    yaw_rate_limit_dps: float = 10.0
    yaw_accel_limit_dps2: float = 15.0
    yaw_rate_bandwidth: float = 4.0  # 1/s
    yaw_rate_ki: float = 2.0  # 1/s^2
    surge_bandwidth: float = 1.5
    surge_ki: float = 0.4
    sway_bandwidth: float = 1.5
    sway_ki: float = 0.4
    accel_limit_mps2: float = 0.25
    max_speed_mps: float = 1.5
    position_kp: float = 0.3  # 1/s, for position hold
    hold_speed_limit_mps: float = 0.4
    # The controller's model of the vehicle (defaults: shared/UKWIAL-MODEL.md).
    m11_kg: float = 262.5
    m22_kg: float = 315.0
    m33_kgm2: float = 60.6
    x_u: float = -25.0
    x_uu: float = -260.0
    y_v: float = -40.0
    y_vv: float = -450.0
    n_r: float = -20.0
    n_rr: float = -48.0
    integrator_limit_n: float = 150.0

    def validate(self) -> None:
        for name in (
            "heading_kp",
            "yaw_rate_limit_dps",
            "yaw_accel_limit_dps2",
            "yaw_rate_bandwidth",
            "surge_bandwidth",
            "sway_bandwidth",
            "accel_limit_mps2",
            "max_speed_mps",
            "m11_kg",
            "m22_kg",
            "m33_kgm2",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive")


@dataclass(frozen=True)
class Demand:
    """What control is asked to do this cycle, resolved into the body frame."""

    surge_mps: float
    sway_mps: float
    heading_rad: float | None = None
    yaw_rate_radps: float | None = None


@dataclass
class Controller:
    params: ControlParams = field(default_factory=ControlParams)
    r_ref: float = 0.0
    u_ref: float = 0.0
    v_ref: float = 0.0
    i_yaw: float = 0.0
    i_surge: float = 0.0
    i_sway: float = 0.0

    def reset(self, u_mps: float = 0.0, v_mps: float = 0.0, r_radps: float = 0.0) -> None:
        self.r_ref, self.u_ref, self.v_ref = r_radps, u_mps, v_mps
        self.i_yaw = self.i_surge = self.i_sway = 0.0

    def yaw_rate_reference(self, demand: Demand, heading_rad: float) -> float:
        p = self.params
        limit = math.radians(p.yaw_rate_limit_dps)
        if demand.heading_rad is not None:
            r = p.heading_kp * wrap(demand.heading_rad - heading_rad) + (demand.yaw_rate_radps or 0.0)
        else:
            r = demand.yaw_rate_radps or 0.0
        return max(-limit, min(limit, r))

    def step(
        self, demand: Demand, *, heading_rad: float, u_mps: float, v_mps: float, r_radps: float, dt_s: float
    ) -> np.ndarray:
        p = self.params
        dt = max(0.0, min(dt_s, 0.2))
        # Yaw: rate reference limited in acceleration; its slope is the feedforward.
        r_target = self.yaw_rate_reference(demand, heading_rad)
        max_dr = math.radians(p.yaw_accel_limit_dps2) * dt
        r_new = self.r_ref + max(-max_dr, min(max_dr, r_target - self.r_ref))
        r_dot_ref = (r_new - self.r_ref) / dt if dt > 0 else 0.0
        self.r_ref = r_new
        e_r = self.r_ref - r_radps
        self.i_yaw = self._clamp(self.i_yaw + p.yaw_rate_ki * e_r * dt * p.m33_kgm2)
        damp_n = -(p.n_r + p.n_rr * abs(self.r_ref)) * self.r_ref
        munk = (p.m22_kg - p.m11_kg) * u_mps * v_mps
        n = p.m33_kgm2 * (r_dot_ref + p.yaw_rate_bandwidth * e_r) + self.i_yaw + damp_n + munk
        # Surge and sway: references ramp at the acceleration limit.
        max_dv = p.accel_limit_mps2 * dt
        u_target = max(-p.max_speed_mps, min(p.max_speed_mps, demand.surge_mps))
        v_target = max(-p.max_speed_mps, min(p.max_speed_mps, demand.sway_mps))
        u_prev, v_prev = self.u_ref, self.v_ref
        self.u_ref += max(-max_dv, min(max_dv, u_target - self.u_ref))
        self.v_ref += max(-max_dv, min(max_dv, v_target - self.v_ref))
        u_dot_ref = (self.u_ref - u_prev) / dt if dt > 0 else 0.0
        v_dot_ref = (self.v_ref - v_prev) / dt if dt > 0 else 0.0
        e_u, e_v = self.u_ref - u_mps, self.v_ref - v_mps
        self.i_surge = self._clamp(self.i_surge + p.surge_ki * e_u * dt * p.m11_kg)
        self.i_sway = self._clamp(self.i_sway + p.sway_ki * e_v * dt * p.m22_kg)
        x = (
            p.m11_kg * (u_dot_ref + p.surge_bandwidth * e_u)
            + self.i_surge
            - (p.x_u + p.x_uu * abs(self.u_ref)) * self.u_ref
            - p.m22_kg * v_mps * r_radps
        )
        y = (
            p.m22_kg * (v_dot_ref + p.sway_bandwidth * e_v)
            + self.i_sway
            - (p.y_v + p.y_vv * abs(self.v_ref)) * self.v_ref
            + p.m11_kg * u_mps * r_radps
        )
        return np.array([x, y, n])

    def _clamp(self, value: float) -> float:
        lim = self.params.integrator_limit_n
        return max(-lim, min(lim, value))
