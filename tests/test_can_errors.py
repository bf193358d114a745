"""SocketCAN error frames read as the controller's state (``drivers/can_errors.py``), counted by the
port, and reported by the autopilot once per change: bus-off clears the thrusters' health."""

from __future__ import annotations

import time

import can
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from drivers.can_errors import ControllerState
from drivers.canbus import DroneCANPort
from sitl.scenario import Scenario, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop

BUS_OFF = can.Message(arbitration_id=0x040, data=bytes(8), is_error_frame=True)
RESTARTED = can.Message(arbitration_id=0x100, data=bytes(8), is_error_frame=True)
PASSIVE = can.Message(arbitration_id=0x004, data=bytes([0, 0x20, 0, 0, 0, 0, 0, 0]), is_error_frame=True)
NO_ACK = can.Message(arbitration_id=0x020 | 0x080, data=bytes(8), is_error_frame=True)


def _heard(loop: InProcessLoop) -> list[tuple[int, str]]:
    """What the autopilot announces (its STATUSTEXTs), recorded as it goes out."""
    heard: list[tuple[int, str]] = []
    announce = loop.app.core.announce
    loop.app.core.announce = lambda text, severity=mavlink.MAV_SEVERITY_INFO: (
        heard.append((severity, text)),
        announce(text, severity),
    )
    return heard


def test_states_from_the_error_classes_and_the_controller_byte():
    c = ControllerState()
    assert c.on_error_frame(NO_ACK.arbitration_id, NO_ACK.data) is None  # counted, no change
    assert c.on_error_frame(PASSIVE.arbitration_id, PASSIVE.data) == "passive"
    assert c.on_error_frame(PASSIVE.arbitration_id, PASSIVE.data) is None  # said once
    assert c.on_error_frame(BUS_OFF.arbitration_id, BUS_OFF.data) == "bus_off"
    assert c.on_error_frame(RESTARTED.arbitration_id, RESTARTED.data) == "active"
    assert c.counts == {"no_ack": 1, "bus_error": 1, "controller": 2, "bus_off": 1, "restarted": 1}
    # Short or empty data does not raise.
    assert c.on_error_frame(0x004, b"") is None


def test_the_port_counts_error_frames_and_keeps_the_state(tmp_path):
    channel = f"can-errors-{id(tmp_path)}"
    tx = can.Bus(interface="virtual", channel=channel)
    port = DroneCANPort(can.Bus(interface="virtual", channel=channel), node_id=10)
    try:
        for _ in range(1000):
            tx.send(NO_ACK)
        tx.send(BUS_OFF)
        assert port.poll() == []
        assert port.dropped["error_frame"] == 1001 and port.controller.state == "bus_off"
    finally:
        port.close()
        tx.shutdown()


def test_the_autopilot_says_bus_off_once_clears_the_thrusters_health_and_says_it_back(tmp_path):
    scenario = Scenario(
        name="bus-off", track=TrackSpec(points=[[30.0, 0.0]]), sim=SimSpec(duration_s=120, seed=2)
    )
    loop = InProcessLoop(scenario, AutopilotConfig(), state_dir=tmp_path)
    tx = can.Bus(interface="virtual", channel=loop.channel)
    heard = _heard(loop)
    try:
        loop.run_until(3.0)
        assert loop.app._health().escs
        for _ in range(50):
            tx.send(BUS_OFF)
        loop.run_until(3.5)
        assert heard.count((mavlink.MAV_SEVERITY_CRITICAL, "CAN bus off: thrusters unreachable")) == 1
        assert not loop.app._health().escs
        tx.send(RESTARTED)
        loop.run_until(4.0)
        assert (mavlink.MAV_SEVERITY_INFO, "CAN bus back to error active") in heard
        assert loop.app._health().escs
    finally:
        tx.shutdown()
        loop.close()


ENETDOWN_RX = can.CanOperationError("Error receiving: Network is down", 100)
ENETDOWN_TX = can.CanOperationError("Failed to transmit: Network is down", 100)


class _InterfaceDown(can.BusABC):
    """A bus whose socket fails at once on every receive and send (ENETDOWN), until told: the worst
    case for a caller's loop, where SocketCAN itself says ENETDOWN to one receive only."""

    def __init__(self) -> None:
        super().__init__(channel="down")
        self.down = True

    def _recv_internal(self, timeout):
        if self.down:
            raise ENETDOWN_RX
        # Up again: another node's frame (a one-frame transfer from node 20).
        frame = can.Message(
            arbitration_id=(16 << 24) | (341 << 8) | 20,
            data=bytes([0xC0]),
            is_extended_id=True,
            timestamp=time.time(),
        )
        return frame, False

    def send(self, msg, timeout=None):
        if self.down:
            raise ENETDOWN_TX


