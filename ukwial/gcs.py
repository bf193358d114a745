"""A minimal pymavlink ground station on a UDP socket (loopback only): used by the SITL tests and
benchmarks to act as QGroundControl would."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink


@dataclass
class GroundStation:
    """Talks to an autopilot's ``udpin:127.0.0.1:PORT`` endpoint."""

    port: int
    host: str = "127.0.0.1"
    system_id: int = 255
    component_id: int = 190
    sock: socket.socket = field(init=False)
    mav: mavlink.MAVLink = field(init=False)
    seen: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), (self.host, self.port))
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_bytes(self, data: bytes) -> None:
        self.sock.sendto(data, (self.host, self.port))

    def drain(self) -> list[Any]:
        out: list[Any] = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            out += self.mav.parse_buffer(data) or []
        self.seen += out
        return out

    def wait_for(
        self,
        kind: str,
        timeout_s: float,
        predicate: Callable[[Any], bool] = lambda m: True,
        poke: Callable[[], None] | None = None,
    ) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.drain():
                if m.get_type() == kind and predicate(m):
                    return m
            if poke is not None:
                poke()
            time.sleep(0.05)
        raise TimeoutError(f"no {kind} within {timeout_s} s; saw {sorted({m.get_type() for m in self.seen})}")

    def command(self, cmd: int, *params: float, target_system: int = 1, timeout_s: float = 10.0) -> Any:
        p = (*params, 0, 0, 0, 0, 0, 0, 0)[:7]
        self.send(mavlink.MAVLink_command_long_message(target_system, 1, cmd, 0, *p))
        return self.wait_for("COMMAND_ACK", timeout_s, lambda m: m.command == cmd)

    def connect(self, timeout_s: float = 60.0) -> Any:
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )
        return self.wait_for("HEARTBEAT", timeout_s, poke=lambda: self.send(hb))

    def close(self) -> None:
        self.sock.close()
