"""A scanning sonar speaking the Ping360 protocol (bluerobotics-ping's definitions) over UDP.

Each ``transducer`` request (angle in gradians, 0 = bow, clockwise; sample period in 25 ns ticks;
number of samples) is answered with a ``device_data`` message of intensity samples, sent no earlier
than the echo's round trip 2R/c of simulated time after the request. An ``auto_transmit`` request
starts the device's own scan (start to stop angle in ``num_steps`` gradians, ``delay`` ms between
pings, answered with ``auto_device_data``) until ``motor_off`` or a ``transducer`` request.
Intensities: volume reverberation (Rayleigh speckle about ``reverberation_level``), each contact
inside the beam as a pulse at its range (Gaussian beam pattern, target strength relative to -10 dB,
Rayleigh speckle; the sonar's time-varied gain is taken to compensate spreading), and occasional
false echoes.
"""

from __future__ import annotations

import logging
import math
import socket
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from brping import definitions
from brping.pingmessage import PingMessage, PingParser

from sitl.contacts import ContactState
from sitl.scenario import SonarSpec

log = logging.getLogger(__name__)

TICK_S = 25e-9  # Ping360 sample period unit
GRADIANS = 400


def _fill(m: PingMessage, angle: int, samples: bytes, request: Any) -> bytes:
    m.mode = 1
    m.gain_setting = request.gain_setting
    m.angle = angle
    m.transmit_duration = request.transmit_duration
    m.sample_period = request.sample_period
    m.transmit_frequency = request.transmit_frequency
    m.number_of_samples = len(samples)
    m.data = bytearray(samples)
    m.data_length = len(samples)
    m.src_device_id, m.dst_device_id = 2, 0
    return bytes(m.pack_msg_data())


def device_data(angle: int, samples: bytes, request: Any) -> bytes:
    """The answer to a ``transducer`` request."""
    return _fill(PingMessage(definitions.PING360_DEVICE_DATA), angle, samples, request)


def auto_device_data(angle: int, samples: bytes, request: Any) -> bytes:
    """One ping of an ``auto_transmit`` scan: device_data plus the scan's own settings."""
    m = PingMessage(definitions.PING360_AUTO_DEVICE_DATA)
    m.start_angle, m.stop_angle = request.start_angle, request.stop_angle
    m.num_steps, m.delay = request.num_steps, request.delay
    return _fill(m, angle, samples, request)


def echo_line(
    angle_rad: float,
    n_samples: int,
    sample_m: float,
    own: np.ndarray,
    contacts: list[ContactState],
    spec: SonarSpec,
    rng: np.random.Generator,
    pulse_m: float,
) -> np.ndarray:
    """Intensity samples (0-255) of one ping along bow-relative ``angle_rad`` from own = (n, e, psi)."""
    ranges = (np.arange(n_samples) + 0.5) * sample_m
    line = spec.reverberation_level * rng.rayleigh(1.0 / math.sqrt(math.pi / 2), n_samples)
    beam = math.radians(spec.beam_deg)
    for c in contacts:
        dn, de = c.north_m - own[0], c.east_m - own[1]
        d = math.hypot(dn, de)
        if d < 0.5 or d > ranges[-1] + c.radius_m:
            continue
        off = math.atan2(
            math.sin(math.atan2(de, dn) - own[2] - angle_rad),
            math.cos(math.atan2(de, dn) - own[2] - angle_rad),
        )
        extent = math.atan2(c.radius_m, d)
        off = max(0.0, abs(off) - extent)  # any part of the body in the beam's axis echoes fully
        gain = math.exp(-4 * math.log(2) * (off / beam) ** 2)
        if gain < 1e-3:
            continue
        level = spec.contact_level * 10 ** ((c.target_strength_db + 10.0) / 20.0) * gain
        width = max(pulse_m, 0.5 * c.radius_m)
        amp = level * rng.rayleigh(1.0 / math.sqrt(math.pi / 2))  # speckle, mean one
        line += amp * np.exp(-0.5 * ((ranges - (d - 0.5 * c.radius_m)) / width) ** 2)
    if rng.random() < spec.false_echo_rate_per_ping:
        r = rng.uniform(2.0, ranges[-1])
        line += spec.contact_level * rng.uniform(0.5, 1.2) * np.exp(-0.5 * ((ranges - r) / pulse_m) ** 2)
    return np.clip(line, 0, 255).astype(np.uint8)


@dataclass
class AutoScan:
    request: Any
    peer: tuple[str, int]
    angle: int
    next_s: float


@dataclass
class Pending:
    due_s: float
    peer: tuple[str, int]
    packet: bytes


