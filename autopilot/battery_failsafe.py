"""The battery: DroneCAN BatteryInfo read into SYS_STATUS, and ArduSub's low-battery failsafe.

As ArduPilot's battery monitor: the voltage below ``BATT_LOW_VOLT`` (0: off) without a break for
``BATT_LOW_TIMER`` is "Battery 1 is low" (CRITICAL, said once; the failsafe does not clear, as
ArduPilot's does not), acted on per ``BATT_FS_LOW_ACT`` as ArduSub numbers it: 0 none and 1 warn
(the text either way), 2 disarm; 3 (surface mode) is refused, this vehicle has none. Timed on the
vehicle's clock, as the pilot-input and sonar failsafes. No BatteryInfo heard, or none for
``STALE_S``, is "unknown" in SYS_STATUS, never a made-up value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.vehicle import VehicleCore

ACTIONS = {0: "none", 1: "warning only", 2: "disarmed"}
STALE_S = 5.0  # BatteryInfo comes at 0.2-1 Hz


@dataclass(frozen=True)
class BatteryFailsafeParams:
    low_volt: float = 0.0  # ArduSub's default: off, since the threshold is the pack's
    low_timer_s: float = 10.0
    fs_low_act: int = 0

    def validate(self) -> None:
        if self.fs_low_act == 3:
            raise ValueError("battery_failsafe.fs_low_act 3 (surface mode): this vehicle has no surface mode")
        if self.fs_low_act not in ACTIONS:
            raise ValueError("battery_failsafe.fs_low_act is 0 (none), 1 (warn) or 2 (disarm)")
        if not 0.0 <= self.low_volt <= 100.0 or not 0.0 <= self.low_timer_s <= 120.0:
            raise ValueError("battery_failsafe.low_volt is 0-100 V, low_timer_s 0-120 s")


@dataclass(frozen=True)
class BatteryReading:
    voltage_v: float
    current_a: float | None  # None: not measured
    remaining_pct: int | None
    stamp_s: float
    low: bool = False  # the low-battery failsafe declared


@dataclass
class BatteryMonitor:
    """The last BatteryInfo taken, and the low-voltage failsafe."""

    reading: BatteryReading | None = None
    low: bool = False  # the failsafe declared
    rejected: int = 0
    _below_since_s: float | None = None

    def on_info(self, info: Any, now_s: float | None) -> None:
        """A BatteryInfo; one whose voltage is not a finite positive number is counted and dropped."""
        voltage = float(info.voltage)
        if now_s is None or not math.isfinite(voltage) or not 0.0 < voltage < 1000.0:
            self.rejected += 1
            return
        current = float(info.current)
        soc = int(info.state_of_charge_pct)
        self.reading = BatteryReading(
            voltage, current if math.isfinite(current) else None, soc if 0 <= soc <= 100 else None, now_s
        )

    def fresh(self, now_s: float | None) -> BatteryReading | None:
        """The last reading if it is not stale, with the failsafe's state."""
        r = self.reading
        if r is None or now_s is None or now_s - r.stamp_s > STALE_S:
            return None
        return replace(r, low=self.low)

    def arming_block(self, p: BatteryFailsafeParams) -> tuple[int, str] | None:
        """No arming once the battery is low with an action configured, as ArduPilot's arming check
        refuses with a battery failsafe active ("Battery 1 below minimum arming voltage" aside)."""
        if p.fs_low_act >= 1 and self.low:
            return mavlink.MAV_RESULT_DENIED, "Arm: battery low"
        return None

    def check(self, now_s: float, core: VehicleCore, p: BatteryFailsafeParams) -> None:
        r = self.fresh(now_s)
        if self.low or p.low_volt <= 0.0 or r is None:
            return
        if r.voltage_v >= p.low_volt:
            self._below_since_s = None
            return
        if self._below_since_s is None:
            self._below_since_s = r.stamp_s
        if now_s - self._below_since_s < p.low_timer_s:
            return
        self.low = True
        action = ""
        if p.fs_low_act == 2 and core.armed:
            core.arm(False)
            action = ", disarmed"
        core.announce(f"Battery 1 is low {r.voltage_v:.2f}V{action}", mavlink.MAV_SEVERITY_CRITICAL)
