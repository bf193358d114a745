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
    signing_key: bytes | None = None  # sign what we send (MAVLink 2), as a signing ground station
    _cursor: int = 0

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        if self.signing_key is not None:
            sig = self.mav.signing
            sig.secret_key, sig.sign_outgoing, sig.link_id = self.signing_key, True, 1
            sig.timestamp = int((time.time() - 1420070400) * 100_000)
            sig.allow_unsigned_callback = lambda _mav, _msg_id: True  # read everything; judge nothing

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
        since: int | None = None,
    ) -> Any:
        """The first matching message after the previous match (or after index ``since`` of ``seen``)."""
        start = self._cursor if since is None else since
        deadline = time.monotonic() + timeout_s
        while True:
            for i in range(start, len(self.seen)):
                m = self.seen[i]
                if m.get_type() == kind and predicate(m):
                    self._cursor = i + 1
                    return m
            start = len(self.seen)
            if time.monotonic() >= deadline:
                break
            if poke is not None:
                poke()
            time.sleep(0.02)
            self.drain()
        raise TimeoutError(f"no {kind} within {timeout_s} s; saw {sorted({m.get_type() for m in self.seen})}")

    def command(self, cmd: int, *params: float, target_system: int = 1, timeout_s: float = 10.0) -> Any:
        p = (*params, 0, 0, 0, 0, 0, 0, 0)[:7]
        self.drain()
        mark = len(self.seen)
        self.send(mavlink.MAVLink_command_long_message(target_system, 1, cmd, 0, *p))
        return self.wait_for("COMMAND_ACK", timeout_s, lambda m: m.command == cmd, since=mark)

    def arm(self, within_s: float = 30.0) -> Any:
        """Arm, asked again while it is TEMPORARILY_REJECTED (the autopilot still finding its ESC
        nodes, or navigation not yet converged), as an operator would; returns the last ack."""
        deadline = time.monotonic() + within_s
        while True:
            ack = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if ack.result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() > deadline:
                return ack
            time.sleep(0.5)

    def wait_motors_healthy(self, timeout_s: float = 30.0) -> Any:
        """The first SYS_STATUS that says the ESCs are all in place and reporting."""
        bit = mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        return self.wait_for("SYS_STATUS", timeout_s, lambda m: m.onboard_control_sensors_health & bit)

    def connect(self, timeout_s: float = 60.0) -> Any:
        """A heartbeat from the vehicle that arrives after this call (so a restarted vehicle's)."""
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )
        self.drain()
        return self.wait_for("HEARTBEAT", timeout_s, poke=lambda: self.send(hb), since=len(self.seen))

    def close(self) -> None:
        self.sock.close()


def upload_mission(gcs: GroundStation, items: list[Any], timeout_s: float = 30.0) -> int:
    """The mission protocol from the ground station's side; returns the MISSION_ACK type."""
    gcs.drain()
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for m in gcs.drain():
            kind = m.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                gcs.send(items[m.seq])
            elif kind == "MISSION_ACK":
                return int(m.type)
        time.sleep(0.01)
    raise TimeoutError("mission upload did not finish")


def download_mission(gcs: GroundStation, timeout_s: float = 30.0) -> list[Any]:
    gcs.drain()
    gcs._cursor = len(gcs.seen)
    gcs.send(mavlink.MAVLink_mission_request_list_message(1, 1, mavlink.MAV_MISSION_TYPE_MISSION))
    count = gcs.wait_for("MISSION_COUNT", timeout_s).count
    items = []
    for seq in range(count):
        gcs.send(mavlink.MAVLink_mission_request_int_message(1, 1, seq, mavlink.MAV_MISSION_TYPE_MISSION))
        items.append(gcs.wait_for("MISSION_ITEM_INT", timeout_s, lambda m, s=seq: m.seq == s))
    gcs.send(
        mavlink.MAVLink_mission_ack_message(
            1, 1, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION
        )
    )
    return items


def param_set(gcs: GroundStation, name: str, value: float, timeout_s: float = 10.0) -> float:
    gcs.drain()
    gcs._cursor = len(gcs.seen)
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))
    return float(gcs.wait_for("PARAM_VALUE", timeout_s, lambda m: m.param_id == name).param_value)


def param_get(gcs: GroundStation, name: str, timeout_s: float = 10.0) -> float:
    gcs.drain()
    gcs._cursor = len(gcs.seen)
    gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    return float(gcs.wait_for("PARAM_VALUE", timeout_s, lambda m: m.param_id == name).param_value)
