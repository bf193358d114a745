"""The battery: DroneCAN BatteryInfo read into SYS_STATUS and BATTERY_STATUS, and ArduSub's battery
failsafes.

As ArduPilot's battery monitor: the charge used is the current integrated between readings; the
voltage below ``BATT_LOW_VOLT`` without a break for ``BATT_LOW_TIMER``, or the capacity left
(``BATT_CAPACITY`` less the charge used) below ``BATT_LOW_MAH``, is "Battery 1 is low"; the same with
``BATT_CRT_VOLT``/``BATT_CRT_MAH`` is "critical", which may follow low and takes precedence. Each is
said once (CRITICAL) and never clears, as ArduPilot's do not, and is acted on per
``BATT_FS_LOW_ACT``/``BATT_FS_CRT_ACT`` as ArduSub numbers them: 0 none and 1 warn (the text either
way), 2 disarm; 3 (surface mode) is refused, this vehicle has none. Thresholds of 0 are off; a mAh
threshold needs a capacity above it. Timed on the vehicle's clock, as the pilot-input and sonar
failsafes. No BatteryInfo heard, or none for ``STALE_S``, is "unknown", never a made-up value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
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
    capacity_mah: float = 0.0  # BATT_CAPACITY: 0 unknown, the mAh thresholds off
    low_mah: float = 0.0
    crt_volt: float = 0.0
    crt_mah: float = 0.0
    fs_crt_act: int = 0

    def validate(self) -> None:
        for name, act in (("fs_low_act", self.fs_low_act), ("fs_crt_act", self.fs_crt_act)):
            if act == 3:
                raise ValueError(
                    f"battery_failsafe.{name} 3 (surface mode): this vehicle has no surface mode"
                )
            if act not in ACTIONS:
                raise ValueError(f"battery_failsafe.{name} is 0 (none), 1 (warn) or 2 (disarm)")
        if not 0.0 <= self.low_volt <= 100.0 or not 0.0 <= self.low_timer_s <= 120.0:
            raise ValueError("battery_failsafe.low_volt is 0-100 V, low_timer_s 0-120 s")
        if not 0.0 <= self.crt_volt <= 100.0:
            raise ValueError("battery_failsafe.crt_volt is 0-100 V")
        if not all(0.0 <= v <= 1e6 for v in (self.capacity_mah, self.low_mah, self.crt_mah)):
            raise ValueError("battery_failsafe.capacity_mah, low_mah and crt_mah are 0-1000000 mAh")
        # ArduPilot's arming check: the critical level below the low one, where both are set.
        if self.crt_volt > 0 and self.low_volt > 0 and self.crt_volt >= self.low_volt:
            raise ValueError("battery_failsafe.crt_volt must be below low_volt")
        if self.crt_mah > 0 and self.low_mah > 0 and self.crt_mah >= self.low_mah:
            raise ValueError("battery_failsafe.crt_mah must be below low_mah")


@dataclass(frozen=True)
class BatteryReading:
    voltage_v: float
    current_a: float | None  # None: not measured
    remaining_pct: int | None
    stamp_s: float
    low: bool = False  # the low (or critical) battery failsafe declared
    critical: bool = False
    consumed_mah: float | None = None  # None: no current measured yet


@dataclass
class BatteryMonitor:
    """The last BatteryInfo taken, the charge used, and the low and critical failsafes."""

    reading: BatteryReading | None = None
    low: bool = False  # declared: low or critical
    critical: bool = False
    consumed_mah: float | None = None
    rejected: int = 0
    _below_since_s: dict[str, float | None] = field(default_factory=dict)

    def on_info(self, info: Any, now_s: float | None) -> None:
        """A BatteryInfo; one whose voltage is not a finite positive number is counted and dropped."""
        voltage = float(info.voltage)
        if now_s is None or not math.isfinite(voltage) or not 0.0 < voltage < 1000.0:
            self.rejected += 1
            return
        current = float(info.current)
        current_a = current if math.isfinite(current) and abs(current) < 10_000.0 else None
        last = self.reading
        if current_a is not None:
            self.consumed_mah = self.consumed_mah or 0.0
            if last is not None and last.current_a is not None and 0.0 < now_s - last.stamp_s <= STALE_S:
                # Trapezoids of ampere-seconds; a gap longer than a stale reading is not guessed at.
                self.consumed_mah += (last.current_a + current_a) / 2 * (now_s - last.stamp_s) / 3.6
        soc = int(info.state_of_charge_pct)
        self.reading = BatteryReading(voltage, current_a, soc if 0 <= soc <= 100 else None, now_s)

    def fresh(self, now_s: float | None) -> BatteryReading | None:
        """The last reading if it is not stale, with the failsafes' state and the charge used."""
        r = self.reading
        if r is None or now_s is None or now_s - r.stamp_s > STALE_S:
            return None
        return replace(r, low=self.low, critical=self.critical, consumed_mah=self.consumed_mah)

    def arming_block(self, p: BatteryFailsafeParams) -> tuple[int, str] | None:
        """No arming once the battery is low with an action configured, as ArduPilot's arming check
        refuses with a battery failsafe active ("Battery 1 below minimum arming voltage" aside)."""
        if (p.fs_low_act >= 1 and self.low) or (p.fs_crt_act >= 1 and self.critical):
            return mavlink.MAV_RESULT_DENIED, "Arm: battery low"
        return None

    def _voltage_below(
        self, level: str, threshold: float, r: BatteryReading, now_s: float, timer_s: float
    ) -> bool:
        if threshold <= 0.0 or r.voltage_v >= threshold:
            self._below_since_s[level] = None
            return False
        since = self._below_since_s.get(level)
        if since is None:
            since = self._below_since_s[level] = r.stamp_s
        return now_s - since >= timer_s

    def _capacity_below(self, threshold: float, p: BatteryFailsafeParams) -> bool:
        used = self.consumed_mah
        return 0.0 < threshold < p.capacity_mah and used is not None and p.capacity_mah - used < threshold

    def check(self, now_s: float, core: VehicleCore, p: BatteryFailsafeParams) -> None:
        r = self.fresh(now_s)
        if self.critical or r is None:
            return
        timer = p.low_timer_s
        critical = self._voltage_below("critical", p.crt_volt, r, now_s, timer) or self._capacity_below(
            p.crt_mah, p
        )
        low = self._voltage_below("low", p.low_volt, r, now_s, timer) or self._capacity_below(p.low_mah, p)
        if critical:
            self.critical = self.low = True
            self._declare("critical", p.fs_crt_act, r, core)
        elif low and not self.low:
            self.low = True
            self._declare("low", p.fs_low_act, r, core)

    def _declare(self, level: str, act: int, r: BatteryReading, core: VehicleCore) -> None:
        """ArduPilot's text (the disarm, if act 2 makes one, is said after it by the core)."""
        used = "" if self.consumed_mah is None else f" used {self.consumed_mah:.0f} mAh"
        core.announce(f"Battery 1 is {level} {r.voltage_v:.2f}V{used}", mavlink.MAV_SEVERITY_CRITICAL)
        if act == 2 and core.armed:
            core.arm(False)


def battery_status(r: BatteryReading | None) -> mavlink.MAVLink_battery_status_message | None:
    """BATTERY_STATUS as ArduPilot sends it for a pack without cell voltages: the total in the first
    cell's place, the rest "not sent"; None with no fresh reading."""
    if r is None:
        return None
    cells = [min(0xFFFE, round(r.voltage_v * 1000))] + [0xFFFF] * 9
    current = -1 if r.current_a is None else max(-1, min(32767, round(r.current_a * 100)))
    used = -1 if r.consumed_mah is None else min(2**31 - 1, round(r.consumed_mah))
    state = (
        mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
        if r.critical
        else mavlink.MAV_BATTERY_CHARGE_STATE_LOW
        if r.low
        else mavlink.MAV_BATTERY_CHARGE_STATE_OK
    )
    return mavlink.MAVLink_battery_status_message(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LION,
        0x7FFF,  # temperature not measured
        cells,
        current,
        used,
        -1,  # energy used not measured
        -1 if r.remaining_pct is None else r.remaining_pct,
        0,
        state,
    )
