"""The ground-station failsafe, as ArduSub's ``FS_GCS_ENABLE`` and ``FS_GCS_TIMEOUT``.

Only a HEARTBEAT from a ground-station system id (``[mavlink] gcs_system_id`` .. ``_hi``) counts, and
with signing on only a signed one reaches this far (the router drops the rest). The loss is announced
once the heartbeat has been silent for the timeout, repeated every 30 s, and acted on while armed;
its return is announced and changes no mode: the vehicle does not go back to what it was doing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.link_policy import Commanders
from autopilot.modes import Mode
from autopilot.vehicle import VehicleCore

# FS_GCS_ENABLE, as ArduSub numbers them; ArduSub's 4 (surface mode) has no counterpart here.
ACTIONS = {0: "disabled", 1: "warning only", 2: "disarmed", 3: "holding position"}
REPEAT_S = 30.0  # ArduSub repeats the warning this often


@dataclass(frozen=True)
class GcsFailsafeParams:
    # 1: warn only. ArduSub's default is 2 (disarm); a vehicle on an acoustic or intermittent link
    # loses its ground station in the normal course of a dive, and disarming mid-track would also
    # end the avoidance that keeps it off the contacts.
    enable: int = 1
    timeout_s: float = 5.0

    def validate(self) -> None:
        if self.enable == 4:
            raise ValueError("gcs_failsafe.enable 4 (surface mode): this vehicle has no surface mode")
        if self.enable not in ACTIONS:
            raise ValueError("gcs_failsafe.enable is 0 (off), 1 (warn), 2 (disarm) or 3 (hold position)")
        if not 1.0 <= self.timeout_s <= 120.0:
            raise ValueError("gcs_failsafe.timeout_s is 1-120 s")


@dataclass
class GcsFailsafe:
    """The ground station's liveness on the monotonic clock, and what its loss does to the core."""

    heard_s: float | None = None  # the last ground-station heartbeat
    lost: bool = False
    greeting: list[str] = field(default_factory=list)  # CRITICAL texts for the first station heard
    _warned_s: float = -math.inf

    def heard(self, msg: Any, now_s: float, commanders: Commanders, core: VehicleCore) -> None:
        """A message that reached the vehicle; only a ground station's HEARTBEAT counts."""
        if msg.get_type() != "HEARTBEAT" or not commanders.is_ground_station(msg.get_srcSystem()):
            return
        if self.heard_s is None:
            for text in self.greeting:
                core.announce(text, mavlink.MAV_SEVERITY_CRITICAL)
        self.heard_s = now_s
        if self.lost:
            self.lost = False
            core.announce("GCS failsafe cleared", mavlink.MAV_SEVERITY_WARNING)

    def check(self, now_s: float, core: VehicleCore, p: GcsFailsafeParams) -> None:
        """Declare the loss after ``p.timeout_s`` of silence, act on it while armed, repeat the warning."""
        if p.enable == 0 or self.heard_s is None or now_s - self.heard_s <= p.timeout_s:
            return
        if self.lost:
            if now_s - self._warned_s >= REPEAT_S:
                self._warned_s = now_s
                core.announce("GCS failsafe: still no heartbeat", mavlink.MAV_SEVERITY_WARNING)
            return
        self.lost, self._warned_s = True, now_s
        action = "warning only"
        if core.armed and p.enable == 2:
            core.arm(False)
            action = ACTIONS[2]
        elif core.armed and p.enable == 3 and core.mode in (Mode.AUTO, Mode.GUIDED):
            result, _ = core.set_mode(Mode.POSHOLD)
            if result != mavlink.MAV_RESULT_ACCEPTED:  # no position to hold: stop instead
                core.arm(False)
            action = ACTIONS[3] if result == mavlink.MAV_RESULT_ACCEPTED else ACTIONS[2]
        core.announce(
            f"GCS failsafe: no heartbeat {p.timeout_s:.0f} s, {action}", mavlink.MAV_SEVERITY_WARNING
        )

    def arming_block(self, p: GcsFailsafeParams) -> tuple[int, str] | None:
        """With an action configured, autonomy needs a ground station that can be lost: no arming
        before its first heartbeat, nor while it is lost (stricter than ArduSub, which then never
        fails safe)."""
        if p.enable < 2:
            return None
        if self.heard_s is None:
            return mavlink.MAV_RESULT_DENIED, "Arm: no ground station heartbeat yet"
        if self.lost:
            return mavlink.MAV_RESULT_DENIED, "Arm: ground station lost"
        return None
