"""DroneCAN over a python-can bus of our own.

``dronecan`` does the DSDL serialisation and transfer framing (:class:`dronecan.transport.Transfer`);
python-can does the bus. dronecan's own python-can driver is not used: it calls
``bus.flush_tx_buffer()`` after each send (not implemented by the socketcan bus) and passes receive
timeouts in milliseconds where python-can expects seconds.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import can
from dronecan.transport import Frame, Transfer

from drivers.config import CanSpec
from drivers.errors import DriverError

log = logging.getLogger(__name__)
# dronecan announces at import that its serial (SLCAN) driver is unavailable; we never use it.
logging.getLogger("dronecan.driver.slcan").setLevel(logging.WARNING)

# DroneCAN priorities: lower is more urgent.
PRIORITY_HIGH = 8
PRIORITY_MEDIUM = 16
PRIORITY_LOW = 24
PRIORITY_LOWEST = 31


def open_bus(spec: CanSpec, *, receive_own_messages: bool = False) -> can.BusABC:
    """Open a python-can bus. ``virtual`` channels are process-wide by python-can's design."""
    try:
        return can.Bus(
            interface=spec.interface, channel=spec.channel, receive_own_messages=receive_own_messages
        )
    except (OSError, can.CanError, ValueError, ImportError) as err:
        raise DriverError(f"cannot open CAN bus {spec}: {err}") from err


def data_type_id(message_type: Any) -> int:
    """The default data type id of a dronecan message type, e.g. 1030 for esc.RawCommand."""
    dtype = getattr(message_type, "_type", message_type)  # an instance, or the type object itself
    return int(dtype.default_dtid)


@dataclass
class Received:
    """One reassembled DroneCAN broadcast."""

    source_node_id: int
    data_type_id: int
    payload: Any
    stamp_s: float


@dataclass
class DroneCANPort:
    """Send and receive DroneCAN broadcasts on a python-can bus, without blocking.

    Frames that are not DroneCAN (standard ids, empty data), transfers that fail the toggle, CRC or
    type checks, and frames of transfers we did not see start are counted in ``dropped`` by reason.
    """

    bus: can.BusABC
    node_id: int
    dropped: Counter[str] = field(default_factory=Counter)
    sent_frames: int = 0
    _transfer_ids: dict[int, int] = field(default_factory=dict)
    _partial: dict[int, list[Frame]] = field(default_factory=dict)

    def broadcast(self, payload: Any, priority: int = PRIORITY_MEDIUM) -> None:
        """Serialise ``payload`` and send it as a broadcast from this node."""
        dtid = data_type_id(payload)
        tid = self._transfer_ids.get(dtid, 0)
        self._transfer_ids[dtid] = (tid + 1) & 0x1F
        transfer = Transfer(
            payload=payload, source_node_id=self.node_id, transfer_id=tid, transfer_priority=priority
        )
        for frame in transfer.to_frames():
            msg = can.Message(arbitration_id=frame.message_id, data=bytes(frame.bytes), is_extended_id=True)
            try:
                self.bus.send(msg)
            except can.CanError as err:
                # A full queue on the bus is a status, not a crash: the next cycle sends afresh.
                self.dropped["tx_error"] += 1
                log.debug("CAN send failed: %s", err)
                return
            self.sent_frames += 1

    def poll(self, timeout_s: float = 0.0, max_frames: int = 10_000) -> list[Received]:
        """Drain the bus. Waits up to ``timeout_s`` for the first frame only, then never blocks."""
        out: list[Received] = []
        wait = timeout_s
        for _ in range(max_frames):
            try:
                msg = self.bus.recv(timeout=wait)
            except can.CanError as err:
                self.dropped["rx_error"] += 1
                log.debug("CAN receive failed: %s", err)
                break
            if msg is None:
                break
            wait = 0.0
            received = self.feed(msg)
            if received is not None:
                out.append(received)
        return out

    def feed(self, msg: can.Message) -> Received | None:
        """Add one CAN frame; return the broadcast it completes, if any."""
        if not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            self.dropped["not_dronecan"] += 1
            return None
        if not msg.data:
            self.dropped["empty_frame"] += 1
            return None
        frame = Frame(message_id=msg.arbitration_id, data=msg.data, ts_monotonic=msg.timestamp)
        tail = frame.bytes[-1]
        start, end = bool(tail & 0x80), bool(tail & 0x40)
        if frame.message_id & 0x80:
            # Service transfers (requests and responses) are not used by these nodes.
            self.dropped["service_frame"] += 1
            return None
        if (frame.message_id & 0x7F) == 0:
            self.dropped["anonymous_frame"] += 1
            return None
        key = frame.message_id
        if start:
            if key in self._partial:
                self.dropped["interrupted_transfer"] += 1
            self._partial[key] = [frame]
        elif key in self._partial:
            self._partial[key].append(frame)
        else:
            self.dropped["orphan_frame"] += 1
            return None
        frames = self._partial[key]
        if len(frames) > 64:
            del self._partial[key]
            self.dropped["oversized_transfer"] += 1
            return None
        if not end:
            return None
        del self._partial[key]
        transfer = Transfer()
        try:
            transfer.from_frames(frames)
        except Exception as err:  # dronecan raises several types on malformed input
            reason = "unknown_type" if "Unrecognised" in str(err) else "bad_transfer"
            self.dropped[reason] += 1
            log.debug("dropped DroneCAN transfer %x: %s", key, err)
            return None
        return Received(
            source_node_id=transfer.source_node_id,
            data_type_id=int(transfer.data_type_id),
            payload=transfer.payload,
            stamp_s=float(msg.timestamp),
        )

    def close(self) -> None:
        self.bus.shutdown()
