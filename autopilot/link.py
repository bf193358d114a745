"""The MAVLink link at the edge: several endpoints, signing, routing between them, a .tlog, and
stream rates.

Every packet passes the signing check first (``drivers/mavlink_signing.py``; with no key, all pass).
Routing follows ArduPilot's rule, on the endpoints configured to forward only (``[mavlink] forward``):
a message addressed to another system (or broadcast) is forwarded unchanged to the other forwarding
endpoints and peers, so a ground station on one link sees what a companion computer sends on another.
Reboot and shutdown commands, SERIAL_CONTROL, FTP and SETUP_SIGNING are never forwarded. Messages for
us are returned to the vehicle. Our own messages are packed (and signed) once and written to every
endpoint (or only to the peer a reply is for).
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.link_quality import LinkQuality
from drivers.mavlink_framing import make_codec
from drivers.mavlink_port import Endpoint
from drivers.mavlink_signing import Signing
from drivers.mavlink_wire import wire_fault
from drivers.tlog import TlogWriter

log = logging.getLogger(__name__)


NEVER_FORWARDED_MESSAGES = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_SERIAL_CONTROL,
        mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,
        mavlink.MAVLINK_MSG_ID_SETUP_SIGNING,
    }
)
NEVER_FORWARDED_COMMANDS = frozenset({mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN})


def never_forwarded(msg: mavlink.MAVLink_message) -> bool:
    """Messages that could reboot, lock up or re-key another system, or open a shell or files on it."""
    if msg.get_msgId() in NEVER_FORWARDED_MESSAGES:
        return True
    return msg.get_type() in ("COMMAND_LONG", "COMMAND_INT") and int(msg.command) in NEVER_FORWARDED_COMMANDS


@dataclass
class Router:
    endpoints: list[Endpoint]
    system_id: int
    component_id: int
    tlog: TlogWriter | None = None
    signing: Signing = field(default_factory=lambda: Signing(None))
    forwarding: frozenset[str] = frozenset()  # specs of the endpoints that forward
    forwarded: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    quality: LinkQuality = field(default_factory=LinkQuality)  # loss from senders' sequence gaps
    _codec: mavlink.MAVLink = field(init=False)

    def __post_init__(self) -> None:
        self._codec = make_codec(self.system_id, self.component_id)
        self.signing.arm_codec(self._codec)

    def poll(self) -> list[tuple[Any, Any]]:
        """Messages for this vehicle, with the channel each came from; forwards the rest."""
        mine = []
        for ep in self.endpoints:
            for msg, channel in ep.poll():
                raw = msg.get_msgbuf()
                if self.tlog is not None:
                    self.tlog.write(bytes(raw))
                if not self.signing.admit(msg):
                    self.dropped["signing"] += 1
                    continue
                if msg.get_srcSystem() == self.system_id and msg.get_srcComponent() == self.component_id:
                    self.dropped["own_id"] += 1  # a loop, or someone using our identity
                    continue
                source = (msg.get_srcSystem(), msg.get_srcComponent())
                self.quality.heard(source, msg.get_seq(), time.monotonic())
                target = getattr(msg, "target_system", 0)
                # Another system's, or another component of ours (a companion, as component 196).
                other = target != self.system_id or getattr(msg, "target_component", 0) not in (
                    0,
                    self.component_id,
                )
                if other and ep.spec in self.forwarding:
                    if never_forwarded(msg):
                        self.dropped["not_forwarded"] += 1
                    else:
                        self._forward(bytes(raw), channel)
                if target in (0, self.system_id):
                    mine.append((msg, channel))
                else:
                    self.dropped["other_target"] += 1
        return mine

    def corrupted(self) -> int:
        """Frames that arrived damaged on every endpoint: SYS_STATUS ``errors_comm``, held at its top."""
        reasons = ("bad_frame", "truncated", "decode_error")
        return min(0xFFFE, sum(ep.dropped[r] for ep in self.endpoints for r in reasons))

    def _forward(self, raw: bytes, channel: Any) -> None:
        for ep in self.endpoints:
            if ep.spec in self.forwarding:
                ep.write(raw, exclude=channel)
        self.forwarded += 1

    def send(self, msg: mavlink.MAVLink_message, to: Any = None) -> None:
        """Pack with our ids; to every endpoint, or only to channel ``to``."""
        fault = wire_fault(msg)
        if fault is not None:  # refused before pack(), which would fail half-way through the send
            per_type = f"encode_range_{msg.get_type()}"
            if self.dropped[per_type] == 0:
                log.warning("not sending %s: %s", msg.get_type(), fault)  # once per type
            self.dropped["encode_range"] += 1
            self.dropped[per_type] += 1
            return
        self.signing.before_send(self._codec)
        try:
            data = msg.pack(self._codec)
        except Exception as err:  # the last guard: pack() failing is our bug, not a reason to stop
            self.dropped["encode_error"] += 1
            log.warning("cannot pack %s: %s", msg.get_type(), err)
            return
        self.signing.after_send(self._codec)
        self._codec.seq = (self._codec.seq + 1) % 256
        if self.tlog is not None:
            self.tlog.write(data)
        if to is None:
            for ep in self.endpoints:
                ep.write(data)
        else:
            for ep in self.endpoints:
                if ep.spec == to[0]:
                    ep.write_to(data, to[1])

    def close(self) -> None:
        self.signing.close()
        for ep in self.endpoints:
            ep.close()
        if self.tlog is not None:
            self.tlog.close()


MAX_STREAM_HZ = 50.0  # GCS_MAVLINK::handle_request_data_stream caps a stream at 50 Hz
# MAV_DATA_STREAM groups as ArduPilot maps them (GCS_MAVLink's stream tables), for REQUEST_DATA_STREAM.
DATA_STREAMS: dict[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        "SYS_STATUS",
        "BATTERY_STATUS",
        "NAV_CONTROLLER_OUTPUT",
        "MISSION_CURRENT",
        "POSITION_TARGET_LOCAL_NED",
    ),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW",),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        "ESC_TELEMETRY_1_TO_4",
        "ESC_TELEMETRY_5_TO_8",
        "AIS_VESSEL",
        "COLLISION",
    ),
}
DATA_STREAMS[mavlink.MAV_DATA_STREAM_ALL] = tuple(n for g in DATA_STREAMS.values() for n in g)

DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,
    "ATTITUDE": 10.0,
    "LOCAL_POSITION_NED": 5.0,
    "GLOBAL_POSITION_INT": 5.0,
    "VFR_HUD": 4.0,
    "NAV_CONTROLLER_OUTPUT": 2.0,
    "POSITION_TARGET_LOCAL_NED": 4.0,
    "SERVO_OUTPUT_RAW": 2.0,
    "ESC_TELEMETRY_1_TO_4": 2.0,
    "ESC_TELEMETRY_5_TO_8": 2.0,
    "MISSION_CURRENT": 1.0,
    "HOME_POSITION": 0.2,
    "AIS_VESSEL": 1.0,
    "COLLISION": 1.0,
    "NAMED_VALUE_INT": 0.5,  # the signing counters
}


def message_name(msg_id: int) -> str | None:
    cls = mavlink.mavlink_map.get(int(msg_id))
    return None if cls is None else cls.msgname  # type: ignore[no-any-return]


def message_id(name: str) -> int:
    return int(getattr(mavlink, f"MAVLINK_MSG_ID_{name}"))


@dataclass
class StreamScheduler:
    """Per-message intervals; ``due(now)`` gives the names to send now."""

    rates_hz: dict[str, float]
    defaults_hz: dict[str, float] = field(default_factory=dict)
    _next: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.defaults_hz = dict(self.rates_hz)

    def set_rate(self, name: str, rate_hz: float) -> None:
        """The one check of a stream rate whatever asked (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM,
        the companion): capped at ``MAX_STREAM_HZ`` as ArduPilot caps it; a rate that is not a
        number changes nothing."""
        if math.isnan(rate_hz):
            return
        if rate_hz <= 0:
            self.rates_hz.pop(name, None)
        else:
            self.rates_hz[name] = min(rate_hz, MAX_STREAM_HZ)
        self._next.pop(name, None)

    def reset(self, name: str) -> None:
        self.set_rate(name, self.defaults_hz.get(name, 0.0))

    def interval_us(self, name: str) -> int:
        rate = self.rates_hz.get(name, 0.0)
        return -1 if rate <= 0 else round(1e6 / rate)

    def due(self, now_s: float) -> list[str]:
        out = []
        for name, rate in self.rates_hz.items():
            t = self._next.get(name, 0.0)
            if t - now_s > 1.0 / rate:
                t = now_s  # the clock stepped back (a new clock): due now
            if now_s >= t:
                out.append(name)
                # Keep the phase; after a stall of a period or more, once now and on from there.
                nxt = t + 1.0 / rate
                self._next[name] = nxt if nxt > now_s else now_s + 1.0 / rate
        return out
