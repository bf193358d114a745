"""SocketCAN error frames (``linux/can/error.h``) read as the controller's state: the error classes
counted, and bus-off, error-passive and warning as states whose changes are reported once each.
python-can delivers these frames (it sets ``CAN_RAW_ERR_FILTER``) but does not decode them, and its
``bus.state`` is the interface's configured mode, not what the controller went through."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from errno import ENETDOWN
from typing import Literal

# Error classes, in the error frame's CAN id.
CLASSES = {
    0x001: "tx_timeout",
    0x002: "lost_arbitration",
    0x004: "controller",
    0x008: "protocol",
    0x010: "transceiver",
    0x020: "no_ack",
    0x040: "bus_off",
    0x080: "bus_error",
    0x100: "restarted",
}
CAN_ERR_CRTL, CAN_ERR_BUSOFF, CAN_ERR_RESTARTED = 0x004, 0x040, 0x100
# Controller problems, in data[1] of a CAN_ERR_CRTL frame.
CRTL_WARNING = 0x04 | 0x08  # RX or TX error counter past the warning level
CRTL_PASSIVE = 0x10 | 0x20  # RX or TX error passive
CRTL_ACTIVE = 0x40  # back to error active

State = Literal["active", "warning", "passive", "bus_off", "down"]  # down: the socket itself fails


@dataclass
class ControllerState:
    """What the error frames have said of the CAN controller."""

    state: State = "active"
    counts: Counter[str] = field(default_factory=Counter)
    returns: int = 0  # times the bus came back from bus-off or down, for its users to resume afresh
    down_since_s: float = 0.0  # monotonic clock, when it went down

    def on_error_frame(self, can_id: int, data: bytes) -> State | None:
        """Count the frame's classes; the controller's new state if this frame changed it."""
        for bit, name in CLASSES.items():
            if can_id & bit:
                self.counts[name] += 1
        crtl = data[1] if len(data) > 1 else 0
        new: State = self.state
        if can_id & CAN_ERR_BUSOFF:
            new = "bus_off"
        elif can_id & CAN_ERR_RESTARTED or (can_id & CAN_ERR_CRTL and crtl & CRTL_ACTIVE):
            new = "active"
        elif can_id & CAN_ERR_CRTL and crtl & CRTL_PASSIVE:
            new = "passive"
        elif can_id & CAN_ERR_CRTL and crtl & CRTL_WARNING and self.state == "active":
            new = "warning"
        return self._become(new)

    def on_receive_error(self, now_s: float) -> State | None:
        """The socket's receive failed (the interface down, ENETDOWN): "down" if that is new."""
        return self._down(now_s)

    def on_send_error(self, errno: int | None, now_s: float) -> State | None:
        """A send failed; ENETDOWN is the interface down. (SocketCAN says ENETDOWN to a receive
        once, then a receive just waits, so the sends are what keep saying it.)"""
        return self._down(now_s) if errno == ENETDOWN else None

    def on_send(self) -> State | None:
        """A frame sent: the interface is up again, error active as after a restart."""
        return self._become("active") if self.state == "down" else None

    def on_receive(self, stamp_s: float) -> State | None:
        """A frame received: a bus that was down is back, unless the frame is older than the moment
        it went down (one queued before then, handed out after the error)."""
        if self.state != "down" or stamp_s <= self.down_since_s:
            return None
        return self._become("active")

    def _down(self, now_s: float) -> State | None:
        if self.state == "down":
            return None
        self.down_since_s = now_s
        return self._become("down")

    def _become(self, new: State) -> State | None:
        if new == self.state:
            return None
        if new == "active" and self.state in ("bus_off", "down"):
            self.returns += 1
        self.state = new
        return new