def test_a_bus_that_is_down_is_said_once_and_the_poll_waits_instead_of_spinning():
    bus = _InterfaceDown()
    port = DroneCANPort(bus, node_id=10)
    try:
        polls, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 0.5:
            port.poll(timeout_s=0.05)
            polls += 1
        # At most one poll per timeout: 10 in 0.5 s, where a failing socket returned at once before.
        assert polls <= 11, polls
        assert port.controller.state == "down" and port.dropped["rx_error"] >= polls
        bus.down = False
        port.poll(timeout_s=0.0)
        assert port.controller.state == "active"
    finally:
        port.close()


def test_down_is_kept_by_the_sends_and_not_undone_by_a_frame_queued_before_it():
    c = ControllerState()
    assert c.on_send_error(105, now_s=100.0) is None  # ENOBUFS, a full queue: not down
    assert c.on_receive_error(now_s=100.0) == "down"
    assert c.on_receive(stamp_s=99.9) is None and c.state == "down"  # queued before the error
    assert c.on_send_error(100, now_s=100.1) is None and c.state == "down"  # said once
    assert c.on_send() == "active"
    assert c.on_send_error(100, now_s=101.0) == "down"  # a send alone says it
    assert c.on_receive(stamp_s=101.5) == "active"
    assert c.returns == 2  # each return from down, for the autopilot to resume afresh


class _Unplugged(can.BusABC):
    """The autopilot's own bus, its interface taken down and up as ``ip link set vcan0 down`` does:
    ENETDOWN to the next receive, which then hands out a frame queued before (as CI saw), then
    receives that find nothing; sends fail with ENETDOWN while down."""

    def __init__(self, inner: can.BusABC) -> None:
        super().__init__(channel="unplugged")
        self.inner, self._down, self.told = inner, False, False
        self.queued: list[can.Message] = []

    @property
    def down(self) -> bool:
        return self._down

    @down.setter
    def down(self, value: bool) -> None:
        self._down, self.told = value, False

    def _recv_internal(self, timeout):
        if self._down:
            if not self.told:
                self.told = True
                msg, _ = self.inner._recv_internal(0.0)
                if msg is not None:
                    self.queued.append(msg)
                raise ENETDOWN_RX
            if self.queued:
                return self.queued.pop(), False
            time.sleep(timeout or 0.0)
            return None, False
        return self.inner._recv_internal(timeout)

    def send(self, msg, timeout=None):
        if self._down:
            raise ENETDOWN_TX
        self.inner.send(msg, timeout)

    def shutdown(self):
        super().shutdown()  # the inner bus is the port's, closed with it


def test_the_autopilot_says_the_bus_is_down_once_clears_the_thrusters_health_and_flies_on_after(tmp_path):
    scenario = Scenario(
        name="down", track=TrackSpec(points=[[30.0, 0.0]]), sim=SimSpec(duration_s=120, seed=2)
    )
    loop = InProcessLoop(scenario, AutopilotConfig(), state_dir=tmp_path)
    driver = loop.app.can_port._driver
    unplugged = _Unplugged(driver.bus)
    driver.bus = unplugged
    heard = _heard(loop)
    try:
        loop.start_auto()
        loop.run_until(5.0)
        assert loop.app._health().escs
        unplugged.down = True
        cycles = loop.app.cycles
        controller = loop.app.core.controller
        controller.i_surge, controller.u_ref = 999.0, 1.5  # wind-up and a reference from before the gap
        loop.run_until(5.5)
        assert heard.count((mavlink.MAV_SEVERITY_CRITICAL, "CAN bus down: thrusters unreachable")) == 1
        assert not loop.app._health().escs and loop.app.cycles == cycles  # no AHRS, no cycle
        at_back: list[tuple[float, float]] = []
        record = loop.app.on_cycle
        loop.app.on_cycle = lambda out: (at_back.append((controller.i_surge, controller.u_ref)), record(out))
        unplugged.down = False
        loop.run_until(8.0)
        assert (mavlink.MAV_SEVERITY_INFO, "CAN bus back to error active") in heard
        assert loop.app.cycles > cycles and loop.app._health().escs
        # The first cycle after resumed from the vehicle's own motion: the stale values are gone.
        surge_i, u_ref = at_back[0]
        assert abs(surge_i) < 20.0 and u_ref < 1.1, at_back[:3]
    finally:
        loop.close()
        unplugged.shutdown()
