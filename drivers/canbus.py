"""DroneCAN over a python-can bus of our own.

``dronecan`` does the DSDL serialisation, the transfer framing and the node (its ``Node``: NodeStatus
publisher, GetNodeInfo server, service requests and responses, handlers, scheduler). python-can does the
bus. dronecan's own python-can driver is not used: it calls ``bus.flush_tx_buffer()`` after each send
(not implemented by the socketcan bus), passes receive timeouts in milliseconds where python-can expects
seconds, and its reassembly raises on malformed frames and keeps every unfinished transfer forever.
:class:`BusDriver` and :class:`CanNode` put a screen in front of it that counts and drops those instead.
"""

from __future__ import annotations

import logging
import random
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import can
import dronecan
from dronecan.driver.common import AbstractDriver, CANFrame
from dronecan.node import Node
from dronecan.transport import Frame, Transfer

from drivers.can_errors import ControllerState
from drivers.config import CanSpec
from drivers.errors import DriverError

log = logging.getLogger(__name__)
# dronecan announces at import that its serial (SLCAN) driver is unavailable; we never use it.
logging.getLogger("dronecan.driver.slcan").setLevel(logging.WARNING)
# dronecan logs every handler it adds, and its NodeMonitor every node info, at INFO.
logging.getLogger("dronecan.node").setLevel(logging.WARNING)
logging.getLogger("dronecan.app.node_monitor").setLevel(logging.WARNING)

# DroneCAN priorities: lower is more urgent.
PRIORITY_HIGH = 8
PRIORITY_MEDIUM = 16
PRIORITY_LOW = 24
PRIORITY_LOWEST = 31

MAX_FRAMES_PER_TRANSFER = 64
MAX_OPEN_TRANSFERS = 256

NodeStatus = dronecan.uavcan.protocol.NodeStatus
HEALTH_OK = 0
HEALTH_WARNING = 1
HEALTH_ERROR = 2
HEALTH_CRITICAL = 3
MODE_OPERATIONAL = 0
MODE_INITIALIZATION = 1
MODE_MAINTENANCE = 2
MODE_OFFLINE = 7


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


# The tail byte of every DroneCAN frame: start and end of transfer, toggle, transfer id.
_START, _END, _TRANSFER_ID = 0x80, 0x40, 0x1F


class BusDriver(AbstractDriver):  # type: ignore[misc]
    """dronecan's driver interface on a python-can bus: never blocks beyond the timeout it is given,
    never raises on a full queue or a frame that is not DroneCAN (both are counted in ``dropped``).
    ``listen=False`` makes a send-only driver for a node that shares another's receiving socket."""

    def __init__(
        self,
        bus: can.BusABC,
        dropped: Counter[str],
        *,
        listen: bool = True,
        controller: ControllerState | None = None,
    ) -> None:
        super().__init__()
        self.bus = bus
        self.dropped = dropped
        self.controller = controller if controller is not None else ControllerState()
        self.listen = listen
        self.sent_frames = 0
        self.budget = 10_000  # frames one receive burst may take before it yields
        self._abandoned: tuple[int, int] | None = None  # (CAN id, transfer id) whose frames to skip

    def receive(self, timeout: float | None = None) -> CANFrame | None:
        if not self.listen or self.budget <= 0:
            return None
        wait = 0.0 if timeout is None else max(0.0, float(timeout))
        while True:
            try:
                msg = self.bus.recv(timeout=wait)
            except can.CanError as err:
                self.dropped["rx_error"] += 1
                if self.controller.on_receive_error(time.monotonic()) is not None:
                    log.warning("CAN receive failing: %s", err)
                # The wait asked for, taken: a socket that fails at once must not spin its caller.
                time.sleep(wait)
                return None
            if msg is None:
                return None
            # The kernel stamps on the wall clock; compared on the monotonic one, a clock step is harmless.
            arrived = msg.timestamp - time.time() + time.monotonic()
            if self.controller.on_receive(arrived) is not None:
                log.warning("CAN frames arriving again")
            wait = 0.0
            self.budget -= 1
            if msg.is_error_frame:
                self.dropped["error_frame"] += 1
                state = self.controller.on_error_frame(msg.arbitration_id, bytes(msg.data))
                if state is not None:  # once per change: a bus in trouble sends these by the thousand
                    log.warning("CAN controller %s (error frames: %s)", state, dict(self.controller.counts))
            elif not msg.is_extended_id or msg.is_remote_frame or msg.is_fd:
                self.dropped["not_dronecan"] += 1
            elif not msg.data or len(msg.data) > 8:
                self.dropped["empty_frame" if not msg.data else "not_dronecan"] += 1
            else:
                # dronecan's monitors compare against time.monotonic(); python-can stamps with the epoch.
                return CANFrame(
                    msg.arbitration_id,
                    bytearray(msg.data),
                    True,
                    ts_monotonic=time.monotonic(),
                    ts_real=msg.timestamp,
                )
            if self.budget <= 0:
                return None

    def send_frame(self, frame: CANFrame) -> None:
        """Queue one frame; once a frame of a multi-frame transfer fails, the rest of that transfer
        is abandoned (counted as ``tx_abandoned``), as libcanard queues a transfer whole or not at
        all: a transfer with a hole costs the bus and fails every receiver's toggle or CRC check."""
        tail = frame.data[-1] if frame.data else 0
        key = (frame.id, tail & _TRANSFER_ID)
        if self._abandoned == key and not tail & _START:
            self.dropped["tx_abandoned"] += 1
            if tail & _END:
                self._abandoned = None
            return
        self._abandoned = None
        msg = can.Message(arbitration_id=frame.id, data=bytes(frame.data), is_extended_id=True)
        try:
            self.bus.send(msg)
        except can.CanError as err:
            # A full queue on the bus is a status, not a crash: the next cycle sends afresh.
            self.dropped["tx_error"] += 1
            log.debug("CAN send failed: %s", err)
            if self.controller.on_send_error(getattr(err, "error_code", None), time.monotonic()):
                log.warning("CAN send failing: %s", err)
            if not tail & _END:
                self._abandoned = key
            return
        self.sent_frames += 1
        if self.controller.on_send() is not None:
            log.warning("CAN frames going out again")

    def close(self) -> None:
        self.bus.shutdown()


