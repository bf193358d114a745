"""Dynamic node id allocation, the allocatee's side (``uavcan.protocol.dynamic_node_id.Allocation``).

A node without an id broadcasts its 16-byte unique id anonymously in three parts (6, 6 and 4 bytes):
the first every 600-1000 ms, each further part when the allocator has echoed the ones before; the
allocator's final echo carries the id. dronecan has the allocator (``CentralizedServer``) but no
allocatee, so this is that, as a pure state machine fed with the allocator's messages and the clock.
"""

from __future__ import annotations

import logging
import random
from dataclasses import dataclass, field
from typing import Any

import dronecan
from dronecan.app.dynamic_node_id import CentralizedServer

log = logging.getLogger(__name__)

Allocation = dronecan.uavcan.protocol.dynamic_node_id.Allocation
_A = Allocation()
MIN_REQUEST_PERIOD_S = _A.MIN_REQUEST_PERIOD_MS / 1000
MAX_REQUEST_PERIOD_S = _A.MAX_REQUEST_PERIOD_MS / 1000
FOLLOWUP_TIMEOUT_S = _A.FOLLOWUP_TIMEOUT_MS / 1000
PART_BYTES = _A.MAX_LENGTH_OF_UNIQUE_ID_IN_REQUEST  # 6


@dataclass
class Allocatee:
    """One node's request for an id. ``due`` gives the next anonymous request to send, ``accept``
    reads an allocator's message; ``node_id`` is set once the allocator has answered in full."""

    unique_id: bytes
    preferred_node_id: int = 0
    node_id: int | None = None
    rng: random.Random = field(default_factory=random.Random)
    _confirmed: int = 0  # bytes of our unique id the allocator has echoed
    _next_s: float | None = None
    _followup_by_s: float = 0.0

    def __post_init__(self) -> None:
        if len(self.unique_id) != 16:
            raise ValueError("a DroneCAN unique id has 16 bytes")

    def _request(self, now_s: float) -> Any:
        first = self._confirmed == 0
        part = self.unique_id[self._confirmed : self._confirmed + PART_BYTES]
        msg = Allocation(node_id=self.preferred_node_id, first_part_of_unique_id=first)
        msg.unique_id = list(part)
        self._followup_by_s = now_s + FOLLOWUP_TIMEOUT_S
        return msg

    def due(self, now_s: float) -> Any | None:
        """The request to broadcast now, if one is due."""
        if self.node_id is not None:
            return None
        if self._confirmed and now_s > self._followup_by_s:
            self._confirmed = 0  # the allocator went quiet mid-way: start over
        if self._next_s is None:
            self._next_s = now_s + self.rng.uniform(0.0, MAX_REQUEST_PERIOD_S)
        if now_s < self._next_s:
            return None
        self._next_s = now_s + self.rng.uniform(MIN_REQUEST_PERIOD_S, MAX_REQUEST_PERIOD_S)
        return self._request(now_s)

    def accept(self, msg: Any, source_node_id: int, now_s: float) -> Any | None:
        """An Allocation heard on the bus; returns the follow-up request to send at once, if any."""
        if self.node_id is not None or source_node_id == 0:
            return None  # another allocatee's request
        echoed = bytes(msg.unique_id)
        if not echoed or not self.unique_id.startswith(echoed):
            self._confirmed = 0  # an answer to someone else: our next request starts over
            return None
        if len(echoed) == len(self.unique_id):
            if 1 <= int(msg.node_id) <= 125:
                self.node_id = int(msg.node_id)
            return None
        self._confirmed = len(echoed)
        return self._request(now_s)


class AllocationServer(CentralizedServer):  # type: ignore[misc]
    """dronecan's allocator behind a screen for what its handler does not check (its "TODO: request
    validation"): an anonymous request of more than 6 bytes of unique id (the DSDL's limit; decoded
    with tail-array optimisation it can carry more than the array's 16, and the echo then raised),
    and requests from nodes with an id, which it logs as a warning each; both counted in ``dropped``."""

    def __init__(self, node: Any, monitor: Any, table: str | None, id_range: tuple[int, int], dropped: Any):
        self.dropped = dropped
        self._said_other_allocator = False
        super().__init__(node, monitor, table, id_range)

    def _on_allocation_message(self, e: Any) -> None:
        if e.transfer.source_node_id != 0:
            self.dropped["allocation_from_a_node"] += 1  # another allocator: a configuration error
            if not self._said_other_allocator:
                self._said_other_allocator = True
                log.warning("another DNA allocator on the bus: node %d", e.transfer.source_node_id)
            return
        if len(e.message.unique_id) > PART_BYTES:
            self.dropped["allocation_overlong"] += 1
            return
        super()._on_allocation_message(e)
