"""The sonar-loss failsafe: the avoidance's only sensor of contacts gone silent (SAFETY-CASES D1, D2).

ArduSub has no sonar failsafe, so the names follow its ``FS_*`` style. The loss is declared when no
ping has been answered for ``FS_SONAR_TIMEOUT`` of the vehicle's time (the navigation's, as the pilot
input's timeout: lockstep runs at any speed decide the same), announced CRITICAL, repeated every 30 s,
and acted on while armed: 1 warns; 2 (the default) stops on the track, the speed setpoint to
``FS_SONAR_SPEED`` (0: the reference ramps down at the controller's acceleration limit) and back to
what it was when the sonar returns, unless the operator changed it meanwhile; 3 holds position,
with no automatic return. The contacts coast meanwhile, their covariance growing; after
``FS_SONAR_COAST`` without an echo they are dropped, said once, since a prediction that old is no
longer a contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from autopilot.vehicle import VehicleCore

ACTIONS = {0: "disabled", 1: "warning only", 2: "stopping", 3: "holding position"}
REPEAT_S = 30.0  # as the ground-station failsafe's repeat


@dataclass(frozen=True)
class SonarFailsafeParams:
    # D1's figures: a loss said 2 s after the last echo (a lost datagram is asked again after 1 s, so
    # less would trip on one), contacts dropped by 5 s, the speed setpoint to 0 at the loss.
    enable: int = 2
    timeout_s: float = 2.0
    coast_s: float = 5.0
    slow_speed_mps: float = 0.0

    def validate(self) -> None:
        if self.enable not in ACTIONS:
            raise ValueError(
                "sonar_failsafe.enable is 0 (off), 1 (warn), 2 (stop on the track) or 3 (hold position)"
            )
        if not 1.0 <= self.timeout_s <= 120.0:
            raise ValueError("sonar_failsafe.timeout_s is 1-120 s")
        if not self.timeout_s <= self.coast_s <= 600.0:
            raise ValueError("sonar_failsafe.coast_s is from timeout_s to 600 s")
        if not 0.0 <= self.slow_speed_mps <= 1.5:
            raise ValueError("sonar_failsafe.slow_speed_mps is 0-1.5 m/s")


@dataclass
class SonarFailsafe:
    """The sonar's liveness on the vehicle's clock, and what its loss does to the core."""

    since_s: float | None = None  # the sonar's last answer (its first request, before any)
    lost: bool = False
    dropped: bool = False  # this loss's contacts dropped
    _slowed: tuple[float, float] | None = None  # (the speed replaced, the speed set) by action 2
    _warned_s: float = -math.inf

    def arming_block(self, p: SonarFailsafeParams) -> tuple[int, str] | None:
        """With an action configured, no arming while the sonar is lost: the vehicle would set off
        blind, into the failsafe it is in (ArduPilot refuses to arm with a failsafe active)."""
        if p.enable >= 2 and self.lost:
            return mavlink.MAV_RESULT_DENIED, "Arm: sonar lost"
        return None

    def check(
        self, now_s: float, answered_s: float | None, core: VehicleCore, p: SonarFailsafeParams
    ) -> bool:
        """Declare the loss after ``p.timeout_s`` without an answer, act on it, say the return; True
        once per loss, when its contacts are to be dropped."""
        if answered_s is not None and (self.since_s is None or answered_s > self.since_s):
            self.since_s = answered_s
            if self.lost:
                self.lost = self.dropped = False
                core.announce(f"Sonar back{self._restore(core)}", mavlink.MAV_SEVERITY_WARNING)
        if p.enable == 0 or self.since_s is None or now_s - self.since_s <= p.timeout_s:
            return False
        if not self.lost:
            self.lost, self._warned_s = True, now_s
            core.announce(
                f"Sonar lost: no echo {p.timeout_s:.0f} s, {self._act(core, p)}",
                mavlink.MAV_SEVERITY_CRITICAL,
            )
        elif now_s - self._warned_s >= REPEAT_S:
            self._warned_s = now_s
            core.announce("Sonar failsafe: still no echo", mavlink.MAV_SEVERITY_WARNING)
        if not self.dropped and now_s - self.since_s >= p.coast_s:
            self.dropped = True
            core.announce(f"Sonar silent {p.coast_s:.0f} s: contacts dropped", mavlink.MAV_SEVERITY_CRITICAL)
            return True
        return False

    def _act(self, core: VehicleCore, p: SonarFailsafeParams) -> str:
        if not core.armed or p.enable == 1:
            return ACTIONS[1]
        if p.enable == 2 and core.mode == Mode.AUTO:
            was = core.cruise_speed_mps
            core.cruise_speed_mps = min(was, p.slow_speed_mps)
            self._slowed = (was, core.cruise_speed_mps)
            return f"{ACTIONS[2]} ({core.cruise_speed_mps:.1f} m/s)"
        if p.enable == 3 and core.mode in (Mode.AUTO, Mode.GUIDED):
            result, _ = core.set_mode(Mode.POSHOLD)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                return ACTIONS[3]
            core.arm(False)  # no position to hold: stop instead
            return "disarmed"
        return ACTIONS[1]  # not flying a track: nothing to slow or hold

    def _restore(self, core: VehicleCore) -> str:
        """Action 2's speed back, unless it was changed meanwhile (the operator's word stands)."""
        slowed, self._slowed = self._slowed, None
        if slowed is None or core.cruise_speed_mps != slowed[1]:
            return ""
        core.cruise_speed_mps = slowed[0]
        return f": speed {slowed[0]:.1f} m/s again"
