"""The autopilot's own DroneCAN node: what it says of itself (node info, NodeStatus health and mode),
what it finds on the bus (dronecan's NodeMonitor, the ESC directory), the dynamic node id allocator
(dronecan's CentralizedServer), and the arming check the thruster map feeds."""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from dronecan.app.node_monitor import NodeMonitor
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import CanSection
from autopilot.thruster_map import layout_problems
from drivers.canbus import (
    HEALTH_ERROR,
    HEALTH_OK,
    HEALTH_WARNING,
    MODE_INITIALIZATION,
    MODE_OPERATIONAL,
    DroneCANPort,
    Received,
    node_info,
)
from drivers.dna import AllocationServer
from drivers.esc_nodes import EscDirectory
from drivers.node_services import serve_restart, stable_unique_id
from drivers.storage import durable_write
from drivers.thrusters import ESC_COUNT, EscStatusError, EscStatusSample, esc_status_from_dronecan

log = logging.getLogger(__name__)


def own_unique_id(name: str, state_dir: Path | None) -> bytes:
    """Ours, stable across restarts: drawn once and kept in STATE_DIR/node_uid (hex); without a state
    directory, derived from the node name and host name."""
    if state_dir is None:
        return stable_unique_id(name, socket.gethostname())
    path = state_dir / "node_uid"
    try:
        uid = bytes.fromhex(path.read_text().strip())
        if len(uid) == 16:
            return uid
        log.warning("%s: not a 16-byte id; drawing a new one", path)
    except FileNotFoundError:
        pass
    except (OSError, ValueError) as err:
        log.warning("%s unreadable (%s); drawing a new one", path, err)
    uid = os.urandom(16)
    durable_write(path, uid.hex() + "\n")
    return uid


@dataclass
class BusNode:
    """Our node on the thruster bus, and the checks the bus gives arming."""

    port: DroneCANPort
    config: CanSection
    state_dir: Path | None
    monitor: NodeMonitor = field(init=False)
    escs: EscDirectory = field(init=False)
    allocator: AllocationServer | None = field(init=False, default=None)
    problems: list[str] = field(default_factory=list)
    restarts: int = 0
    _started_s: float = field(default_factory=time.monotonic)
    _checked_s: float = 0.0

    def __post_init__(self) -> None:
        node = self.port.node
        node.node_info = node_info(
            self.config.node_name, own_unique_id(self.config.node_name, self.state_dir)
        )
        node.mode = MODE_INITIALIZATION
        self.monitor = NodeMonitor(node)
        self.escs = EscDirectory(
            node,
            self.monitor,
            self.config.esc_index_param,
            self.config.esc_direction_param,
            exclude={self.config.ahrs_node_id},
        )
        if self.config.allocator:
            table = str(self.state_dir / "dna.sqlite") if self.state_dir is not None else None
            lo, hi = self.config.allocation_range
            self.allocator = AllocationServer(node, self.monitor, table, (lo, hi), self.port.dropped)
        node._send_node_status()  # announce at start, not a second later

    def esc_status(self, received: Received, into: dict[int, EscStatusSample]) -> str | None:
        """An ``esc.Status`` kept as its ESC's telemetry; else why not: one that is not a number, or
        not from the node that ESC index was found on (another node's word for it)."""
        try:
            s = esc_status_from_dronecan(received.payload, time.monotonic())
        except EscStatusError:
            return "esc_status_invalid"
        found = self.escs.found.get(received.source_node_id)
        if not 0 <= s.esc_index < ESC_COUNT:
            return "esc_index"
        if found is None or found.esc_index != s.esc_index:
            return "esc_status_not_from_that_esc"
        into[s.esc_index] = s
        return None

    def check(self) -> list[str]:
        """What stops the layout being driven now (empty: all six ESCs in place)."""
        if not self.config.esc_check:
            return []
        return layout_problems(self.escs.escs, self.config.expected_direction)

    def arming_block(self, now_s: float | None = None) -> tuple[int, str] | None:
        """None when arming may go ahead; else the MAVLink result and the reason. While the start's
        discovery window is open, or nodes are still answering, a failing check asks to wait."""
        problems = self.check()
        if not problems:
            return None
        now = time.monotonic() if now_s is None else now_s
        waiting = now - self._started_s < self.config.esc_discovery_s or bool(self.escs.pending)
        result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED if waiting else mavlink.MAV_RESULT_DENIED
        more = f" (+{len(problems) - 1})" if len(problems) > 1 else ""
        return result, f"Arm: {problems[0]}{more}"

    def update(self, *, ahrs_ok: bool, control_ok: bool, armed: bool) -> list[str]:
        """Set NodeStatus health and mode (at most 5 times a second); returns the ESC problems new
        since the last call that are worth announcing (armed, or after the discovery window)."""
        now = time.monotonic()
        if now - self._checked_s < 0.2:
            return []
        self._checked_s = now
        node = self.port.node
        problems = self.check()
        new = [p for p in problems if p not in self.problems]
        self.problems = problems
        if not control_ok:
            node.health = HEALTH_ERROR
        elif problems or not ahrs_ok:
            node.health = HEALTH_WARNING
        else:
            node.health = HEALTH_OK
        if node.mode == MODE_INITIALIZATION and ahrs_ok and not problems:
            node.mode = MODE_OPERATIONAL
        return new if armed or now - self._started_s > self.config.esc_discovery_s else []

    def serve_restart(self, armed: Callable[[], bool]) -> None:
        """RestartNode restarts this node (uptime, mode, discovery), never while armed."""

        def restart() -> bool:
            if armed():
                return False
            self.restarts += 1
            node = self.port.node
            node.defer(0.05, self._restarted)
            return True

        serve_restart(self.port.node, restart)

    def _restarted(self) -> None:
        node = self.port.node
        node.restart_clock()
        node.mode = MODE_INITIALIZATION
        self._started_s = time.monotonic()
        self.escs.refresh()
        log.info("DroneCAN node restarted on request")

    def close(self) -> None:
        self.escs.close()
        if self.allocator is not None:
            self.allocator.close()
        self.monitor.close()
