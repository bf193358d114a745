"""The pilot-input failsafe, as ArduSub's ``FS_PILOT_INPUT`` and ``FS_PILOT_TIMEOUT``.

Prevents a vehicle driven from a joystick from sitting armed, or being driven on, after the pilot's
link goes. The core already zeroes stale input after ``FS_PILOT_TIMEOUT``; this says so once
("Lost manual control", CRITICAL, as ArduSub) and, with ``FS_PILOT_INPUT`` 2, disarms. Input counts
from the first MANUAL_CONTROL: a vehicle flying its mission that never had a pilot has none to lose
(ArduSub counts from boot, where its default only warns).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.vehicle import VehicleCore

ACTIONS = {0: "disabled", 1: "warning only", 2: "disarmed"}  # FS_PILOT_INPUT, ArduSub's numbers


@dataclass(frozen=True)
class PilotFailsafeParams:
    enable: int = 1  # ArduSub's default: warn

    def validate(self) -> None:
        if self.enable not in ACTIONS:
            raise ValueError("pilot_failsafe.enable is 0 (off), 1 (warn) or 2 (disarm)")


@dataclass
class PilotFailsafe:
    lost: bool = False

    def check(self, now_s: float, core: VehicleCore, p: PilotFailsafeParams) -> None:
        """On the core's clock (its pilot input's): declare the loss after the pilot timeout, while
        armed; its return is announced and changes nothing else."""
        pilot, timeout_s = core.pilot, core.params.failsafe.pilot_input_timeout_s
        if p.enable == 0 or pilot is None:
            return
        if now_s - pilot.stamp_s <= timeout_s:
            if self.lost:
                self.lost = False
                core.announce("Manual control back", mavlink.MAV_SEVERITY_WARNING)
            return
        if self.lost or not core.armed:
            return
        self.lost = True
        action = ACTIONS[1]
        if p.enable == 2:
            core.arm(False)
            action = ACTIONS[2]
        core.announce(f"Lost manual control {timeout_s:.0f} s, {action}", mavlink.MAV_SEVERITY_CRITICAL)
