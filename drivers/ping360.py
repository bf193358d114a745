"""Ping360-protocol sonar client over UDP (bluerobotics-ping's message definitions) and its detector.

The client runs a sector scan without blocking: one ``transducer`` request at a time, the next angle
when the ``device_data`` answer arrives (or the request times out), sweeping back and forth. The
sector can be steered off the bow (:meth:`Ping360Client.steer`), a new centre taking effect at the
start of the next sweep, so that a vehicle turned away from its track still watches along it.
 Each ping
carries its own time and the own-ship pose at transmission. Malformed or unexpected frames are
counted per reason and dropped.

The detector finds echoes with cell-averaging CFAR along range and clusters them across neighbouring
beams; each cluster is one detection (strength-weighted range and bearing, the pose of its strongest
ping).
"""

from __future__ import annotations

import logging
import math
import socket
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from brping import definitions
from brping.pingmessage import PingMessage, PingParser

from drivers.config import local_address_for

log = logging.getLogger(__name__)

TICK_S = 25e-9
GRADIANS = 400


@dataclass(frozen=True)
class SonarProfile:
    """What the client asks of the sonar. "long-range": 120 m, +-60 deg; "ping360": 50 m, +-45 deg."""

    range_m: float = 120.0
    half_sector_deg: float = 60.0
    step_grad: int = 3
    samples: int = 1200
    gain_setting: int = 1
    transmit_frequency_khz: int = 750
    beam_deg: float = 3.0
    speed_of_sound_mps: float = 1500.0
    request_timeout_s: float = 1.0

    @classmethod
    def named(cls, name: str) -> SonarProfile:
        if name == "long-range":
            return cls()
        if name == "ping360":
            return cls(range_m=50.0, half_sector_deg=45.0, step_grad=2, samples=1000, beam_deg=2.0)
        raise ValueError(f"unknown sonar profile {name!r}")

    @property
    def sample_period_ticks(self) -> int:
        return round(2 * self.range_m / self.speed_of_sound_mps / self.samples / TICK_S)

    @property
    def sample_m(self) -> float:
        return self.sample_period_ticks * TICK_S * self.speed_of_sound_mps / 2

    def angles(self) -> list[int]:
        half = round(self.half_sector_deg / 360 * GRADIANS)
        return list(range(-half, half + 1, self.step_grad))


@dataclass(frozen=True)
class Pose:
    stamp_s: float
    north_m: float
    east_m: float
    heading_rad: float
    heading_sigma_rad: float = 0.0


@dataclass(frozen=True)
class Ping:
    stamp_s: float
    angle_rad: float  # relative to the bow, clockwise
    samples: np.ndarray
    sample_m: float
    pose: Pose


def transducer_request(profile: SonarProfile, angle_grad: int) -> bytes:
    m = PingMessage(definitions.PING360_TRANSDUCER)
    m.mode = 1
    m.gain_setting = profile.gain_setting
    m.angle = angle_grad % GRADIANS
    m.transmit_duration = 100  # microseconds: 7.5 cm of pulse
    m.sample_period = profile.sample_period_ticks
    m.transmit_frequency = profile.transmit_frequency_khz
    m.number_of_samples = profile.samples
    m.transmit = 1
    m.reserved = 0
    m.dst_device_id = 2
    return bytes(m.pack_msg_data())


def whole_messages(data: bytes) -> bool:
    """A datagram that is whole Ping messages ("BR", length, id, ids, payload, checksum), each with its
    checksum right: only such a one is handed to brping's parser, which takes a byte per Python call
    (about 1 us), so that a flood of anything else costs one ``sum`` per datagram."""
    i = 0
    while i < len(data):
        if len(data) - i < 10 or data[i : i + 2] != b"BR":
            return False
        end = i + 10 + int.from_bytes(data[i + 2 : i + 4], "little")
        checksum = int.from_bytes(data[end - 2 : end], "little")
        if end > len(data) or sum(data[i : end - 2]) & 0xFFFF != checksum:
            return False
        i = end
    return True


