"""Emulated devices, each speaking its real protocol: DroneCAN ESC nodes and AHRS, the DVL-A50 TCP server.

Cores (ESC behaviour, sensor noise) are plain functions of the simulator's state; the DVL server is
the only socket here, non-blocking like the rest.
"""

from __future__ import annotations

import logging
import math
import socket
from dataclasses import dataclass, field

import dronecan
import numpy as np

from drivers.thrusters import RAW_COMMAND_MAX, ThrusterLayout, command_to_thrust
from sitl.model import ThrusterDynamicsParams

log = logging.getLogger(__name__)

ESC_NODE_ID_BASE = 20  # ESC index i is DroneCAN node 20 + i


@dataclass
class EscNode:
    """One ESC on thruster slot ``esc_index``: follows RawCommand[command_index] (its ``esc_index``
    parameter, normally its slot), spins the other way when ``reversed`` (``ctl_dir``), and zeroes its
    output when commands stop (as real ESCs do). A ``stopped`` ESC is dead: no thrust, no frames."""

    esc_index: int
    command_index: int = -1  # -1: the slot
    reversed: bool = False
    stopped: bool = False
    command: int = 0
    last_command_s: float = -math.inf
    timed_out: bool = True
    error_count: int = 0
    temperature_k: float = 293.15

    def __post_init__(self) -> None:
        if self.command_index < 0:
            self.command_index = self.esc_index

    @property
    def node_id(self) -> int:
        """The static node id of this slot (a dynamically allocated ESC gets its own)."""
        return ESC_NODE_ID_BASE + self.esc_index

    def accept_raw(self, commands: list[int], now_s: float) -> None:
        """One RawCommand: the value at this ESC's index, if the message has one."""
        if not self.stopped and 0 <= self.command_index < len(commands):
            self.accept(commands[self.command_index], now_s)

    def accept(self, command: int, now_s: float) -> None:
        self.command = max(-RAW_COMMAND_MAX, min(RAW_COMMAND_MAX, int(command)))
        self.last_command_s = now_s
        self.timed_out = False

    @property
    def health(self) -> int:
        """NodeStatus health: WARNING while its commands have stopped after it had them."""
        return 1 if self.timed_out and self.error_count > 0 else 0

    def thrust_demand_n(self, now_s: float, timeout_s: float, layout: ThrusterLayout) -> float:
        if now_s - self.last_command_s > timeout_s:
            if not self.timed_out:
                self.error_count += 1
                self.timed_out = True
            self.command = 0
        if self.stopped:
            return 0.0
        thrust = command_to_thrust(self.command, layout)
        return -thrust if self.reversed else thrust

    def status(
        self, thrust_n: float, params: ThrusterDynamicsParams, layout: ThrusterLayout, dt_s: float
    ) -> object:
        """``esc.Status`` from the actual thrust: rpm ~ sqrt(thrust), power ~ thrust^1.5."""
        limit = layout.max_forward_n if thrust_n >= 0 else layout.max_reverse_n
        frac = min(1.0, abs(thrust_n) / limit)
        rpm = math.copysign(params.max_rpm * math.sqrt(frac), thrust_n)
        power_w = params.max_power_w * frac**1.5
        current = power_w / params.bus_voltage_v
        # First-order heating towards 20 C + 40 K at full power, 60 s time constant.
        target = 293.15 + 40.0 * power_w / params.max_power_w
        self.temperature_k += (target - self.temperature_k) * min(1.0, dt_s / 60.0)
        return dronecan.uavcan.equipment.esc.Status(
            error_count=self.error_count,
            voltage=params.bus_voltage_v,
            current=current,
            temperature=self.temperature_k,
            rpm=round(rpm),
            power_rating_pct=round(100 * power_w / params.max_power_w),
            esc_index=self.command_index,
        )


def node_status(uptime_s: float) -> object:
    """A NodeStatus as a third party sends it (tests); our nodes publish theirs through dronecan."""
    ns = dronecan.uavcan.protocol.NodeStatus
    return ns(uptime_sec=int(uptime_s), health=0, mode=0, sub_mode=0, vendor_specific_status_code=0)


@dataclass
class AhrsNoise:
    """Heading noise and bias, gyro noise and bias (the bias drawn once per run from the seed)."""

    heading_noise_rad: float
    heading_bias_rad: float
    gyro_noise_radps: float
    gyro_bias_radps: float

    def measure(
        self, heading_rad: float, yaw_rate_radps: float, rng: np.random.Generator
    ) -> tuple[float, float]:
        h = heading_rad + self.heading_bias_rad + rng.normal(0.0, self.heading_noise_rad)
        r = yaw_rate_radps + self.gyro_bias_radps + rng.normal(0.0, self.gyro_noise_radps)
        return math.atan2(math.sin(h), math.cos(h)), r


@dataclass
class DvlServer:
    """The DVL-A50's TCP server: every connected client gets every report line."""

    host: str
    port: int
    clients: list[socket.socket] = field(default_factory=list)
    _listener: socket.socket | None = None

    def open(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, self.port))
        s.listen(4)
        s.setblocking(False)
        self._listener = s
        self.port = s.getsockname()[1]

    def accept(self) -> None:
        if self._listener is None:
            return
        while True:
            try:
                conn, addr = self._listener.accept()
            except BlockingIOError:
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            log.info("DVL client connected from %s:%d", *addr)
            self.clients.append(conn)

    def send(self, line: bytes) -> None:
        for c in list(self.clients):
            try:
                c.sendall(line)
            except (BlockingIOError, OSError):
                # A client that cannot keep up or went away is dropped, as the DVL does.
                c.close()
                self.clients.remove(c)

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.clients.clear()
        if self._listener is not None:
            self._listener.close()
            self._listener = None
