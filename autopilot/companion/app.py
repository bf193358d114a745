"""The companion process shell: MAVLink from the FC in, the sonar's sweeps tracked, the shadow avoidance
(:class:`autopilot.companion.core.CompanionCore`) run on the FC's mission, and the takeover's messages
out; no CAN and no thrusters.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import telemetry
from autopilot.avoidance.types import Command
from autopilot.companion.core import SHADOW_PERIOD_S, STREAMS_HZ, CompanionCore
from autopilot.companion.fc_view import FcView
from autopilot.companion.mission_download import MissionDownload
from autopilot.companion.sonar_failsafe import CompanionSonarFailsafe
from autopilot.companion.takeover import FLYING, Stage, Takeover
from autopilot.config import AutopilotConfig
from autopilot.link import Router, message_id
from autopilot.mission import track_of
from autopilot.param_protocol import handle_param
from autopilot.plan_worker import PlanWorker
from autopilot.sonar_front import SonarFront
from autopilot.vehicle import CycleOutput, VehicleCore
from drivers.ping360 import Ping360Client
from drivers.sd_notify import ServiceNotifier
from drivers.tlog import JsonLinesWriter
from estimation.navigation import OwnShip

log = logging.getLogger(__name__)

SETPOINT = "SET_POSITION_TARGET_LOCAL_NED"
# The shadow's own mode changes and turn points are the FC's to announce, not ours.
SHADOW_QUIET = ("Mode ", "Armed", "Disarmed", "Reached turn point", "Track complete", "Navigation lost")


@dataclass
class CompanionApp:
    config: AutopilotConfig
    router: Router
    sonar: Ping360Client | None = None
    contact_log: JsonLinesWriter | None = None
    clock: Callable[[], float] = time.monotonic
    core: CompanionCore = field(init=False)
    download: MissionDownload = field(init=False)
    sonar_front: SonarFront = field(init=False)
    sonar_fs: CompanionSonarFailsafe = field(init=False)
    rejected: Counter[str] = field(default_factory=Counter)
    faults: int = 0  # passes of the loop that raised
    _planner: PlanWorker | None = None
    _next_cycle_s: float = 0.0
    _next_heartbeat_s: float = 0.0
    _next_report_s: float = 0.0
    _next_request_s: float = 0.0
    _heard: dict[str, float] = field(default_factory=dict)  # message name -> companion clock
    # From a sweep's end to the next setpoint sent while the takeover flies the FC (companion clock).
    sweep_to_setpoint_s: list[float] = field(default_factory=list)
    _sweep_end_s: float | None = None
    _total: int | None = None

    def __post_init__(self) -> None:
        c = self.config.companion
        # Our parameters (AVD_ENABLE and the rest) answer as component 196 of the FC's system.
        ids = dataclasses.replace(self.config.vehicle, system_id=c.fc_system_id, component_id=c.component_id)
        self.config = dataclasses.replace(self.config, vehicle=ids)
        view = FcView(c.fc_system_id, c.fc_component_id)
        takeover = Takeover(setpoint_period_s=1.0 / c.setpoint_rate_hz)
        self.core = CompanionCore(self.config.core_params(), view, takeover, c.component_id)
        self.download = MissionDownload(c.fc_system_id, c.fc_component_id)
        self.sonar_front = SonarFront.build(self.config, self.sonar, self.contact_log)
        self.sonar_fs = CompanionSonarFailsafe(view=view, takeover=takeover)
        if self.config.avoidance.background_planning:
            self._planner = PlanWorker(self.config.avoidance.plan_in_process)
            self.shadow.avoidance.plan_in_background()

    @property
    def contacts(self) -> list[Any]:
        return self.sonar_front.contacts

    @property
    def shadow(self) -> VehicleCore:
        return self.core.shadow

    @property
    def view(self) -> FcView:
        return self.core.view

    @property
    def takeover(self) -> Takeover:
        return self.core.takeover

    @property
    def last_cycle(self) -> CycleOutput | None:
        return self.core.last_cycle

    @property
    def waypoint_seqs(self) -> list[int]:
        return self.core.waypoint_seqs

    def _to_fc(self, msgs: list[Any]) -> None:
        for m in msgs:
            self.router.send(m)

    # ---- the loop -----------------------------------------------------------------------------
    def spin_once(self, idle_s: float = 0.01) -> None:
        """Everything pending, then a pause of ``idle_s``."""
        now = self.clock()
        got = self.router.poll()
        for msg, _ in got:
            self._handle(msg, now)
        own = self.view.own_ship(now, self.config.companion.position_timeout_s)
        if own is not None:
            swept = self.sonar_front.swept
            self.sonar_front.step(own, self.shadow, self.config.sonar, self._reject)
            if self.sonar_front.swept != swept:
                self._sweep_end_s = now
            self._check_sonar(own)
            if now >= self._next_cycle_s:
                self._next_cycle_s = now + SHADOW_PERIOD_S
                self._cycle(own, now)
        self._periodic(now, own)
        if idle_s > 0:
            time.sleep(idle_s)  # never a busy loop: on a vehicle, and in one-CPU SITL, it starves the rest

    def run(
        self, should_stop: Callable[[], bool] = lambda: False, service: ServiceNotifier | None = None
    ) -> None:
        """The loop, as the autopilot's: READY=1, WATCHDOG=1 from every pass, STOPPING=1. A pass that
        raises is logged and counted (``faults``): the FC holds on its own when setpoints stop."""
        service = service if service is not None else ServiceNotifier(None, None)
        service.ready()
        try:
            while not should_stop():
                try:
                    self.spin_once()
                except Exception:
                    self.faults += 1
                    log.exception("companion pass failed (%d so far)", self.faults)
                    time.sleep(0.02)  # a fault that repeats every pass must not spin the CPU
                service.kick()
        finally:
            service.stopping()
            service.close()

    def _check_sonar(self, own: OwnShip) -> None:
        """The sonar-loss failsafe, on the FC's clock as the sonar's answers are stamped."""
        if self.sonar is None:
            return
        fs, p = self.sonar_fs, self.config.sonar_failsafe
        if fs.check(own.stamp_s, self.sonar.answered_s, self.shadow, p):
            self.sonar_front.drop_contacts(self.shadow)
        self._to_fc(fs.take_outbox())

    def _reject(self, reason: str) -> None:
        self.rejected[reason] += 1

    def _cycle(self, own: OwnShip, now: float) -> None:
        planner = self._planner
        pump = (lambda: planner.pump(self.shadow.avoidance)) if planner is not None else (lambda: None)
        msgs = self.core.cycle(own, now, pump)
        self._to_fc(msgs)
        if self._sweep_end_s is not None and any(m.get_type() == SETPOINT for m in msgs):
            self.sweep_to_setpoint_s.append(self.clock() - self._sweep_end_s)
            self._sweep_end_s = None

    # ---- MAVLink in ---------------------------------------------------------------------------
    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        c = self.config.companion
        if self.core.take(msg, now):
            self._heard[kind] = now
            if kind == "MISSION_CURRENT" and self.view.mission_total != self._total:
                self._total = self.view.mission_total
                self._to_fc(self.download.start(now))
            elif kind == "HEARTBEAT" and not self.download.active and self.download.items is None:
                self._to_fc(self.download.start(now))
            self._apply_mission()
            return
        ours = getattr(msg, "target_component", None) == c.component_id
        if self.view.is_fc(msg):
            if kind.startswith("MISSION_"):
                self._to_fc(self.download.handle(msg, now))
                self._apply_mission()
            return
        if kind == "MANUAL_CONTROL" and getattr(msg, "target", 0) == c.fc_system_id:
            self.takeover.operator_override("pilot input")
        elif kind.startswith("PARAM_") and (ours or getattr(msg, "target_component", None) == 0):
            self._param(msg)

    def _apply_mission(self) -> None:
        items, origin = self.download.items, self.view.origin
        if items is None or origin is None:
            return
        seqs = [i.seq for i in items[1:] if i.command == mavlink.MAV_CMD_NAV_WAYPOINT]
        track = track_of(items, origin)
        if self.core.set_mission(track, seqs):
            log.info("mission from the FC: %d turn points", len(track))

    def _param(self, msg: Any) -> None:
        out = handle_param(msg, self.config)
        if out.rejected is not None:
            self._reject(out.rejected)
        if out.warning is not None:
            self.router.send(telemetry.statustext(mavlink.MAV_SEVERITY_WARNING, out.warning))
        for reply in out.to_sender + out.to_all:
            self.router.send(reply)
        if out.config is not self.config:
            was = self.config.avoidance.enabled
            self._apply(out.config)
            if out.config.avoidance.enabled and not was:
                self.takeover.re_enable()

    def _apply(self, config: AutopilotConfig) -> None:
        self.config = config
        self.shadow.apply_params(config.core_params())

    def _set_enabled(self, enabled: bool) -> None:
        avoidance = dataclasses.replace(self.config.avoidance, enabled=enabled)
        self._apply(dataclasses.replace(self.config, avoidance=avoidance))

    # ---- MAVLink out --------------------------------------------------------------------------
    def _periodic(self, now: float, own: OwnShip | None) -> None:
        if self.takeover.stand_down and self.config.avoidance.enabled:
            self._set_enabled(False)  # AVD_ENABLE off until the operator sets it again
        self._to_fc(self.download.tick(now))
        for severity, text in self.shadow.take_events():
            if not text.startswith(SHADOW_QUIET):
                self.router.send(telemetry.statustext(severity, text))
        for severity, text in self.takeover.events:
            log.info("%s", text)
            self.router.send(telemetry.statustext(severity, text))
        self.takeover.events.clear()
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + 1.0
            self.router.send(heartbeat(self.takeover.stage))
        if now >= self._next_request_s and self.view.heartbeat_s is not None:
            self._next_request_s = now + 5.0
            self._to_fc(self._stream_requests(now))
        if now >= self._next_report_s and own is not None:
            self._next_report_s = now + 1.0
            cmd: Command | None = self.last_cycle.avoidance if self.last_cycle is not None else None
            p = self.shadow.params.avoidance
            for m in telemetry.collisions(self.contacts, cmd, p, self.config.sonar.alert_distance_m):
                self.router.send(m)
            if self.view.origin is not None:
                for e in self.contacts:
                    self.router.send(telemetry.ais_vessel(e, own, self.view.origin))

    def _stream_requests(self, now: float) -> list[Any]:
        """MAV_CMD_SET_MESSAGE_INTERVAL for each stream not heard lately."""
        out = []
        for name, hz in STREAMS_HZ.items():
            if now - self._heard.get(name, -1e9) > max(2.0, 3.0 / hz):
                out.append(
                    mavlink.MAVLink_command_long_message(
                        self.view.system_id,
                        self.view.component_id,
                        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                        0,
                        message_id(name),
                        1e6 / hz,
                        0,
                        0,
                        0,
                        0,
                        0,
                    )
                )
        return out

    def close(self) -> None:
        self.sonar_front.close()
        if self._planner is not None:
            self._planner.close()
        self.router.close()


def heartbeat(stage: Stage) -> mavlink.MAVLink_heartbeat_message:
    """An onboard controller's heartbeat: ACTIVE while it flies the FC, STANDBY otherwise."""
    status = mavlink.MAV_STATE_ACTIVE if stage in FLYING else mavlink.MAV_STATE_STANDBY
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, status, 3
    )