@dataclass
class SonarServer:
    """The UDP endpoint of the emulated sonar. ``serve`` takes requests and sends replies that are due."""

    spec: SonarSpec
    rng: np.random.Generator
    pending: list[Pending] = field(default_factory=list)
    auto: AutoScan | None = None
    rejected: int = 0
    pings: int = 0
    _sock: socket.socket | None = None
    _bound_port: int = 0
    _parsers: dict[tuple[str, int], PingParser] = field(default_factory=dict)

    def open(self) -> None:
        """Bind the spec's port; reopened after a close, the port it had (an ephemeral one included),
        so that whoever it answered finds it again."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((self.spec.host, self._bound_port or self.spec.port))
        s.setblocking(False)
        self._sock = s
        self._bound_port = int(s.getsockname()[1])

    @property
    def is_open(self) -> bool:
        return self._sock is not None

    @property
    def port(self) -> int:
        assert self._sock is not None
        return int(self._sock.getsockname()[1])

    def serve(self, t_s: float, own: np.ndarray, contacts: list[ContactState]) -> None:
        if self._sock is None:
            return
        while True:
            try:
                data, peer = self._sock.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError:
                continue
            parser = self._parsers.setdefault(peer, PingParser())
            for b in data:
                if parser.parse_byte(b) == PingParser.NEW_MESSAGE:
                    self._request(parser.rx_msg, peer, t_s, own, contacts)
        self._auto_step(t_s, own, contacts)
        due = [p for p in self.pending if p.due_s <= t_s]
        self.pending = [p for p in self.pending if p.due_s > t_s]
        for p in due:
            try:
                self._sock.sendto(p.packet, p.peer)
            except OSError:
                self.rejected += 1

    def _request(
        self, msg: Any, peer: tuple[str, int], t_s: float, own: np.ndarray, contacts: list[ContactState]
    ) -> None:
        if msg.message_id == definitions.PING360_AUTO_TRANSMIT:
            if not 10 <= msg.number_of_samples <= 1200 or msg.sample_period < 80 or not msg.num_steps:
                self.rejected += 1
                return
            self.auto = AutoScan(msg, peer, int(msg.start_angle) % GRADIANS, t_s)
            return
        if msg.message_id == definitions.PING360_MOTOR_OFF:
            self.auto = None
            return
        self.auto = None  # a single transducer request ends an automatic scan, as on the device
        self._ping(msg, peer, t_s, own, contacts, int(msg.angle), definitions.PING360_DEVICE_DATA)

    def _ping(
        self,
        msg: Any,
        peer: tuple[str, int],
        t_s: float,
        own: np.ndarray,
        contacts: list[ContactState],
        angle: int,
        reply_id: int,
    ) -> float:
        """Compute one ping's echo line and queue its reply; returns the round trip, s."""
        n = int(msg.number_of_samples)
        if reply_id == definitions.PING360_DEVICE_DATA and (
            msg.message_id != definitions.PING360_TRANSDUCER
            or not msg.transmit
            or not 10 <= n <= 1200
            or msg.sample_period < 80
            or not 0 <= angle < GRADIANS
        ):
            self.rejected += 1  # an unknown request, or one with parameters the device refuses
            return 0.0
        c = self.spec.speed_of_sound_mps
        sample_m = msg.sample_period * TICK_S * c / 2
        pulse_m = max(msg.transmit_duration * 1e-6 * c / 2, sample_m)
        angle_rad = angle * 2 * math.pi / GRADIANS
        line = echo_line(angle_rad, n, sample_m, own, contacts, self.spec, self.rng, pulse_m)
        round_trip = 2 * n * sample_m / c
        packet = (
            device_data(angle, line.tobytes(), msg)
            if reply_id == definitions.PING360_DEVICE_DATA
            else auto_device_data(angle, line.tobytes(), msg)
        )
        self.pending.append(Pending(t_s + round_trip, peer, packet))
        self.pings += 1
        return round_trip

    def _auto_step(self, t_s: float, own: np.ndarray, contacts: list[ContactState]) -> None:
        a = self.auto
        if a is None or t_s < a.next_s:
            return
        m = a.request
        rtt = self._ping(m, a.peer, t_s, own, contacts, a.angle, definitions.PING360_AUTO_DEVICE_DATA)
        a.next_s = t_s + rtt + m.delay * 1e-3
        start, stop, step = int(m.start_angle), int(m.stop_angle), int(m.num_steps)
        a.angle = (a.angle + step) % GRADIANS
        if (stop - start) % GRADIANS and (a.angle - start) % GRADIANS > (stop - start) % GRADIANS:
            a.angle = start % GRADIANS  # wrap back to the sector's start (a full circle never wraps)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