@dataclass
class Ping360Client:
    host: str
    port: int
    profile: SonarProfile = field(default_factory=SonarProfile)
    rejected: Counter[str] = field(default_factory=Counter)
    pings: int = 0
    # Bounds on a poll's work: one answer is outstanding at a time, and the longest device_data
    # (1200 samples) is 1.2 KB, so more, or larger, is a flood and is counted, never parsed.
    max_datagram: int = 4096
    max_datagrams_per_poll: int = 32
    # An unanswered request is sent again this many times before its beam is given up: one lost
    # datagram, or a sonar (or simulator) late by a moment, must not leave a hole in the sweep.
    request_retries: int = 2
    _retries: int = 0
    # The vehicle's time (the pose stamp) of the last answer taken (of the first request, before
    # any), for the sonar-loss failsafe: a sonar never answering is lost, one never asked is not.
    answered_s: float | None = None
    swept_answers: int = 0  # beams answered in the last completed sweep, of ``swept_beams``
    swept_beams: int = 0
    _answers: int = 0
    _sock: socket.socket = field(init=False)
    _peer: tuple[str, int] = field(init=False)
    _parser: PingParser = field(default_factory=PingParser)
    _angles: list[int] = field(init=False)
    _index: int = 0
    _direction: int = 1
    _outstanding: tuple[int, float, Pose] | None = None  # angle, wall time sent, pose
    _last_stamp: float = -math.inf
    _centre: int = 0  # gradians off the bow, of the sweep under way
    _next_centre: int = 0
    _circle: bool = False  # the sweep under way is the whole circle
    _next_circle: bool = False
    swept_centre_rad: float = 0.0  # the centre of the last completed sweep
    swept_circle: bool = False  # whether the last completed sweep was the whole circle

    def __post_init__(self) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        # Bound where the route to the sonar leaves (loopback for a local one), not on every interface.
        self._sock.bind((local_address_for(self.host, self.port), 0))
        self._peer = (socket.gethostbyname(self.host), self.port)
        self._angles = self.profile.angles()

    @property
    def local_port(self) -> int:
        """The UDP port the sonar's answers come to."""
        return int(self._sock.getsockname()[1])

    def poll(self, wall_s: float, pose: Pose | None) -> tuple[list[Ping], bool]:
        """Read answers; send the next request. Returns (pings, a sweep ended)."""
        pings: list[Ping] = []
        swept = False
        for _ in range(self.max_datagrams_per_poll):
            try:
                data, addr = self._sock.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError:
                self.rejected["socket_error"] += 1
                break
            if addr != self._peer:
                self.rejected["foreign_sender"] += 1  # only the configured sonar may give echoes
                continue
            if len(data) > self.max_datagram:
                self.rejected["oversize_datagram"] += 1
                continue
            if not whole_messages(data):
                self.rejected["bad_frame"] += 1
                continue
            for b in data:
                state = self._parser.parse_byte(b)
                if state == PingParser.NEW_MESSAGE:
                    ping = self._answer(self._parser.rx_msg)
                    if ping is not None:
                        pings.append(ping)
                        self._retries = 0
                        self._answers += 1
                        self.answered_s = ping.stamp_s
                        swept |= self._advance()
            errors = self._parser.errors
            if errors:
                self.rejected["bad_frame"] += errors
                self._parser.errors = 0
        if self._outstanding is not None and wall_s - self._outstanding[1] > self.profile.request_timeout_s:
            self.rejected["timeout"] += 1
            self._outstanding = None
            if self._retries < self.request_retries:
                self._retries += 1  # the same beam asked again, with the pose of now
            else:
                self._retries = 0
                self.rejected["beam_lost"] += 1
                swept |= self._advance()
        if self._outstanding is None and pose is not None:
            angle = self._angles[self._index] + self._centre
            try:
                self._sock.sendto(transducer_request(self.profile, angle), (self.host, self.port))
                self._outstanding = (angle, wall_s, pose)
                if self.answered_s is None:
                    self.answered_s = pose.stamp_s
            except OSError:
                self.rejected["send_error"] += 1
        return pings, swept

    def steer(self, offset_rad: float, full_circle: bool = False) -> None:
        """Centre the next sweep ``offset_rad`` off the bow (clockwise), kept short of the stern so
        the sweep's signed angles do not wrap; or make it the whole circle, one turn of the head."""
        if not math.isfinite(offset_rad):
            self.rejected["bad_steer"] += 1
            return
        half = max(abs(a) for a in self.profile.angles())
        limit = GRADIANS // 2 - half - self.profile.step_grad
        grad = round(math.remainder(offset_rad, 2 * math.pi) / (2 * math.pi) * GRADIANS)
        self._next_centre = max(-limit, min(limit, grad))
        self._next_circle = full_circle

    def _advance(self) -> bool:
        self._index += self._direction
        if 0 <= self._index < len(self._angles):
            return False
        self.swept_centre_rad = self._centre * 2 * math.pi / GRADIANS
        self.swept_circle = self._circle
        self.swept_answers, self.swept_beams, self._answers = self._answers, len(self._angles), 0
        self._centre, self._circle = self._next_centre, self._next_circle
        # The next sweep starts where the head is, going back (a sector) or round on (the circle).
        self._angles = self._circle_angles() if self._circle else self.profile.angles()
        if not self._circle:
            self._direction = -self._direction
        # Sector after sector: a step in from the end the last one ended at, which it pinged.
        step_in = 0 if self._circle or self.swept_circle else 1
        self._index = step_in if self._direction > 0 else len(self._angles) - 1 - step_in
        if self._circle:
            self._centre = 0
        return True

    def _circle_angles(self) -> list[int]:
        """One turn from the stern round, signed off the bow (the request sends them modulo 400)."""
        return list(range(-GRADIANS // 2, GRADIANS // 2, self.profile.step_grad))

    def _answer(self, msg: PingMessage) -> Ping | None:
        if msg.message_id != definitions.PING360_DEVICE_DATA:
            self.rejected["unexpected_message"] += 1
            return None
        if self._outstanding is None:
            self.rejected["unrequested"] += 1
            return None
        angle, _, pose = self._outstanding
        if msg.angle != angle % GRADIANS:
            self.rejected["wrong_angle"] += 1
            return None
        data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
        if len(data) != msg.number_of_samples or len(data) != self.profile.samples:
            self.rejected["wrong_length"] += 1
            self._outstanding = None
            return None
        if msg.sample_period != self.profile.sample_period_ticks:
            self.rejected["wrong_sample_period"] += 1
            self._outstanding = None
            return None
        if pose.stamp_s < self._last_stamp or not all(
            math.isfinite(v) for v in (pose.stamp_s, pose.north_m, pose.east_m, pose.heading_rad)
        ):
            self.rejected["bad_pose"] += 1
            self._outstanding = None
            return None
        self._last_stamp = pose.stamp_s
        self._outstanding = None
        self.pings += 1
        return Ping(
            pose.stamp_s,
            angle * 2 * math.pi / GRADIANS,  # the sweep's angles are signed: negative to port
            data.astype(float),
            self.profile.sample_m,
            pose,
        )

    def close(self) -> None:
        self._sock.close()


@dataclass(frozen=True)
class DetectorParams:
    guard_cells: int = 6
    training_cells: int = 24
    threshold_factor: float = 4.0  # over the local mean: Rayleigh speckle gives P_fa ~ exp(-pi/4 x^2)
    min_range_m: float = 2.0
    min_level: float = 45.0
    cluster_range_m: float = 2.5
    min_beams: int = 1  # min_level already keeps speckle out (Rayleigh about 10: P > 45 is 1e-7)


@dataclass(frozen=True)
class Echo:
    ping: Ping
    range_m: float
    strength: float


def cfar(ping: Ping, p: DetectorParams) -> list[Echo]:
    """Cell-averaging CFAR along range; one echo per local maximum above threshold."""
    x = ping.samples
    n = len(x)
    g, t = p.guard_cells, p.training_cells
    csum = np.concatenate([[0.0], np.cumsum(x)])

    def window(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a, b = np.clip(a, 0, n), np.clip(b, 0, n)
        return csum[b] - csum[a], np.maximum(b - a, 0)

    i = np.arange(n)
    s1, c1 = window(i - g - t, i - g)
    s2, c2 = window(i + g + 1, i + g + 1 + t)
    noise = (s1 + s2) / np.maximum(c1 + c2, 1)
    hit = (x > p.threshold_factor * noise) & (x > p.min_level) & ((i + 0.5) * ping.sample_m > p.min_range_m)
    out = []
    k = 0
    while k < n:
        if hit[k]:
            j = k
            while j + 1 < n and hit[j + 1]:
                j += 1
            peak = k + int(np.argmax(x[k : j + 1]))
            out.append(Echo(ping, (peak + 0.5) * ping.sample_m, float(x[peak])))
            k = j + 1
        else:
            k += 1
    return out


@dataclass(frozen=True)
class SonarDetection:
    stamp_s: float
    range_m: float
    bearing_rad: float  # relative to the bow
    strength: float
    pose: Pose
    beams: int


def cluster(echoes: list[Echo], profile: SonarProfile, p: DetectorParams) -> list[SonarDetection]:
    """Join echoes of neighbouring beams at about the same range into one detection each."""
    step = profile.step_grad * 2 * math.pi / GRADIANS
    groups: list[list[Echo]] = []
    for e in sorted(echoes, key=lambda e: (e.ping.angle_rad, e.range_m)):
        for g in groups:
            last = g[-1]
            if (
                abs(e.ping.angle_rad - last.ping.angle_rad) <= 1.5 * step
                and abs(e.range_m - last.range_m) <= p.cluster_range_m
            ):
                g.append(e)
                break
        else:
            groups.append([e])
    out = []
    for g in groups:
        if len(g) < p.min_beams:
            continue
        w = np.array([e.strength for e in g])
        peak = g[int(np.argmax(w))]
        out.append(
            SonarDetection(
                stamp_s=float(np.average([e.ping.stamp_s for e in g], weights=w)),
                range_m=float(np.average([e.range_m for e in g], weights=w)),
                bearing_rad=float(np.average([e.ping.angle_rad for e in g], weights=w)),
                strength=float(w.max()),
                pose=peak.ping.pose,
                beams=len(g),
            )
        )
    return out
