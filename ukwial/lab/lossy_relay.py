"""A degraded radio link on 127.0.0.1 (SAFETY-CASES C11), between a ground station and a vehicle's
``udpin`` port: each datagram lost with ``loss``, delayed by up to ``jitter_s`` (so some arrive out
of order), and the vehicle-to-station direction held to ``downlink_bps`` (a radio's baud rate: what
does not fit is dropped, as its buffer overflows). The station sends to :attr:`LossyRelay.port`."""

from __future__ import annotations

import heapq
import random
import socket
import threading
import time

from ukwial.stack import free_port

HEARTBEAT_ID = b"\0\0\0"  # MAVLink 2's message id bytes of HEARTBEAT


class LossyRelay(threading.Thread):
    def __init__(
        self, vehicle_port: int, *, loss: float, jitter_s: float, seed: int, downlink_bps: float = 0.0
    ) -> None:
        super().__init__(daemon=True)
        self.loss, self.jitter_s, self.downlink_bps = loss, jitter_s, downlink_bps
        self.port = free_port()
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.settimeout(0.005)
        self.rng = random.Random(seed)
        self.station: tuple[str, int] | None = None
        self.delivered_heartbeats: list[float] = []  # monotonic, as handed to the vehicle
        self.counts = {"up": 0, "up_lost": 0, "down": 0, "down_lost": 0, "down_over_rate": 0}
        self.stop = threading.Event()
        self._queue: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._n = 0
        self._tokens = 0.0
        self._tokens_s = time.monotonic()

    def _fits_downlink(self, size: int, now: float) -> bool:
        if self.downlink_bps <= 0:
            return True
        rate = self.downlink_bps / 10  # bytes a second: 8 data bits, a start and a stop bit
        self._tokens = min(rate * 0.1, self._tokens + (now - self._tokens_s) * rate)  # 100 ms of buffer
        self._tokens_s = now
        if self._tokens < size:
            return False
        self._tokens -= size
        return True

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                data = None
            now = time.monotonic()
            if data is not None:
                up = addr != self.vehicle
                if up:
                    self.station = addr
                target = self.vehicle if up else self.station
                way = "up" if up else "down"
                self.counts[way] += 1
                if target is None:
                    pass
                elif not up and not self._fits_downlink(len(data), now):
                    self.counts["down_over_rate"] += 1
                elif self.rng.random() < self.loss:
                    self.counts[f"{way}_lost"] += 1
                else:
                    self._n += 1
                    due = now + self.rng.uniform(0.0, self.jitter_s)
                    heapq.heappush(self._queue, (due, self._n, data, target))
            while self._queue and self._queue[0][0] <= now:
                _, _, data, target = heapq.heappop(self._queue)
                if target == self.vehicle and data[7:10] == HEARTBEAT_ID:
                    self.delivered_heartbeats.append(time.monotonic())
                self.sock.sendto(data, target)

    def close(self) -> None:
        self.stop.set()
        self.join()
        self.sock.close()
