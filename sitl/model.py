"""The UKWIAL 3-DOF horizontal model in Fossen's form, integrated with fixed-step RK4.

State x = (north, east, psi, u, v, r, f_1..f_4): position and heading in NED, body velocities and the
actual thrust of the four horizontal thrusters, which follow their commands with a first-order lag.
Pure functions only: no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivers.config import from_mapping, load_toml
from drivers.thrusters import ThrusterLayout


@dataclass(frozen=True)
class RigidBodyParams:
    mass_kg: float = 175.0
    inertia_z_kgm2: float = 37.9


@dataclass(frozen=True)
class AddedMassParams:
    x_udot_kg: float = -87.5
    y_vdot_kg: float = -140.0
    n_rdot_kgm2: float = -22.7


@dataclass(frozen=True)
class DampingParams:
    x_u: float = -25.0
    x_uu: float = -260.0
    y_v: float = -40.0
    y_vv: float = -450.0
    n_r: float = -20.0
    n_rr: float = -48.0


@dataclass(frozen=True)
class ThrusterDynamicsParams:
    time_constant_s: float = 0.15
    command_timeout_s: float = 0.5
    bus_voltage_v: float = 48.0
    max_rpm: float = 3500.0
    max_power_w: float = 900.0

    def validate(self) -> None:
        if self.time_constant_s <= 0 or self.command_timeout_s <= 0:
            raise ValueError("time constants must be positive")


@dataclass(frozen=True)
class VehicleModel:
    rigid_body: RigidBodyParams = field(default_factory=RigidBodyParams)
    added_mass: AddedMassParams = field(default_factory=AddedMassParams)
    damping: DampingParams = field(default_factory=DampingParams)
    thrusters: ThrusterDynamicsParams = field(default_factory=ThrusterDynamicsParams)

    @property
    def m11(self) -> float:
        return self.rigid_body.mass_kg - self.added_mass.x_udot_kg

    @property
    def m22(self) -> float:
        return self.rigid_body.mass_kg - self.added_mass.y_vdot_kg

    @property
    def m33(self) -> float:
        return self.rigid_body.inertia_z_kgm2 - self.added_mass.n_rdot_kgm2

    @classmethod
    def load(cls, path: str | Path | None = None) -> VehicleModel:
        """The model from a TOML file; the packaged UKWIAL parameters when ``path`` is None."""
        if path is None:
            path = Path(__file__).with_name("ukwial.toml")
        return from_mapping(cls, load_toml(path), str(path))


STATE_SIZE = 10


def initial_state(north_m: float, east_m: float, heading_rad: float, u_mps: float = 0.0) -> np.ndarray:
    x = np.zeros(STATE_SIZE)
    x[0:4] = (north_m, east_m, heading_rad, u_mps)
    return x


def derivative(x: np.ndarray, thrust_cmd_n: np.ndarray, model: VehicleModel, B: np.ndarray) -> np.ndarray:
    """x_dot for the state layout above; ``thrust_cmd_n`` are the thrusters' commanded thrusts."""
    psi, u, v, r = x[2], x[3], x[4], x[5]
    f = x[6:10]
    d = model.damping
    m11, m22, m33 = model.m11, model.m22, model.m33
    # Products summed, not B @ f: a BLAS dot product fuses multiply-adds, and of a symmetric command
    # (all four thrusters equal) leaves about 1e-15 N m of yaw moment, which the open-loop Munk
    # moment below grows to 0.8 rad/s of yaw within two minutes (numpy 2.4 on this machine).
    tau = (B * f).sum(axis=1)
    # C(nu) nu with rigid-body plus added mass; the last term is the destabilising Munk moment.
    c = np.array([-m22 * v * r, m11 * u * r, (m22 - m11) * u * v])
    damp = np.array(
        [
            -(d.x_u + d.x_uu * abs(u)) * u,
            -(d.y_v + d.y_vv * abs(v)) * v,
            -(d.n_r + d.n_rr * abs(r)) * r,
        ]
    )
    nu_dot = (tau - c - damp) / np.array([m11, m22, m33])
    cpsi, spsi = math.cos(psi), math.sin(psi)
    out = np.empty(STATE_SIZE)
    out[0] = cpsi * u - spsi * v
    out[1] = spsi * u + cpsi * v
    out[2] = r
    out[3:6] = nu_dot
    out[6:10] = (thrust_cmd_n - f) / model.thrusters.time_constant_s
    return out


def rk4_step(
    x: np.ndarray, thrust_cmd_n: np.ndarray, dt_s: float, model: VehicleModel, B: np.ndarray
) -> np.ndarray:
    """One fixed RK4 step with the commands held over the step."""
    k1 = derivative(x, thrust_cmd_n, model, B)
    k2 = derivative(x + 0.5 * dt_s * k1, thrust_cmd_n, model, B)
    k3 = derivative(x + 0.5 * dt_s * k2, thrust_cmd_n, model, B)
    k4 = derivative(x + dt_s * k3, thrust_cmd_n, model, B)
    out = x + dt_s / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out[2] = math.atan2(math.sin(out[2]), math.cos(out[2]))
    return out


def saturate_thrust(cmd_n: np.ndarray, layout: ThrusterLayout) -> np.ndarray:
    return np.clip(cmd_n, layout.lower(), layout.upper())
