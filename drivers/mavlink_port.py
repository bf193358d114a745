"""MAVLink 2 endpoints in pymavlink's connection-string convention, never blocking.

- ``udpin:HOST:PORT``  bind and answer whoever sent to it;
- ``udpout:HOST:PORT`` send to a fixed peer (QGroundControl listens on ``udpout:127.0.0.1:14550``);
- ``tcpin:HOST:PORT``  a TCP server, every client its own stream;
- ``serial:DEVICE[:BAUD]`` or ``DEVICE[,BAUD]`` (e.g. ``/dev/ttyUSB0,57600``) a serial line (pyserial).

The codec is pymavlink's generated ``ardupilotmega`` dialect used directly, so no ``mavutil``
globals or environment-selected dialects reach the vehicle process. Every endpoint returns what it
received as ``(message, channel)`` pairs, where ``channel`` names the peer it came from, so the router
can forward to the other peers without echoing back.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.config import local_address_for, parse_host_port
from drivers.errors import ConfigError, DriverError
from drivers.mavlink_framing import Framer

log = logging.getLogger(__name__)

SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux: the kernel's drop count per datagram


@dataclass
class Endpoint:
    """Base: a place MAVLink bytes come from and go to. Subclasses implement ``_read`` and ``_write``."""

    spec: str
    dropped: Counter[str] = field(default_factory=Counter)
    received: int = 0
    sent_bytes: int = 0
    _framers: dict[Any, Framer] = field(default_factory=dict)

    # A datagram carries whole packets (its leftover bytes never join the next datagram's); streams
    # (TCP, serial) keep a partial packet for the bytes that complete it.
    datagrams = False

    def _parse(self, peer: Any, data: bytes) -> list[mavlink.MAVLink_message]:
        framer = self._framers.get(peer)
        if framer is None:
            framer = self._framers[peer] = Framer(datagrams=self.datagrams, dropped=self.dropped)
        msgs = framer.feed(data, time.monotonic())
        self.received += len(msgs)
        return msgs

    def poll(self) -> list[tuple[mavlink.MAVLink_message, Any]]:
        out = []
        for peer, data in self._read():
            out += [(m, (self.spec, peer)) for m in self._parse(peer, data)]
        return out

    def write(self, data: bytes, exclude: Any = None) -> None:
        """Send packed bytes to every peer of this endpoint except ``exclude`` (a channel from poll)."""
        self._write(data, exclude[1] if exclude is not None and exclude[0] == self.spec else _NOBODY)

    def write_to(self, data: bytes, peer: Any) -> None:
        """Send packed bytes to one peer of this endpoint."""
        self._write_one(data, peer)

    def _read(self) -> list[tuple[Any, bytes]]:
        raise NotImplementedError

    def _write_one(self, data: bytes, peer: Any) -> None:
        raise NotImplementedError

    def _write(self, data: bytes, exclude_peer: Any) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


_NOBODY = object()


@dataclass
class UdpEndpoint(Endpoint):
    """``udpin`` binds where it is told and answers its senders: at most ``max_peers`` of them, each
    forgotten after ``peer_timeout_s`` of silence. ``udpout`` binds its own side where the route to
    its peer leaves (loopback for a local peer) and hears that peer only."""

    datagrams = True
    listen: bool = False
    host: str = "127.0.0.1"
    port: int = 14550
    max_peers: int = 8
    peer_timeout_s: float = 30.0
    max_datagrams: int = 500  # a poll's input queue: beyond it the oldest are dropped (counted)
    max_drain: int = 4000  # datagrams read per poll at most
    max_poll_bytes: int = 32768  # read per poll at most (and one datagram more): the rest waits queued
    largest_poll_bytes: int = 0
    peers: dict[tuple[str, int], float] = field(default_factory=dict)  # address -> last heard
    _sock: socket.socket = field(init=False)
    _fixed: tuple[str, int] | None = None
    _kernel_drops: int = 0

    def __post_init__(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        try:
            if self.listen:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((self.host, self.port))
            else:
                sock.bind((local_address_for(self.host, self.port), 0))
                self._fixed = (socket.gethostbyname(self.host), self.port)
                self.peers[self._fixed] = math.inf
        except (OSError, ConfigError) as err:
            sock.close()
            raise DriverError(f"MAVLink endpoint {self.spec}: {err}") from err
        # The kernel's count of datagrams its full buffer dropped, read with each datagram.
        with contextlib.suppress(OSError, AttributeError):
            sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        self._sock = sock

    def _heard(self, addr: tuple[str, int], now: float) -> bool:
        if self._fixed is not None:
            return addr == self._fixed
        for peer, last in list(self.peers.items()):
            if now - last > self.peer_timeout_s:
                del self.peers[peer]
                self._framers.pop(peer, None)
        if addr not in self.peers and len(self.peers) >= self.max_peers:
            return False
        self.peers[addr] = now
        return True

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def _read(self) -> list[tuple[Any, bytes]]:
        """At most ``max_datagrams`` of the newest; every datagram is either returned or counted."""
        queue: deque[tuple[Any, bytes]] = deque(maxlen=self.max_datagrams)
        read = 0
        for _ in range(self.max_drain):
            if read >= self.max_poll_bytes:
                break
            try:
                data, ancillary, _flags, addr = self._sock.recvmsg(65535, socket.CMSG_SPACE(4))
            except (BlockingIOError, InterruptedError):
                break
            except OSError as err:  # e.g. ECONNREFUSED after a send to a closed peer
                self.dropped["socket_error"] += 1
                log.debug("MAVLink receive on %s: %s", self.spec, err)
                continue
            read += len(data)
            self._count_kernel_drops(ancillary)
            if not self._heard(addr, time.monotonic()):
                self.dropped["foreign_sender" if self._fixed is not None else "too_many_peers"] += 1
                continue
            if len(queue) == queue.maxlen:
                self.dropped["input_overflow"] += 1  # the oldest gives way: stale commands age worst
            queue.append((addr, data))
        self.largest_poll_bytes = max(self.largest_poll_bytes, read)
        return list(queue)

    def _count_kernel_drops(self, ancillary: list[tuple[int, int, bytes]]) -> None:
        for level, kind, raw in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(raw) >= 4:
                total = int.from_bytes(raw[:4], sys.byteorder)
                if total > self._kernel_drops:
                    self.dropped["kernel_overflow"] += total - self._kernel_drops
                self._kernel_drops = total

    def _write(self, data: bytes, exclude_peer: Any) -> None:
        for peer in list(self.peers):
            if peer == exclude_peer:
                continue
            try:
                self._sock.sendto(data, peer)
                self.sent_bytes += len(data)
            except OSError:
                self.dropped["send_error"] += 1

    def _write_one(self, data: bytes, peer: Any) -> None:
        try:
            self._sock.sendto(data, peer)
            self.sent_bytes += len(data)
        except OSError:
            self.dropped["send_error"] += 1

    def close(self) -> None:
        self._sock.close()


@dataclass
class TcpServerEndpoint(Endpoint):
    """``tcpin``: a server whose clients are each their own stream, at most ``max_clients`` at once;
    one more is closed as it is accepted (counted), so connections cannot exhaust the process."""

    host: str = "127.0.0.1"
    port: int = 5760
    max_clients: int = 8
    max_client_bytes: int = 65536  # read from one client per poll: the rest waits, and TCP slows it
    clients: dict[int, socket.socket] = field(default_factory=dict)
    _listener: socket.socket = field(init=False)

    def __post_init__(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.port))
            s.listen(8)
        except OSError as err:
            s.close()
            raise DriverError(f"MAVLink endpoint {self.spec}: {err}") from err
        s.setblocking(False)
        self._listener = s

    @property
    def address(self) -> tuple[str, int]:
        return self._listener.getsockname()

    def _drop_client(self, fd: int) -> None:
        sock = self.clients.pop(fd, None)
        if sock is not None:
            sock.close()
        self._framers.pop(fd, None)

    def _read(self) -> list[tuple[Any, bytes]]:
        while True:
            try:
                conn, _ = self._listener.accept()
            except BlockingIOError:
                break
            if len(self.clients) >= self.max_clients:
                conn.close()
                self.dropped["too_many_clients"] += 1
                continue
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients[conn.fileno()] = conn
        out = []
        for fd, conn in list(self.clients.items()):
            budget = self.max_client_bytes
            while budget > 0:
                try:
                    data = conn.recv(min(65536, budget))
                except BlockingIOError:
                    break
                except OSError:
                    self._drop_client(fd)
                    break
                if not data:
                    self._drop_client(fd)
                    break
                budget -= len(data)
                out.append((fd, data))
        return out

    def _write(self, data: bytes, exclude_peer: Any) -> None:
        for fd, conn in list(self.clients.items()):
            if fd == exclude_peer:
                continue
            try:
                conn.send(data)
                self.sent_bytes += len(data)
            except BlockingIOError:
                self.dropped["send_backlog"] += 1  # a slow client loses telemetry, not the loop
            except OSError:
                self._drop_client(fd)

    def _write_one(self, data: bytes, peer: Any) -> None:
        conn = self.clients.get(peer)
        if conn is None:
            return
        try:
            conn.send(data)
            self.sent_bytes += len(data)
        except BlockingIOError:
            self.dropped["send_backlog"] += 1
        except OSError:
            self._drop_client(peer)

    def close(self) -> None:
        for fd in list(self.clients):
            self._drop_client(fd)
        self._listener.close()


@dataclass
class SerialEndpoint(Endpoint):
    device: str = ""
    baud: int = 57600
    _port: Any = field(init=False)

    def __post_init__(self) -> None:
        try:
            import serial
        except ImportError as err:
            raise DriverError("serial endpoints need pyserial") from err
        try:
            self._port = serial.Serial(self.device, self.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError, ValueError) as err:
            raise DriverError(f"MAVLink endpoint {self.spec}: {err}") from err

    def _read(self) -> list[tuple[Any, bytes]]:
        try:
            data = self._port.read(4096)
        except OSError as err:
            self.dropped["serial_error"] += 1
            log.debug("serial read: %s", err)
            return []
        return [(self.device, bytes(data))] if data else []

    def _write(self, data: bytes, exclude_peer: Any) -> None:
        if exclude_peer == self.device:
            return
        try:
            self._port.write(data)
            self.sent_bytes += len(data)
        except Exception:  # pyserial's write timeout and OS errors: telemetry is best effort
            self.dropped["send_error"] += 1

    def _write_one(self, data: bytes, peer: Any) -> None:
        self._write(data, _NOBODY)

    def close(self) -> None:
        self._port.close()


def open_endpoint(spec: str, *, max_peers: int = 8, peer_timeout_s: float = 30.0) -> Endpoint:
    """An endpoint from a pymavlink-style connection string; ``max_peers``: udpin senders or tcpin
    clients at once, a silent udpin sender forgotten after ``peer_timeout_s``."""
    kind, sep, rest = spec.partition(":")
    if kind in ("udpin", "udpout", "udp"):
        host, port = parse_host_port(rest, f"MAVLink endpoint {spec!r}")
        listen = kind != "udpout"
        return UdpEndpoint(
            spec, listen=listen, host=host, port=port, max_peers=max_peers, peer_timeout_s=peer_timeout_s
        )
    if kind == "tcpin":
        host, port = parse_host_port(rest, f"MAVLink endpoint {spec!r}")
        return TcpServerEndpoint(spec, host=host, port=port, max_clients=max_peers)
    if kind == "serial" or spec.startswith("/dev/") or (not sep and os.path.exists(spec.split(",")[0])):
        target = rest if kind == "serial" else spec
        device, _, baud = target.replace(",", ":").partition(":")
        if not device or (baud and not baud.isdigit()):
            raise ConfigError(f"MAVLink endpoint {spec!r}: expected serial:DEVICE[:BAUD] or DEVICE[,BAUD]")
        return SerialEndpoint(spec, device=device, baud=int(baud) if baud else 57600)
    raise ConfigError(
        f"MAVLink endpoint {spec!r}: expected udpin:, udpout:, tcpin:, serial: or a device path"
    )
