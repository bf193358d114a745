"""The autopilot process shell: buses in, one control cycle per AHRS sample, thruster commands out.

The AHRS sample is the loop's clock (as an IMU-driven flight controller's is): navigation predicts to
its timestamp, the DVL reports that arrived are fused, MAVLink input is handled, and one cycle of the
core runs and sends ``esc.RawCommand``. The same code runs against hardware, the two-process SITL over
vcan0, and the in-process demo; only the configuration differs. Nothing here blocks but the wait for
the next CAN frame, bounded by the caller's timeout.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import dronecan
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import mission as missions
from autopilot import params as parameters
from autopilot import telemetry
from autopilot.config import AutopilotConfig
from autopilot.link import DATA_STREAMS, DEFAULT_RATES_HZ, Router, StreamScheduler, message_name
from autopilot.mission import MissionServer, Origin
from autopilot.plan_worker import PlanWorker
from autopilot.vehicle import CycleOutput, VehicleCore
from drivers.ahrs import AhrsDecodeError, ahrs_from_dronecan
from drivers.canbus import PRIORITY_HIGH, DroneCANPort, data_type_id
from drivers.dvl import DvlClient, DvlVelocity
from drivers.ping360 import DetectorParams, Echo, Ping360Client, Pose, cfar, cluster
from drivers.thrusters import ESC_COUNT, EscStatusSample, esc_status_from_dronecan, raw_command
from drivers.tlog import JsonLinesWriter
from estimation.contacts import ContactEstimate, estimate
from estimation.navigation import Navigator, OwnShip
from estimation.sweep import MeasurementNoise, Sector, contacts_at, detection, end_sweep, own_motion
from estimation.tracker import Tracker

log = logging.getLogger(__name__)

AHRS_DTID = data_type_id(dronecan.uavcan.equipment.ahrs.Solution)
ESC_STATUS_DTID = data_type_id(dronecan.uavcan.equipment.esc.Status)
NODE_STATUS_DTID = data_type_id(dronecan.uavcan.protocol.NodeStatus)
LINK_COMMANDS = (
    mavlink.MAV_CMD_GET_HOME_POSITION,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_MESSAGE,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
)
ESC_STALE_S = 1.0


@dataclass
class AutopilotApp:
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
    tracker: Tracker = field(init=False)
    contacts: list[ContactEstimate] = field(default_factory=list)  # confirmed, for avoidance and telemetry
    _echoes: list[Echo] = field(default_factory=list)
    # (end time, detections, confirmed track ids) of recent sweeps, for tests and diagnostics.
    sweeps: deque[tuple[float, int, tuple[int, ...]]] = field(default_factory=lambda: deque(maxlen=1000))
    _announced: set[int] = field(default_factory=set)
    _defaults: AutopilotConfig = field(init=False)
    _last_ahrs_wall_s: float = field(default_factory=time.monotonic)
    _boot_wall_s: float = field(default_factory=time.monotonic)
    _failsafe_active: bool = False
    _fault_active: bool = False
    _reported: int = 0
    _last_zero_wall_s: float = 0.0
    _busy_s: float = 0.0
    _load_window_start_s: float = field(default_factory=time.monotonic)
    _load: float = 0.0
    longest_cycle_ms: float = 0.0  # of the control cycle's compute, since start (logged at close)
    _planner: PlanWorker | None = None

    def __post_init__(self) -> None:
        self._defaults = self.config
        if self.state_dir is not None:
            stored = parameters.load_overrides(self.state_dir / "params.toml")
            self.config = parameters.apply_overrides(self.config, stored, str(self.state_dir / "params.toml"))
        self.core = VehicleCore(self.config.core_params(), [])
        self.navigator = Navigator(self.config.navigation)
        self.tracker = Tracker(self.config.tracker)
        self._detector = DetectorParams()
        origin = Origin(self.config.origin.lat_deg, self.config.origin.lon_deg)
        self.missions = MissionServer(origin, self.config.vehicle.system_id, self.config.vehicle.component_id)
        stored_items = missions.load(self._mission_path) if self.state_dir is not None else []
        if self.config.mission.track and (self.track_forced or not stored_items):
            self.missions.items = missions.track_items(list(self.config.mission.track), origin)
            self._persist_mission()
        else:
            self.missions.items = stored_items
        self.core.set_track(self.missions.track())
        if self.config.avoidance.background_planning:
            self._planner = PlanWorker()
            self.core.avoidance.plan_in_background()
        rates = dict(DEFAULT_RATES_HZ)
        rates.update(self.config.mavlink.rates_hz)
        self.streams = StreamScheduler({k: v for k, v in rates.items() if v > 0})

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
        return int((time.monotonic() - self._boot_wall_s) * 1000) & 0xFFFFFFFF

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
                self._last_ahrs_wall_s = time.monotonic()
                self.navigator.on_ahrs(sample)
                self._fuse_dvl()
                self._handle_mavlink()
                c0 = time.perf_counter()
                ran += self._cycle()
                self.longest_cycle_ms = max(self.longest_cycle_ms, (time.perf_counter() - c0) * 1e3)
            elif r.data_type_id == ESC_STATUS_DTID:
                s = esc_status_from_dronecan(r.payload, time.monotonic())
                if 0 <= s.esc_index < ESC_COUNT:
                    self.esc_status[s.esc_index] = s
                else:
                    self._reject("esc_index")
            elif r.data_type_id == NODE_STATUS_DTID:
                self.nodes_seen[r.source_node_id] = r.stamp_s
        if not ran:
            self._fuse_dvl()
            self._handle_mavlink()
            self._watchdog()
        self._periodic()
        self._account_load(time.monotonic() - t_busy)
        return ran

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
        if self._failsafe_active:
            self._failsafe_active = False
            self.core.announce("AHRS back")
        try:
            if self.sonar is not None:
                self._sonar_step(own)
                # Between sweeps the contacts move on: predict each confirmed track to this cycle.
                self.core.contacts = contacts_at(self.tracker, own)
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
        and say so once per fault. The operator re-arms; a fault that persists disarms again.
        Holding the last command instead would drive on, blind, on whatever the bug left."""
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

    def _sonar_step(self, own: OwnShip) -> None:
        """Run the sector scan; at the end of each sweep, detections -> tracker -> contact estimates."""
        assert self.sonar is not None
        c = self.config.sonar
        pose = Pose(own.stamp_s, own.north_m, own.east_m, own.heading_rad, math.radians(c.heading_sigma_deg))
        # The centre for the next sweep (it takes effect when the sweep under way ends).
        profile = self.sonar.profile
        self.sonar.steer(
            self.core.sonar_centre_rad(own, c.steer, math.radians(profile.half_sector_deg), profile.range_m)
        )
        pings, swept = self.sonar.poll(time.monotonic(), pose)
        for p in pings:
            self._echoes += cfar(p, self._detector)
        if not swept:
            return
        centre = self.sonar.swept_centre_rad  # of the sweep just ended, for its coverage
        found = cluster(self._echoes, self.sonar.profile, self._detector)
        self._echoes = []
        noise = MeasurementNoise(
            c.range_sigma_m, math.radians(c.bearing_sigma_deg), math.radians(c.heading_sigma_deg)
        )
        dets = [
            detection(
                d.pose,
                noise,
                stamp_s=d.stamp_s,
                range_m=d.range_m,
                bearing_rad=d.bearing_rad,
                strength=d.strength,
            )
            for d in found
        ]
        sector = Sector(centre, math.radians(profile.half_sector_deg), profile.range_m)
        confirmed = end_sweep(self.tracker, own, dets, sector, self.core.params.avoidance.safe_distance_m)
        self.sweeps.append((own.stamp_s, len(dets), tuple(t.track_id for t in confirmed)))
        log.debug(
            "sweep t=%.1f dets=%s tracks=%s",
            own.stamp_s,
            [(round(d.range_m, 1), round(math.degrees(d.bearing_rad), 1), round(d.stamp_s, 1)) for d in dets],
            [(t.track_id, t.confirmed, t.misses) for t in self.tracker.tracks],
        )
        self.contacts = [estimate(t, own_motion(own)) for t in confirmed]
        if self.contact_log is not None:
            ok = self.contact_log.write(
                {
                    "t_s": own.stamp_s,
                    "own": {"north_m": own.north_m, "east_m": own.east_m, "heading_rad": own.heading_rad},
                    "sector_centre_rad": centre,
                    "detections": len(dets),
                    "contacts": [asdict(e) for e in self.contacts],
                }
            )
            if not ok:
                self._reject("contact_log_not_finite")
            self.contact_log.flush()
        for e in self.contacts:
            if e.track_id not in self._announced:
                self._announced.add(e.track_id)
                self.core.announce(
                    f"Contact {e.track_id}: {e.distance_m:.0f} m, {math.degrees(e.bearing_rad) % 360:.0f} deg"
                )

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

    # ---- MAVLink in ---------------------------------------------------------------------------
    def _handle_mavlink(self) -> None:
        now_vehicle = self.navigator.stamp_s or 0.0
        now = time.monotonic()
        for msg, channel in self.router.poll():
            kind = msg.get_type()
            try:
                if kind.startswith("MISSION_"):
                    for reply, peer in self.missions.handle(msg, channel, now):
                        self.router.send(reply, to=peer)
                        if kind == "MISSION_SET_CURRENT" and reply.get_type() == "MISSION_CURRENT":
                            # Every stored item past home is a NAV_WAYPOINT: item k is turn point k - 1.
                            self.core.set_current(int(reply.seq) - 1)
                    self._mission_changed()
                elif kind.startswith("PARAM_"):
                    self._param(msg, channel)
                elif kind in ("COMMAND_LONG", "COMMAND_INT") and int(msg.command) in LINK_COMMANDS:
                    self._link_command(msg, channel)
                elif kind == "REQUEST_DATA_STREAM":
                    self._data_stream(msg)
                else:
                    for reply in self.core.handle(msg, now_vehicle):
                        self.router.send(reply, to=channel)
            except (ValueError, TypeError, OverflowError) as err:
                # A field that decodes but cannot be used (e.g. a NaN where an index belongs).
                self._reject(f"bad_{kind.lower()}")
                log.debug("dropped %s: %s", kind, err)
        for reply, peer in self.missions.tick(now):
            self.router.send(reply, to=peer)

    def _mission_changed(self) -> None:
        if not self.missions.changed:
            return
        self.missions.changed = False
        self._persist_mission()
        self.core.set_track(self.missions.track())
        self.core.announce(f"Mission: {max(0, len(self.missions.items) - 1)} items")

    def _param(self, msg: Any, channel: Any) -> None:
        kind = msg.get_type()
        if getattr(msg, "target_system", self.config.vehicle.system_id) != self.config.vehicle.system_id:
            return
        if kind == "PARAM_REQUEST_LIST":
            for i in range(len(parameters.PARAMS)):
                self.router.send(parameters.param_value(self.config, i), to=channel)
        elif kind == "PARAM_REQUEST_READ":
            index = int(msg.param_index)
            if index < 0:
                name = _param_name(msg.param_id)
                index = next((i for i, p in enumerate(parameters.PARAMS) if p.name == name), -1)
            if 0 <= index < len(parameters.PARAMS):
                self.router.send(parameters.param_value(self.config, index), to=channel)
            else:
                self._reject("param_unknown")
        elif kind == "PARAM_SET":
            name = _param_name(msg.param_id)
            spec = parameters.BY_NAME.get(name)
            if spec is None:
                self._reject("param_unknown")
                self.core.announce(f"Param {name} unknown", mavlink.MAV_SEVERITY_WARNING)
                return
            try:
                new = parameters.with_value(self.config, spec, float(msg.param_value))
            except parameters.ParamError as err:
                self._reject("param_range")
                self.core.announce(str(err), mavlink.MAV_SEVERITY_WARNING)
                new = self.config
            else:
                self.config = new
                self.core.apply_params(new.core_params())
                self.navigator.params = new.navigation
                if self.state_dir is not None:
                    parameters.save_overrides(self.state_dir / "params.toml", new, self._defaults)
            index = parameters.PARAMS.index(spec)
            # The reply carries the value now in force: the new one, or the old one if refused.
            self.router.send(parameters.param_value(new, index))

    def _link_command(self, msg: Any, channel: Any) -> None:
        cmd = int(msg.command)
        result = mavlink.MAV_RESULT_ACCEPTED
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = message_name(int(msg.param1))
            interval_us = float(msg.param2)
            if name is None or name not in DEFAULT_RATES_HZ:
                result = mavlink.MAV_RESULT_DENIED
            elif interval_us == 0:
                self.streams.reset(name)
            elif interval_us < 0:
                self.streams.set_rate(name, 0.0)
            else:
                self.streams.set_rate(name, min(50.0, 1e6 / interval_us))
        elif cmd in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            name = (
                "AUTOPILOT_VERSION"
                if cmd != mavlink.MAV_CMD_REQUEST_MESSAGE
                else message_name(int(msg.param1))
            )
            reply = self._build(name) if name is not None else None
            if reply is None:
                result = mavlink.MAV_RESULT_DENIED
            else:
                self.router.send(
                    mavlink.MAVLink_command_ack_message(
                        cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                    ),
                    to=channel,
                )
                self.router.send(reply, to=channel)
                return
        self.router.send(
            mavlink.MAVLink_command_ack_message(
                cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
            to=channel,
        )

    def _data_stream(self, msg: Any) -> None:
        if msg.target_system != self.config.vehicle.system_id:
            return
        names = DATA_STREAMS.get(int(msg.req_stream_id), ())
        for name in names:
            self.streams.set_rate(name, float(msg.req_message_rate) if msg.start_stop else 0.0)

    # ---- MAVLink out --------------------------------------------------------------------------
    def _health(self) -> telemetry.Health:
        now = time.monotonic()
        own = self.navigator.solution()
        escs = len(self.esc_status) >= 4 and all(
            now - s.stamp_s < ESC_STALE_S for s in self.esc_status.values()
        )
        return telemetry.Health(
            ahrs=not self._failsafe_active and own is not None,
            dvl=own is not None and own.healthy,
            escs=escs,
            armed=self.core.armed,
            control=not self._fault_active,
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
        )
        return telemetry.build(name, snapshot)

    def _periodic(self) -> None:
        for severity, text in self.core.take_events():
            self.router.send(telemetry.statustext(severity, text))
        for name in self.streams.due(time.monotonic()):
            msg = self._build(name)
            for m in msg if isinstance(msg, list) else [msg] if msg is not None else []:
                self.router.send(m)

    def run(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        while not should_stop():
            self.spin_once(timeout_s=0.02)

    def close(self) -> None:
        self.dvl.close()
        self.can_port.close()
        if self.sonar is not None:
            self.sonar.close()
        if self.contact_log is not None:
            self.contact_log.close()
        if self._planner is not None:
            self._planner.close()
        self.router.close()


def _param_name(raw: Any) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00")[0].strip()
