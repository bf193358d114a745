"""The SITL's DroneCAN nodes: six ESCs and the AHRS, each a dronecan ``Node`` of its own on the one
bus, with node info, NodeStatus, RestartNode, and on the ESCs ``esc_index`` / ``ctl_dir`` over
``param.GetSet``. ESCs set up for dynamic node ids stay anonymous until the allocator answers."""

from __future__ import annotations

import logging
import random
import time
from dataclasses import dataclass, field
from typing import Any

from drivers.canbus import (
    MODE_INITIALIZATION,
    MODE_OPERATIONAL,
    PRIORITY_HIGH,
    PRIORITY_LOW,
    CanNode,
    DroneCANPort,
    Received,
    data_type_id,
    node_info,
)
from drivers.dna import Allocatee, Allocation
from drivers.node_services import Param, ParamTable, serve_restart, stable_unique_id
from sitl.devices import EscNode
from sitl.scenario import Scenario

log = logging.getLogger(__name__)

ALLOCATION_DTID = data_type_id(Allocation)
ESC_NAME = "io.ukwial.sitl.esc"
AHRS_NAME = "io.ukwial.sitl.ahrs"


@dataclass
class EscDevice:
    """One ESC's node: the physical :class:`EscNode` it runs, its parameters and its allocation."""

    esc: EscNode
    unique_id: bytes
    node: CanNode | None = None
    allocatee: Allocatee | None = None
    params: ParamTable = field(init=False)

    def __post_init__(self) -> None:
        self.params = ParamTable(
            [
                Param("esc_index", self.esc.command_index, self.esc.esc_index, 0, 31),
                Param("ctl_dir", int(self.esc.reversed), 0, 0, 1),
            ],
            on_change=self._apply,
        )

    def _apply(self, p: Param) -> None:
        if p.name == "esc_index":
            self.esc.command_index = int(p.value)
        elif p.name == "ctl_dir":
            self.esc.reversed = bool(p.value)


@dataclass
class SitlNodes:
    """All the SITL's nodes behind one listening port."""

    port: DroneCANPort
    scenario: Scenario
    escs: list[EscNode]
    devices: list[EscDevice] = field(default_factory=list)
    ahrs: CanNode = field(init=False)
    rng: random.Random = field(init=False)

    def __post_init__(self) -> None:
        spec = self.scenario.escs
        self.rng = random.Random(self.scenario.sim.seed)
        for esc in self.escs:
            uid = stable_unique_id(spec.serial, "esc", str(esc.esc_index))
            dev = EscDevice(esc, uid)
            self.devices.append(dev)
            if spec.dynamic_node_id:
                self._anonymous(dev)
            else:
                self._online(dev, esc.node_id)
        a = self.scenario.sensors.ahrs
        self.ahrs = self.port.add_node(a.node_id, node_info(AHRS_NAME, stable_unique_id(spec.serial, "ahrs")))
        self.ahrs.mode = MODE_OPERATIONAL
        serve_restart(self.ahrs, lambda: self._restart(self.ahrs))
        self.ahrs._send_node_status()  # a node announces itself at boot, not a second later

    def _anonymous(self, dev: EscDevice) -> None:
        dev.node = self.port.add_node(None, node_info(ESC_NAME, dev.unique_id))
        # No preferred id, as ESCs out of the box: the allocator's table alone makes the id stick.
        dev.allocatee = Allocatee(dev.unique_id, preferred_node_id=0, rng=random.Random(self.rng.random()))

    def _online(self, dev: EscDevice, node_id: int) -> None:
        if dev.node is None:
            dev.node = self.port.add_node(node_id, node_info(ESC_NAME, dev.unique_id))
        else:
            self.port.assign(dev.node, node_id)
        node = dev.node
        node.mode = MODE_OPERATIONAL
        dev.params.serve(node)
        serve_restart(node, lambda: self._restart_esc(dev))
        node._send_node_status()

    def _restart(self, node: CanNode) -> bool:
        node.defer(0.05, node.restart_clock)
        return True

    def _restart_esc(self, dev: EscDevice) -> bool:
        def reboot() -> None:
            esc = dev.esc
            esc.command, esc.error_count, esc.timed_out = 0, 0, True
            assert dev.node is not None
            dev.node.restart_clock()
            if self.scenario.escs.dynamic_node_id:
                self.port.remove_node(dev.node)
                dev.node = None
                self._anonymous(dev)  # a rebooted ESC asks for its id again

        assert dev.node is not None
        dev.node.defer(0.05, reboot)
        return True

    def poll(self, t_s: float, timeout_s: float = 0.0) -> list[Received]:
        """Read the bus: allocations go to the anonymous ESCs, the rest back to the simulator."""
        received = self.port.poll(timeout_s=timeout_s)
        now = time.monotonic()
        for r in received:
            if r.data_type_id == ALLOCATION_DTID:
                for dev in self.devices:
                    if dev.allocatee is not None and dev.node is not None:
                        follow = dev.allocatee.accept(r.payload, r.source_node_id, now)
                        if follow is not None:
                            dev.node.broadcast_anonymous(follow)
        self._step(t_s, now)
        return received

    def _step(self, t_s: float, now: float) -> None:
        stops = self.scenario.escs.stop_at_s
        for dev in self.devices:
            a = dev.allocatee
            if a is not None and dev.node is not None:
                if a.node_id is not None:
                    log.info("ESC %d: dynamic node id %d", dev.esc.esc_index, a.node_id)
                    dev.allocatee = None
                    self._online(dev, a.node_id)
                elif (msg := a.due(now)) is not None:
                    dev.node.broadcast_anonymous(msg)
            if stops and 0 <= stops[dev.esc.esc_index] <= t_s and not dev.esc.stopped:
                log.info("ESC %d stopped at t=%.1f s", dev.esc.esc_index, t_s)
                dev.esc.stopped = True
                if dev.node is not None:
                    self.port.remove_node(dev.node)
            if dev.node is not None and dev.node.node_id:
                dev.node.health = dev.esc.health
                dev.node.mode = MODE_OPERATIONAL if dev.node.node_id else MODE_INITIALIZATION

    def broadcast_status(self, esc: EscNode, status: Any) -> None:
        dev = self.devices[esc.esc_index]
        if dev.node is not None and dev.node.node_id and not esc.stopped:
            dev.node.broadcast(status, priority=PRIORITY_LOW)

    def broadcast_ahrs(self, solution: Any) -> None:
        self.ahrs.broadcast(solution, priority=PRIORITY_HIGH)

    def broadcast_battery(self, info: Any) -> None:
        """BatteryInfo from the AHRS node, standing in for the vehicle's power module."""
        self.ahrs.broadcast(info, priority=PRIORITY_LOW)

    @property
    def esc_node_ids(self) -> list[int | None]:
        return [d.node.node_id if d.node is not None else None for d in self.devices]
