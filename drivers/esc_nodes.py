"""Finding the ESC nodes on the bus: every node dronecan's ``NodeMonitor`` discovers (node info read)
is asked for its ``esc_index`` and direction parameters over ``param.GetSet``; a node without an
``esc_index`` is not an ESC. Re-asked when a node restarts, forgotten when it goes offline."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from dronecan.app.node_monitor import NodeMonitor

from drivers.node_services import ParamRead, read_param

log = logging.getLogger(__name__)

MAX_TRIES = 3


@dataclass(frozen=True)
class EscFound:
    """One ESC node as it answered: its node id, name and the two parameters that place it."""

    node_id: int
    name: str
    esc_index: int
    direction: int | None  # None: the node has no direction parameter


@dataclass
class EscDirectory:
    """The ESCs found so far, the nodes still being asked, and those that are not ESCs."""

    node: Any
    monitor: NodeMonitor
    index_param: str = "esc_index"
    direction_param: str = "ctl_dir"
    exclude: set[int] = field(default_factory=set)
    found: dict[int, EscFound] = field(default_factory=dict)
    not_escs: set[int] = field(default_factory=set)
    pending: dict[int, int] = field(default_factory=dict)  # node id -> tries so far
    _names: dict[int, str] = field(default_factory=dict)
    _index: dict[int, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._handle = self.monitor.add_update_handler(self._on_event)

    def _on_event(self, event: Any) -> None:
        nid = int(event.entry.node_id)
        if nid in self.exclude or nid == self.node.node_id:
            return
        if event.event_id == event.EVENT_ID_OFFLINE:
            self._forget(nid)
            log.info("node %d offline", nid)
        elif event.event_id == event.EVENT_ID_INFO_UPDATE and event.entry.info is not None:
            self._forget(nid)
            self._names[nid] = bytes(event.entry.info.name).decode(errors="replace")
            self._ask(nid)

    def _forget(self, nid: int) -> None:
        self.found.pop(nid, None)
        self.not_escs.discard(nid)
        self.pending.pop(nid, None)
        self._index.pop(nid, None)

    def _ask(self, nid: int) -> None:
        self.pending[nid] = self.pending.get(nid, 0) + 1
        read_param(self.node, nid, self.index_param, self._on_index)

    def _on_index(self, r: ParamRead) -> None:
        if r.node_id not in self.pending:
            return  # forgotten meanwhile
        if not r.answered:
            if self.pending[r.node_id] < MAX_TRIES:
                self._ask(r.node_id)
            else:
                del self.pending[r.node_id]
                self.not_escs.add(r.node_id)
            return
        if not isinstance(r.value, int) or isinstance(r.value, bool):
            del self.pending[r.node_id]
            self.not_escs.add(r.node_id)
            return
        self._index[r.node_id] = r.value
        read_param(self.node, r.node_id, self.direction_param, self._on_direction)

    def _on_direction(self, r: ParamRead) -> None:
        if r.node_id not in self.pending or r.node_id not in self._index:
            return
        direction = r.value if isinstance(r.value, int) and not isinstance(r.value, bool) else None
        if isinstance(r.value, bool):
            direction = int(r.value)
        del self.pending[r.node_id]
        self.found[r.node_id] = EscFound(
            r.node_id, self._names.get(r.node_id, ""), self._index[r.node_id], direction
        )
        log.info("ESC node %d: index %d, direction %s", r.node_id, self._index[r.node_id], direction)

    def refresh(self) -> None:
        """Ask every known node again (after our own restart)."""
        for nid in list(self._names):
            self._forget(nid)
            self._ask(nid)

    @property
    def escs(self) -> list[EscFound]:
        return list(self.found.values())

    def close(self) -> None:
        self._handle.try_remove()