class CanNode(Node):  # type: ignore[misc]
    """dronecan's ``Node`` whose receive path counts and drops what would make it raise or grow:
    orphan and interrupted frames, transfers of over 64 frames, more than 256 transfers open at once,
    bad toggles and CRCs, unknown data types. Anonymous frames (dynamic node id requests) pass."""

    def __init__(self, driver: BusDriver, node_id: int | None, **kwargs: Any) -> None:
        super().__init__(driver, node_id=node_id, **kwargs)
        self.dropped = driver.dropped

    def _recv_frame(self, raw_frame: CANFrame) -> None:
        if raw_frame.id & 0x80 and not (raw_frame.id & 0x7F and raw_frame.id >> 8 & 0x7F):
            # A service needs both ends named: dronecan would answer node 0 and fail an assertion.
            self.dropped["anonymous_service"] += 1
            return
        if not raw_frame.id & 0xFF and raw_frame.data and raw_frame.data[-1] & 0xC0 != 0xC0:
            # Anonymous transfers are single-frame: several frames from "node 0" cannot be told apart.
            self.dropped["anonymous_multiframe"] += 1
            return
        frame = Frame(raw_frame.id, raw_frame.data, raw_frame.ts_monotonic, raw_frame.ts_real)
        open_transfers = self._transfer_manager.active_transfers
        key = frame.transfer_key
        if frame.start_of_transfer:
            if key in open_transfers:
                self.dropped["interrupted_transfer"] += 1
            elif len(open_transfers) >= MAX_OPEN_TRANSFERS:
                self.dropped["too_many_open_transfers"] += 1
                oldest = next(iter(open_transfers))
                del open_transfers[oldest]
                del self._transfer_manager.active_transfer_timestamps[oldest]
        elif key not in open_transfers:
            self.dropped["orphan_frame"] += 1
            return
        elif len(open_transfers[key]) >= MAX_FRAMES_PER_TRANSFER:
            del open_transfers[key]
            del self._transfer_manager.active_transfer_timestamps[key]
            self.dropped["oversized_transfer"] += 1
            return
        try:
            super()._recv_frame(raw_frame)
        except Exception as err:  # dronecan raises several types on malformed input
            reason = "unknown_type" if "Unrecognised" in str(err) else "bad_transfer"
            self.dropped[reason] += 1
            log.debug("dropped DroneCAN transfer %x: %s", raw_frame.id, err)

    def add_handler(self, dronecan_type: Any, handler: Any, **kwargs: Any) -> Any:
        """dronecan hands a response sniffer (NodeMonitor's GetNodeInfo) the requests of that type
        too, where it fails on a missing field each time we are asked; sniffers get responses only."""
        if kwargs.get("sniff_response"):
            inner = handler

            def handler(event: Any, **kw: Any) -> Any:
                if event.transfer.request_not_response:
                    return None
                if not _names_decode(event.response):
                    self.dropped["bad_node_name"] += 1  # NodeMonitor decodes it, and would raise
                    return None
                return inner(event, **kw)

        return super().add_handler(dronecan_type, handler, **kwargs)

    def restart_clock(self) -> None:
        """Uptime from zero, as after a reboot (monitors re-read the node info when it goes back)."""
        self.start_time_monotonic = time.monotonic()

    def broadcast_anonymous(self, payload: Any, priority: int = PRIORITY_LOWEST) -> None:
        """An anonymous single-frame broadcast (source node 0), as a node without an id sends its
        dynamic node id requests; the discriminator is random, as the specification asks."""
        transfer = Transfer(
            payload=payload,
            source_node_id=0,
            transfer_id=self._next_transfer_id(("anonymous", data_type_id(payload))),
            transfer_priority=priority,
            discriminator=random.getrandbits(14),
        )
        for frame in transfer.to_frames():
            self._can_driver.send(frame.message_id, frame.bytes, extended=True)


