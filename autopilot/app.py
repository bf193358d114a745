"""The autopilot process shell: buses in, one control cycle per AHRS sample, thruster commands out.

The AHRS sample is the loop's clock (as an IMU-driven flight controller's is): navigation predicts to
its timestamp, the DVL reports that arrived are fused, MAVLink input is handled, and one cycle of the
core runs and sends ``esc.RawCommand``. The same code runs against hardware, the two-process SITL over
vcan0, and the in-process demo; only the configuration differs.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import dronecan
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import telemetry
from autopilot.config import AutopilotConfig
from autopilot.vehicle import CycleOutput, VehicleCore
from drivers.ahrs import AhrsDecodeError, ahrs_from_dronecan
from drivers.canbus import PRIORITY_HIGH, DroneCANPort, data_type_id
from drivers.dvl import DvlClient, DvlVelocity
from drivers.mavlink_port import MavlinkPort
from drivers.thrusters import ESC_COUNT, EscStatusSample, esc_status_from_dronecan, raw_command
from estimation.navigation import Navigator

log = logging.getLogger(__name__)

AHRS_DTID = data_type_id(dronecan.uavcan.equipment.ahrs.Solution)
ESC_STATUS_DTID = data_type_id(dronecan.uavcan.equipment.esc.Status)
NODE_STATUS_DTID = data_type_id(dronecan.uavcan.protocol.NodeStatus)


@dataclass
class AutopilotApp:
    config: AutopilotConfig
    can_port: DroneCANPort
    dvl: DvlClient
    mavlink_ports: list[MavlinkPort]
    core: VehicleCore = field(init=False)
    navigator: Navigator = field(init=False)
    esc_status: dict[int, EscStatusSample] = field(default_factory=dict)
    nodes_seen: dict[int, float] = field(default_factory=dict)
    cycles: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    on_cycle: Callable[[CycleOutput], None] | None = None
    _last_ahrs_wall_s: float = field(default_factory=time.monotonic)
    _boot_wall_s: float = field(default_factory=time.monotonic)
    _next_heartbeat_s: float = 0.0
    _next_telemetry_s: float = 0.0
    _failsafe_active: bool = False
    _last_zero_wall_s: float = 0.0

    def __post_init__(self) -> None:
        self.core = VehicleCore(self.config.core_params(), self.config.mission.track)
        self.navigator = Navigator(self.config.navigation)

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def _time_boot_ms(self) -> int:
        return int((time.monotonic() - self._boot_wall_s) * 1000) & 0xFFFFFFFF

    def send_mavlink(self, msg: mavlink.MAVLink_message) -> None:
        for port in self.mavlink_ports:
            port.send(msg)

    def spin_once(self, timeout_s: float = 0.05) -> int:
        """Wait up to ``timeout_s`` for bus traffic, then process everything pending. Returns cycles run."""
        received = self.can_port.poll(timeout_s=timeout_s)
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
                ran += self._cycle()
            elif r.data_type_id == ESC_STATUS_DTID:
                s = esc_status_from_dronecan(r.payload, r.stamp_s)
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
        return ran

    def _fuse_dvl(self) -> None:
        for report in self.dvl.poll(time.monotonic()):
            if isinstance(report, DvlVelocity):
                self.navigator.on_dvl(report)

    def _handle_mavlink(self) -> None:
        now = self.navigator.stamp_s or 0.0
        for port in self.mavlink_ports:
            for msg in port.poll():
                for reply in self.core.handle(msg, now):
                    port.send(reply)

    def _cycle(self) -> int:
        own = self.navigator.solution()
        if own is None:
            return 0
        if self._failsafe_active:
            self._failsafe_active = False
            self.core._event("AHRS back")
        out = self.core.step(own, own.stamp_s)
        self.can_port.broadcast(raw_command(out.esc_commands), PRIORITY_HIGH)
        self.cycles += 1
        if self.on_cycle is not None:
            self.on_cycle(out)
        return 1

    def _watchdog(self) -> None:
        """No AHRS: no control. Send neutral commands at 20 Hz so the ESCs stop at once, and say so."""
        now = time.monotonic()
        if now - self._last_ahrs_wall_s <= self.config.can.ahrs_timeout_s:
            return
        if not self._failsafe_active:
            self._failsafe_active = True
            self.core._event("AHRS lost: thrusters stopped", mavlink.MAV_SEVERITY_CRITICAL)
        if now - self._last_zero_wall_s >= 0.05:
            self._last_zero_wall_s = now
            self.can_port.broadcast(raw_command([0] * ESC_COUNT), PRIORITY_HIGH)

    def _periodic(self) -> None:
        now = time.monotonic()
        for severity, text in self.core.take_events():
            self.send_mavlink(telemetry.statustext(severity, text))
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + 1.0
            self.send_mavlink(telemetry.heartbeat(self.core.mode, self.core.armed))
        if now >= self._next_telemetry_s:
            self._next_telemetry_s = now + 1.0 / self.config.mavlink.telemetry_rate_hz
            own = self.navigator.solution()
            if own is not None:
                ms = self._time_boot_ms()
                self.send_mavlink(telemetry.attitude(own, ms))
                self.send_mavlink(telemetry.local_position(own, ms))

    def run(self, should_stop: Callable[[], bool] = lambda: False) -> None:
        while not should_stop():
            self.spin_once(timeout_s=0.02)

    def close(self) -> None:
        self.dvl.close()
        self.can_port.close()
        for p in self.mavlink_ports:
            p.close()
