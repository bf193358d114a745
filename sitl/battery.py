"""The vehicle's battery in the SITL: energy drawn by the hotel load and the thrusters, a terminal
voltage that falls with the charge and sags with the current, published as DroneCAN
``uavcan.equipment.power.BatteryInfo`` the way a smart battery or power module does."""

from __future__ import annotations

import math
from dataclasses import dataclass

import dronecan
import numpy as np


@dataclass(frozen=True)
class BatterySpec:
    """A 13-cell Li-ion pack of a 48 V class, as a work-class ROV's of UKWIAL's size carries."""

    enabled: bool = True
    full_v: float = 54.6
    empty_v: float = 39.0
    capacity_wh: float = 1000.0
    start_soc: float = 1.0
    hotel_w: float = 40.0  # computer, sensors, lights
    # A thruster's electrical power per N^1.5 of thrust (momentum theory: P grows as F^1.5);
    # 1.0 gives 3.3 kW at the 220 N limit.
    thruster_w_per_n15: float = 1.0
    internal_ohm: float = 0.05
    rate_hz: float = 1.0

    def validate(self) -> None:
        if not 0 < self.empty_v < self.full_v:
            raise ValueError("battery: 0 < empty_v < full_v")
        if self.capacity_wh <= 0 or not 0 <= self.start_soc <= 1 or self.hotel_w < 0:
            raise ValueError("battery: a positive capacity, start_soc in [0, 1], hotel_w >= 0")
        if self.thruster_w_per_n15 < 0 or self.internal_ohm < 0 or self.rate_hz <= 0:
            raise ValueError("battery: non-negative power and resistance, a positive rate")


@dataclass
class Battery:
    spec: BatterySpec
    used_wh: float = 0.0
    current_a: float = 0.0

    @property
    def soc(self) -> float:
        return max(0.0, self.spec.start_soc - self.used_wh / self.spec.capacity_wh)

    def open_circuit_v(self) -> float:
        s = self.spec
        return s.empty_v + (s.full_v - s.empty_v) * self.soc

    def step(self, thrust_n: np.ndarray, dt_s: float) -> None:
        """Draw this step's energy for the thrusts applied."""
        s = self.spec
        power_w = s.hotel_w + s.thruster_w_per_n15 * float(np.sum(np.abs(thrust_n) ** 1.5))
        self.current_a = power_w / self.open_circuit_v()
        self.used_wh += power_w * dt_s / 3600.0

    def voltage(self) -> float:
        return max(0.0, self.open_circuit_v() - self.current_a * self.spec.internal_ohm)

    def info(self) -> object:
        """The pack as BatteryInfo says it (NaN where a field is unknown, as the spec has it)."""
        s = self.spec
        return dronecan.uavcan.equipment.power.BatteryInfo(
            temperature=math.nan,
            voltage=self.voltage(),
            current=self.current_a,
            average_power_10sec=math.nan,
            remaining_capacity_wh=s.capacity_wh * self.soc,
            full_charge_capacity_wh=s.capacity_wh,
            hours_to_full_charge=0.0,
            status_flags=dronecan.uavcan.equipment.power.BatteryInfo().STATUS_FLAG_IN_USE,
            state_of_health_pct=127,  # STATE_OF_HEALTH_UNKNOWN
            state_of_charge_pct=round(100 * self.soc),
            state_of_charge_pct_stdev=1,
            battery_id=0,
            model_instance_id=1,
        )