def _names_decode(response: Any) -> bool:
    """A response's ``name`` (GetNodeInfo's, param GetSet's) is UTF-8, as DSDL's string arrays are."""
    name = getattr(response, "name", None)
    if name is None or not hasattr(name, "decode"):
        return True
    try:
        name.decode()
    except UnicodeDecodeError:
        return False
    return True


def node_info(
    name: str, unique_id: bytes, software: tuple[int, int] = (0, 1), hardware: tuple[int, int] = (1, 0)
) -> Any:
    """A ``GetNodeInfo`` response: the node's reverse-domain name, versions and 16-byte unique id."""
    info = dronecan.uavcan.protocol.GetNodeInfo.Response()
    info.name = name.encode()[:80]
    info.software_version.major, info.software_version.minor = software
    info.hardware_version.major, info.hardware_version.minor = hardware
    info.hardware_version.unique_id = list(unique_id[:16].ljust(16, b"\0"))
    return info


@dataclass
class DroneCANPort:
    """Our nodes on one python-can bus, without blocking.

    The port's own node (``node_id``; None for a listener that never transmits) receives every frame;
    the broadcasts among them come back from :meth:`poll`. Further nodes of ours that share the socket
    (the SITL's devices) are added with :meth:`add_node`: service requests addressed to them go to them.
    Frames that are not DroneCAN and transfers that fail the toggle, CRC or type checks are counted in
    ``dropped`` by reason.
    """

    bus: can.BusABC
    node_id: int | None
    info: Any = None
    dropped: Counter[str] = field(default_factory=Counter)
    controller: ControllerState = field(default_factory=ControllerState)  # from the error frames
    node: CanNode = field(init=False)
    members: dict[int, CanNode] = field(default_factory=dict)
    _driver: BusDriver = field(init=False)
    _received: list[Received] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._driver = BusDriver(self.bus, self.dropped, controller=self.controller)
        self.node = CanNode(self._driver, self.node_id, node_info=self.info)
        self.node.add_transfer_hook(self._on_transfer)
        if self.node_id:
            self.members[self.node_id] = self.node

    @property
    def sent_frames(self) -> int:
        return self._driver.sent_frames + sum(
            m.can_driver.sent_frames for m in self.members.values() if m is not self.node
        )

    def add_node(self, node_id: int | None, info: Any = None) -> CanNode:
        """A further node of ours on this bus, sending through it (``None``: anonymous, until it
        is given an id with :meth:`assign`)."""
        member = CanNode(BusDriver(self.bus, self.dropped, listen=False), node_id, node_info=info)
        if node_id:
            self.members[node_id] = member
        return member

    def assign(self, member: CanNode, node_id: int) -> None:
        """An anonymous member got its id (dynamic allocation): route its services from now on."""
        member.node_id = node_id
        self.members[node_id] = member

    def remove_node(self, member: CanNode) -> None:
        for nid, m in list(self.members.items()):
            if m is member:
                del self.members[nid]

    def _on_transfer(self, transfer: Transfer) -> None:
        if transfer.direction != "rx" or transfer.service_not_message:
            return
        self._received.append(
            Received(
                source_node_id=int(transfer.source_node_id),
                data_type_id=int(transfer.data_type_id),
                payload=transfer.payload,
                stamp_s=float(transfer.ts_real or 0.0),  # the kernel's receive time (epoch)
            )
        )

    def broadcast(self, payload: Any, priority: int = PRIORITY_MEDIUM) -> None:
        """Serialise ``payload`` and send it as a broadcast from the port's own node."""
        self.node.broadcast(payload, priority=priority)

    def poll(self, timeout_s: float = 0.0, max_frames: int = 10_000) -> list[Received]:
        """Drain the bus and run every node's timers. Waits up to ``timeout_s`` for the first frame
        only, then never blocks."""
        self._driver.budget = max_frames
        first = self._driver.receive(timeout_s)
        while first is not None:
            self._route(first)
            first = self._driver.receive(0.0)
        for member in {id(m): m for m in (self.node, *self.members.values())}.values():
            member.spin(0)
        out, self._received = self._received, []
        return out

    def _route(self, frame: CANFrame) -> None:
        is_service = bool(frame.id & 0x80)
        dest = (frame.id >> 8) & 0x7F
        if is_service and dest in self.members and self.members[dest] is not self.node:
            self.members[dest]._recv_frame(frame)
        else:
            self.node._recv_frame(frame)

    def close(self) -> None:
        self.bus.shutdown()
