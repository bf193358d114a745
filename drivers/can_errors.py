"""SocketCAN error frames (``linux/can/error.h``) read as the controller's state: the error classes
counted, and bus-off, error-passive and warning as states whose changes are reported once each.
python-can delivers these frames (it sets ``CAN_RAW_ERR_FILTER``) but does not decode them, and its
``bus.state`` is the interface's configured mode, not what the controller went through."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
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

    def on_receive_error(self) -> State | None:
        """The socket's receive failed (the interface down, ENETDOWN): "down" if that is new."""
        return self._become("down")

    def on_receive(self) -> State | None:
        """A frame received: a bus that was down is back, error active as after a restart. (SocketCAN
        reports ENETDOWN once, then a receive just waits, so only a frame proves the bus is up.)"""
        return self._become("active") if self.state == "down" else None

    def _become(self, new: State) -> State | None:
        if new == self.state:
            return None
        self.state = new
        return new
