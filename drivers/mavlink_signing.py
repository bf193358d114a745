"""MAVLink 2 message signing, verified in the order the specification needs and pymavlink 2.4.50 lacks.

pymavlink frames, checks CRCs and signs outgoing packets (its codec's ``signing`` with
``sign_outgoing``). Incoming packets are parsed by codecs that hold no key, and judged here, once per
packet, by state that lives beside the codecs and survives their resets:
- the hash first (SHA-256 of key + packet, 6 bytes); a packet that fails it changes nothing;
- then the stream's timestamp: later than the last from that (link, system, component), or for a new
  stream no more than 60 s behind ours; at most 64 streams;
- unsigned packets only for RADIO_STATUS and RADIO (a telemetry radio cannot sign), MAVLink 1 never.
The local timestamp (10 us units since 2015-01-01) follows the wall clock, never goes back, is stored
at least once a minute and starts at max(clock, stored) + 60 s.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.errors import ConfigError
from drivers.storage import durable_write

log = logging.getLogger(__name__)

EPOCH_2015_S = 1420070400
NEW_STREAM_WINDOW = 6_000_000  # 60 s in 10 us units
MAX_STREAMS = 64
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
STORE_EVERY_S = 30.0


def clock_timestamp(now_s: float | None = None) -> int:
    """The signing timestamp of the wall clock: 10 us units since 2015-01-01 00:00 UTC."""
    t = time.time() if now_s is None else now_s
    return max(0, int((t - EPOCH_2015_S) * 100_000))


def load_key(path: str | Path) -> bytes:
    """A 32-byte secret key from a file: 32 raw bytes or 64 hex digits. Never logged."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as err:
        raise ConfigError(f"signing key {p}: {err.strerror or err}") from err
    text = data.strip()
    if len(data) == 32:
        return data
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != 32:
        raise ConfigError(f"signing key {p}: expected 32 raw bytes or 64 hex digits")
    return key


@dataclass
class SigningCounters:
    good: int = 0
    bad: int = 0
    rejected: int = 0
    unsigned: int = 0


@dataclass
class Signing:
    """The link's signing: the key, our timestamp and link id, the streams heard, the counters.
    ``key=None`` is signing off: everything admitted, nothing signed."""

    key: bytes | None
    link_id: int = 0
    store: Path | None = None  # where the timestamp is kept across restarts
    timestamp: int = 0
    streams: OrderedDict[tuple[int, int, int], int] = field(default_factory=OrderedDict)
    counters: SigningCounters = field(default_factory=SigningCounters)
    _stored_at_s: float = 0.0

    def __post_init__(self) -> None:
        if self.key is not None and len(self.key) != 32:
            raise ConfigError("a MAVLink signing key has 32 bytes")
        stored = 0
        if self.store is not None and self.store.exists():
            try:
                stored = int(self.store.read_text().strip())
            except (OSError, ValueError, UnicodeDecodeError) as err:
                log.warning("signing timestamp %s unreadable (%s): starting from the clock", self.store, err)
        self.timestamp = max(clock_timestamp(), stored) + NEW_STREAM_WINDOW
        self._save()

    @property
    def active(self) -> bool:
        return self.key is not None

    def arm_codec(self, codec: mavlink.MAVLink) -> None:
        """Make ``codec`` sign what it packs with our key, link id and timestamp."""
        if self.key is None:
            return
        codec.signing.secret_key = self.key
        codec.signing.link_id = self.link_id
        codec.signing.sign_outgoing = True
        codec.signing.timestamp = self.timestamp

    def before_send(self, codec: mavlink.MAVLink) -> None:
        """Bring the codec's timestamp up to the clock and to every timestamp heard."""
        if self.key is None:
            return
        self.timestamp = max(self.timestamp, codec.signing.timestamp, clock_timestamp())
        codec.signing.timestamp = self.timestamp

    def after_send(self, codec: mavlink.MAVLink) -> None:
        if self.key is None:
            return
        self.timestamp = max(self.timestamp, codec.signing.timestamp)
        if time.monotonic() - self._stored_at_s >= STORE_EVERY_S:
            self._save()

    def _save(self) -> None:
        if self.store is None or self.key is None:
            return
        try:
            durable_write(self.store, f"{self.timestamp}\n")
        except OSError as err:
            log.warning("cannot store the signing timestamp: %s", err)
        self._stored_at_s = time.monotonic()

    def admit(self, msg: mavlink.MAVLink_message) -> bool:
        """Whether an incoming packet may be acted on or forwarded; counts the verdict."""
        if self.key is None:
            return True
        buf = bytes(msg.get_msgbuf())
        msg_id = msg.get_msgId()
        if not buf or buf[0] != mavlink.PROTOCOL_MARKER_V2:
            if msg_id in UNSIGNED_ALLOWED:
                self.counters.unsigned += 1
                return True
            self.counters.rejected += 1  # MAVLink 1 cannot be signed
            return False
        if not buf[2] & mavlink.MAVLINK_IFLAG_SIGNED:
            if msg_id in UNSIGNED_ALLOWED:
                self.counters.unsigned += 1
                return True
            self.counters.rejected += 1
            return False
        if len(buf) < 10 + 2 + 13:
            self.counters.bad += 1
            self.counters.rejected += 1
            return False
        digest = hashlib.sha256(self.key + buf[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, buf[-6:]):
            self.counters.bad += 1
            self.counters.rejected += 1
            return False
        link_id = buf[-13]
        stamp = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        last = self.streams.get(stream)
        if last is not None:
            if stamp <= last:
                self.counters.rejected += 1  # a replay, or a packet out of order
                return False
        elif stamp + NEW_STREAM_WINDOW < self.timestamp or len(self.streams) >= MAX_STREAMS:
            self.counters.rejected += 1
            return False
        self.streams[stream] = stamp
        self.streams.move_to_end(stream)
        self.timestamp = max(self.timestamp, stamp)
        self.counters.good += 1
        return True

    def close(self) -> None:
        self._save()
