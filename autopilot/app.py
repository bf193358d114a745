"""The autopilot process shell: buses in, one control cycle per AHRS sample, thruster commands out.

The AHRS sample is the loop's clock (as an IMU-driven flight controller's is): navigation predicts to
its timestamp, the DVL reports that arrived are fused, MAVLink input is handled, and one cycle of the
core runs and sends ``esc.RawCommand``. Hardware, the SITL over vcan0 and the in-process demo run
this same code. Nothing blocks but the wait for the next CAN frame, bounded by the caller's timeout.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import dronecan
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import mission as missions
from autopilot import state_files, telemetry
from autopilot.battery_failsafe import BatteryMonitor
from autopilot.bus_node import BusNode
from autopilot.config import AutopilotConfig
from autopilot.cycle_budget import CycleBudget
from autopilot.gcs_failsafe import GcsFailsafe
from autopilot.link import DEFAULT_RATES_HZ, Router, StreamScheduler
from autopilot.mavlink_in import MavlinkIn
from autopilot.mission import MissionServer, Origin
from autopilot.pilot_failsafe import PilotFailsafe
from autopilot.plan_worker import PlanWorker
from autopilot.sonar_failsafe import SonarFailsafe
from autopilot.sonar_front import SonarFront
from autopilot.vehicle import CycleOutput, VehicleCore
from drivers.ahrs import AhrsDecodeError, ahrs_from_dronecan
from drivers.canbus import PRIORITY_HIGH, DroneCANPort, data_type_id
from drivers.dvl import DvlClient, DvlVelocity
from drivers.ping360 import Ping360Client
from drivers.sd_notify import ServiceNotifier
from drivers.thrusters import ESC_COUNT, EscStatusSample, raw_command
from drivers.tlog import JsonLinesWriter
from estimation.contacts import ContactEstimate
from estimation.navigation import Navigator
from estimation.sweep import TrackerView
from estimation.tracker import Tracker

log = logging.getLogger(__name__)
# What the ground station is told as the CAN controller's error frames change its state.
CAN_STATE_TEXT = {
    "bus_off": ("CAN bus off: thrusters unreachable", mavlink.MAV_SEVERITY_CRITICAL),
    "down": ("CAN bus down: thrusters unreachable", mavlink.MAV_SEVERITY_CRITICAL),
    "passive": ("CAN error passive: bus in trouble", mavlink.MAV_SEVERITY_WARNING),
    "warning": ("CAN error warning", mavlink.MAV_SEVERITY_NOTICE),
    "active": ("CAN bus back to error active", mavlink.MAV_SEVERITY_INFO),
}

AHRS_DTID = data_type_id(dronecan.uavcan.equipment.ahrs.Solution)
ESC_STATUS_DTID = data_type_id(dronecan.uavcan.equipment.esc.Status)
NODE_STATUS_DTID = data_type_id(dronecan.uavcan.protocol.NodeStatus)
BATTERY_INFO_DTID = data_type_id(dronecan.uavcan.equipment.power.BatteryInfo)
ESC_STALE_S = 1.0


@dataclass
class AutopilotApp(MavlinkIn):
    config: AutopilotConfig
    can_port: DroneCANPort
    dvl: DvlClient
    router: Router
    state_dir: Path | None = None
    sonar: Ping360Client | None = None
    # A track given on the command line (--track-from) replaces a stored mission; one in the config
    # file is only the default for a vehicle with no mission yet.
    track_forced: bool = False
    contact_log: JsonLinesWriter | None = None
    core: VehicleCore = field(init=False)
    navigator: Navigator = field(init=False)
    missions: MissionServer = field(init=False)
    streams: StreamScheduler = field(init=False)
    esc_status: dict[int, EscStatusSample] = field(default_factory=dict)
    nodes_seen: dict[int, float] = field(default_factory=dict)
    cycles: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    faults: dict[str, int] = field(default_factory=dict)  # control cycles that raised, by exception type
    on_cycle: Callable[[CycleOutput], None] | None = None
    last_cycle: CycleOutput | None = None
    sonar_front: SonarFront = field(init=False)
    _defaults: AutopilotConfig = field(init=False)
    _last_ahrs_wall_s: float = field(default_factory=time.monotonic)
    _failsafe_active: bool = False
    _ahrs_resyncs: int = 0
    _can_state: str = "active"
    _bus_returns: int = 0  # the CAN bus's returns from bus-off or down already resumed from
    _fault_active: bool = False
    _reported: int = 0
    _last_zero_wall_s: float = 0.0
    _busy_s: float = 0.0
    _load_window_start_s: float = field(default_factory=time.monotonic)
    _load: float = 0.0
    budget: CycleBudget = field(default_factory=CycleBudget)  # the control cycle's compute, counted
    _planner: PlanWorker | None = None
    bus: BusNode = field(init=False)
    gcs: GcsFailsafe = field(default_factory=GcsFailsafe)
    pilot_fs: PilotFailsafe = field(default_factory=PilotFailsafe)
    sonar_fs: SonarFailsafe = field(default_factory=SonarFailsafe)
    battery: BatteryMonitor = field(default_factory=BatteryMonitor)
    # The telemetry streams' clock: the wall's, or the simulation's when a lockstep loop runs faster.
    stream_clock: Callable[[], float] = time.monotonic

    def __post_init__(self) -> None:
        self._defaults = self.config
        self.config, damaged = state_files.stored_params(self.config, self.state_dir)
        self.core = VehicleCore(self.config.core_params(), [])
        self.bus = BusNode(self.can_port, self.config.can, self.state_dir)
        self.bus.serve_restart(lambda: self.core.armed)
        self.core.arming_check = lambda: (
            self.bus.arming_block()
            or self.gcs.arming_block(self.config.gcs_failsafe)
            or self.sonar_fs.arming_block(self.config.sonar_failsafe)
            or self.battery.arming_block(self.config.battery_failsafe)
        )
        self.navigator = Navigator(self.config.navigation)
        self.sonar_front = SonarFront.build(self.config, self.sonar, self.contact_log)
        origin = Origin(self.config.origin.lat_deg, self.config.origin.lon_deg)
        ids = self.config.vehicle
        self.missions = MissionServer(
            origin, ids.system_id, ids.component_id, self.config.mission.max_distance_m
        )
        stored_items, bad_mission = state_files.stored_mission(self._mission_path if self.state_dir else None)
        self.gcs.greeting = damaged + bad_mission  # said now, and again to the first ground station
        for text in self.gcs.greeting:
            self.core.announce(text, mavlink.MAV_SEVERITY_CRITICAL)
        if self.config.mission.track and (self.track_forced or not stored_items):
            self.missions.items = missions.track_items(list(self.config.mission.track), origin)
            self._persist_mission()
        else:
            self.missions.items = stored_items
        self.core.set_track(self.missions.track())
        if self.config.avoidance.background_planning:
            self._planner = PlanWorker(self.config.avoidance.plan_in_process)
            self.core.avoidance.plan_in_background()
        rates = dict(DEFAULT_RATES_HZ)
        rates.update(self.config.mavlink.rates_hz)
        self.streams = StreamScheduler({k: v for k, v in rates.items() if v > 0})

    @property
    def tracker(self) -> Tracker | TrackerView:  # a view of the worker's, with [sonar] sweep_worker
        return self.sonar_front.tracker

    @property
    def contacts(self) -> list[ContactEstimate]:
        """Confirmed at the last sweep's end, as telemetry reports them."""
        return self.sonar_front.contacts

    @property
    def sweeps(self) -> deque[tuple[float, int, tuple[int, ...]]]:
        return self.sonar_front.sweeps

    @property
    def _mission_path(self) -> Path:
        assert self.state_dir is not None
        return self.state_dir / "mission.waypoints"

    def _persist_mission(self) -> None:
        if self.state_dir is not None:
            missions.save(self._mission_path, self.missions.items)

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def _time_boot_ms(self) -> int:
        # The vehicle's (AHRS) clock, as ArduPilot's SITL reports simulated time: a companion steps on it.
        stamp = self.navigator.stamp_s
        return int(stamp * 1000) & 0xFFFFFFFF if stamp is not None else 0

    # ---- the loop -----------------------------------------------------------------------------
    def spin_once(self, timeout_s: float = 0.05) -> int:
        """Wait up to ``timeout_s`` for bus traffic, then process everything pending. Returns cycles run."""
        received = self.can_port.poll(timeout_s=timeout_s)
        t_busy = time.monotonic()
        ran = 0
        for r in received:
            if r.data_type_id == AHRS_DTID and r.source_node_id == self.config.can.ahrs_node_id:
                try:
                    sample = ahrs_from_dronecan(r.payload)
                except AhrsDecodeError as err:
                    self._reject("ahrs_invalid")
                    log.debug("AHRS rejected: %s", err)
                    continue
                if not self.navigator.on_ahrs(sample):
                    continue  # its clock went back or jumped: no control on it; the AHRS timeout runs
                self._last_ahrs_wall_s = time.monotonic()
                if self.navigator.ahrs_clock.resyncs != self._ahrs_resyncs:
                    self._ahrs_resyncs = self.navigator.ahrs_clock.resyncs
                    self.core.announce("AHRS clock reset: navigation re-synced", mavlink.MAV_SEVERITY_WARNING)
                self._fuse_dvl()
                self._handle_mavlink()
                c0 = time.perf_counter()
                ran += self._cycle()
                if (late := self.budget.record(time.perf_counter() - c0)) is not None:
                    self.core.announce(late, mavlink.MAV_SEVERITY_WARNING)
            elif r.data_type_id == ESC_STATUS_DTID:
                if (refused := self.bus.esc_status(r, self.esc_status)) is not None:
                    self._reject(refused)
            elif r.data_type_id == NODE_STATUS_DTID:
                self.nodes_seen[r.source_node_id] = r.stamp_s
            elif r.data_type_id == BATTERY_INFO_DTID:
                self.battery.on_info(r.payload, self.core.last_stamp_s)
        if not ran:
            self._fuse_dvl()
            self._handle_mavlink()
            self._watchdog()
        self._check_bus()
        self.gcs.check(time.monotonic(), self.core, self.config.gcs_failsafe)
        self._check_failsafes()
        self._periodic()
        self._account_load(time.monotonic() - t_busy)
        return ran

    def _check_failsafes(self) -> None:
        """The failsafes timed on the vehicle's clock (none before its first cycle)."""
        now_s, core, c = self.core.last_stamp_s, self.core, self.config
        if now_s is None:
            return
        self.pilot_fs.check(now_s, core, c.pilot_failsafe)
        self.battery.check(now_s, core, c.battery_failsafe)
        sonar = self.sonar
        if sonar is not None and self.sonar_fs.check(now_s, sonar.answered_s, core, c.sonar_failsafe):
            self.sonar_front.drop_contacts(core)

    def _check_bus(self) -> None:
        """NodeStatus says how we are; a lost ESC, and each change of the CAN controller's state that
        its error frames report, is announced."""
        ahrs_ok = not self._failsafe_active and self.navigator.solution() is not None
        for problem in self.bus.update(
            ahrs_ok=ahrs_ok, control_ok=not self._fault_active, armed=self.core.armed
        ):
            self.core.announce(problem, mavlink.MAV_SEVERITY_WARNING)
        state = self.can_port.controller.state
        if state != self._can_state:
            self._can_state = state
            self.core.announce(*CAN_STATE_TEXT[state])

    def _account_load(self, busy_s: float) -> None:
        self._busy_s += busy_s
        now = time.monotonic()
        if now - self._load_window_start_s >= 1.0:
            self._load = self._busy_s / (now - self._load_window_start_s)
            self._busy_s, self._load_window_start_s = 0.0, now

    def _fuse_dvl(self) -> None:
        for report in self.dvl.poll(time.monotonic()):
            if isinstance(report, DvlVelocity):
                self.navigator.on_dvl(report)

    def _cycle(self) -> int:
        own = self.navigator.solution()
        if own is None:
            return 0
        resume = self._failsafe_active or self.can_port.controller.returns != self._bus_returns
        if self._failsafe_active:
            self._failsafe_active = False
            self.core.announce("AHRS back")
        if resume:
            # From the motion the vehicle has now, not from references and wind-up of before the gap.
            self._bus_returns = self.can_port.controller.returns
            self.core.controller.reset(own.u_mps, own.v_mps, own.yaw_rate_radps)
        try:
            self.sonar_front.step(own, self.core, self.config.sonar, self._reject)
            if self._planner is not None:
                self._planner.pump(self.core.avoidance)
            out = self.core.step(own, own.stamp_s)
            if self._planner is not None:
                self._planner.pump(self.core.avoidance)
        except Exception as err:  # a bug in the cycle: the process (and its MAVLink link) lives on
            self._control_fault(err)
            return 0
        if self._fault_active:
            self._fault_active = False
            self.core.announce("Control cycle running again", mavlink.MAV_SEVERITY_WARNING)
        self.can_port.broadcast(raw_command(out.esc_commands), PRIORITY_HIGH)
        self.cycles += 1
        self.last_cycle = out
        if len(self.core.reached) < self._reported:
            self._reported = 0  # a new track started
        for i in self.core.reached[self._reported :]:
            # Turn point i of the track is mission item i + 1 (item 0 is home).
            self.router.send(mavlink.MAVLink_mission_item_reached_message(i + 1))
            self.missions.current_seq = min(i + 2, max(1, len(self.missions.items) - 1))
            self.router.send(self.missions.current_message())
        self._reported = len(self.core.reached)
        if self.on_cycle is not None:
            self.on_cycle(out)
        return 1

    def _control_fault(self, err: Exception) -> None:
        """No trustworthy output this cycle: stop the thrusters and disarm, as when the AHRS is lost,
        and say so once per fault (the operator re-arms). Holding the last command would drive blind."""
        name = type(err).__name__
        self.faults[name] = self.faults.get(name, 0) + 1
        self.can_port.broadcast(raw_command([0] * ESC_COUNT), PRIORITY_HIGH)
        if self.core.armed:
            self.core.arm(False)
        if not self._fault_active:
            self._fault_active = True
            log.error("control cycle failed: thrusters stopped, disarmed", exc_info=err)
            self.core.announce(f"Control fault ({name}): disarmed", mavlink.MAV_SEVERITY_CRITICAL)
        else:
            log.debug("control cycle failed again: %s", err)

    def _watchdog(self) -> None:
        """No AHRS: no control. Send neutral commands at 20 Hz so the ESCs stop at once, and say so."""
        now = time.monotonic()
        if now - self._last_ahrs_wall_s <= self.config.can.ahrs_timeout_s:
            return
        if not self._failsafe_active:
            self._failsafe_active = True
            self.core.announce("AHRS lost: thrusters stopped", mavlink.MAV_SEVERITY_CRITICAL)
        if now - self._last_zero_wall_s >= 0.05:
            self._last_zero_wall_s = now
            self.can_port.broadcast(raw_command([0] * ESC_COUNT), PRIORITY_HIGH)

    # ---- MAVLink out --------------------------------------------------------------------------
    def _health(self) -> telemetry.Health:
        now = time.monotonic()
        own = self.navigator.solution()
        escs = (
            len(self.esc_status) >= 4
            and all(now - s.stamp_s < ESC_STALE_S for s in self.esc_status.values())
            and not self.bus.problems
            and self._can_state not in ("bus_off", "down")
        )
        return telemetry.Health(
            ahrs=not self._failsafe_active and own is not None,
            dvl=own is not None and own.healthy,
            escs=escs,
            armed=self.core.armed,
            control=not self._fault_active,
            sonar=None if self.sonar is None else not self.sonar_fs.lost,
            battery=self.battery.fresh(self.core.last_stamp_s),
        )

    def _build(self, name: str) -> Any:
        snapshot = telemetry.Snapshot(
            own=self.navigator.solution(),
            time_boot_ms=self._time_boot_ms(),
            origin=self.missions.origin,
            cycle=self.last_cycle,
            core=self.core,
            system_id=self.config.vehicle.system_id,
            max_thrust_n=self.config.core_params().layout.max_forward_n,
            alert_distance_m=self.config.sonar.alert_distance_m,
            esc_status=self.esc_status,
            contacts=self.contacts,
            mission_current=self.missions.current_message,
            health=self._health,
            load_fraction=self._load,
            signing=self.router.signing,
            drop_rate_comm=self.router.quality.drop_rate_comm(),
            errors_comm=self.router.corrupted(),
        )
        return telemetry.build(name, snapshot)

    def _periodic(self) -> None:
        for severity, text in self.core.take_events():
            self.router.send(telemetry.statustext(severity, text))
        for name in self.streams.due(self.stream_clock()):
            msg = self._build(name)
            for m in msg if isinstance(msg, list) else [msg] if msg is not None else []:
                self.router.send(m)

    def run(
        self, should_stop: Callable[[], bool] = lambda: False, service: ServiceNotifier | None = None
    ) -> None:
        """The loop; ``service`` hears READY=1 as it starts and WATCHDOG=1 from every pass, faulted
        ones too: a fault is the control-fault path's to handle, a loop that stops passing systemd's."""
        service = service if service is not None else ServiceNotifier(None, None)
        service.ready()
        try:
            while not should_stop():
                try:
                    self.spin_once(timeout_s=0.02)
                except Exception as err:  # outside the control cycle (telemetry, DVL, bus): as in it
                    self._control_fault(err)
                    time.sleep(0.02)  # a fault that repeats every spin must not spin the CPU
                service.kick()
        finally:
            service.stopping()
            service.close()

    def close(self) -> None:
        self.dvl.close()
        self.bus.close()
        self.can_port.close()
        self.sonar_front.close()
        if self._planner is not None:
            self._planner.close()
        self.router.close()
