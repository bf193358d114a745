"""MAVLink 2 endpoints on sockets, in pymavlink's connection-string convention, never blocking.

``udpin:HOST:PORT`` binds and answers whoever sent to it; ``udpout:HOST:PORT`` sends to a fixed peer
(QGroundControl listens on ``udpout:127.0.0.1:14550``). The codec is pymavlink's generated
``ardupilotmega`` dialect used directly, so no ``mavutil`` globals or environment-selected dialects
reach the vehicle process.
"""

from __future__ import annotations

import logging
import socket
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.config import parse_host_port
from drivers.errors import ConfigError, DriverError

log = logging.getLogger(__name__)


def make_codec(system_id: int, component_id: int) -> mavlink.MAVLink:
    codec = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    codec.robust_parsing = True  # bad bytes become BAD_DATA messages instead of exceptions
    return codec


@dataclass
class MavlinkPort:
    """One UDP endpoint. ``poll()`` returns decoded messages; ``send()`` packs with our ids."""

    spec: str
    system_id: int = 1
    component_id: int = 1
    dropped: Counter[str] = field(default_factory=Counter)
    received: int = 0
    sent: int = 0
    _sock: socket.socket = field(init=False)
    _peers: list[tuple[str, int]] = field(default_factory=list)
    _codec: mavlink.MAVLink = field(init=False)

    def __post_init__(self) -> None:
        kind, _, rest = self.spec.partition(":")
        if kind not in ("udpin", "udpout"):
            raise ConfigError(f"MAVLink endpoint {self.spec!r}: only udpin: and udpout: are supported")
        host, port = parse_host_port(rest, f"MAVLink endpoint {self.spec!r}")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        try:
            if kind == "udpin":
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((host, port))
            else:
                self._peers.append((host, port))
        except OSError as err:
            sock.close()
            raise DriverError(f"MAVLink endpoint {self.spec}: {err}") from err
        self._sock = sock
        self._codec = make_codec(self.system_id, self.component_id)

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def poll(self, max_datagrams: int = 1000) -> list[mavlink.MAVLink_message]:
        out: list[mavlink.MAVLink_message] = []
        for _ in range(max_datagrams):
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as err:  # e.g. ECONNREFUSED from an earlier send to a closed peer
                self.dropped["socket_error"] += 1
                log.debug("MAVLink receive: %s", err)
                continue
            if addr not in self._peers:
                self._peers.append(addr)
            try:
                msgs = self._codec.parse_buffer(data) or []
            except Exception as err:  # pymavlink raises assorted errors on hostile input
                self.dropped["decode_error"] += 1
                log.debug("MAVLink decode: %s", err)
                self._codec = make_codec(self.system_id, self.component_id)
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    self.dropped["bad_data"] += 1
                    continue
                self.received += 1
                out.append(m)
        return out

    def send(self, msg: mavlink.MAVLink_message) -> None:
        if not self._peers:
            return
        try:
            data = msg.pack(self._codec)
        except Exception as err:
            self.dropped["encode_error"] += 1
            log.warning("cannot pack %s: %s", msg.get_type(), err)
            return
        self._codec.seq = (self._codec.seq + 1) % 256
        for peer in self._peers:
            try:
                self._sock.sendto(data, peer)
                self.sent += 1
            except OSError:
                self.dropped["send_error"] += 1

    def close(self) -> None:
        self._sock.close()
