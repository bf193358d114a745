"""DroneCAN messages round-trip through the dronecan library and our port on python-can's virtual bus;
garbage frames are counted and dropped."""

import itertools
import math

import can
import dronecan
import pytest

from drivers.ahrs import AhrsDecodeError, AhrsSample, ahrs_from_dronecan, ahrs_solution
from drivers.canbus import DroneCANPort, data_type_id
from drivers.config import CanSpec
from drivers.thrusters import esc_status_from_dronecan, raw_command
from sitl.devices import node_status

_n = itertools.count()


@pytest.fixture
def pair():
    channel = f"test-dronecan-{next(_n)}"
    a = DroneCANPort(can.Bus(interface="virtual", channel=channel), node_id=10)
    b = DroneCANPort(can.Bus(interface="virtual", channel=channel), node_id=20)
    yield a, b
    a.close()
    b.close()


def test_raw_command_round_trip(pair):
    a, b = pair
    a.broadcast(raw_command([8191, -8191, 100, -1, 0, 20000]))
    (r,) = b.poll()
    assert r.source_node_id == 10
    assert r.data_type_id == 1030 == data_type_id(dronecan.uavcan.equipment.esc.RawCommand)
    assert list(r.payload.cmd) == [8191, -8191, 100, -1, 0, 8191]  # clipped to int14


def test_ahrs_solution_round_trip(pair):
    a, b = pair
    sample = AhrsSample(stamp_s=12.345678, heading_rad=math.radians(-135.0), yaw_rate_radps=0.1234)
    a.broadcast(ahrs_solution(sample))
    (r,) = b.poll()
    got = ahrs_from_dronecan(r.payload)
    assert got.stamp_s == pytest.approx(12.345678, abs=1e-6)
    assert got.heading_rad == pytest.approx(sample.heading_rad, abs=2e-3)  # float16 quaternion
    assert got.yaw_rate_radps == pytest.approx(0.1234, rel=1e-3)


def test_esc_status_and_node_status_round_trip(pair):
    a, b = pair
    a.broadcast(
        dronecan.uavcan.equipment.esc.Status(
            error_count=3,
            voltage=48.0,
            current=2.5,
            temperature=300.0,
            rpm=-1234,
            power_rating_pct=12,
            esc_index=4,
        )
    )
    a.broadcast(node_status(77.9))
    r1, r2 = b.poll()
    s = esc_status_from_dronecan(r1.payload, r1.stamp_s)
    assert (s.esc_index, s.rpm, s.error_count, s.power_rating_pct) == (4, -1234, 3, 12)
    assert s.voltage_v == pytest.approx(48.0) and s.current_a == pytest.approx(2.5)
    assert r2.payload.uptime_sec == 77


def test_transfer_ids_increment_per_type(pair):
    a, b = pair
    for _ in range(40):
        a.broadcast(raw_command([0] * 6))
    assert len(b.poll()) == 40
    assert a.node._next_transfer_ids[1030] == 40 % 32


def test_garbage_frames_are_counted_not_raised(pair):
    a, b = pair
    bus = a.bus
    bus.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
    bus.send(can.Message(arbitration_id=0x0804060A, data=b"", is_extended_id=True))
    bus.send(
        can.Message(arbitration_id=0x0804060A, data=b"\x01\x02\x03\x04\x05\x06\x07\x01", is_extended_id=True)
    )
    # A two-frame transfer with a corrupted CRC.
    frames = dronecan.transport.Transfer(
        payload=raw_command([1, 2, 3, 4, 5, 6]), source_node_id=10, transfer_id=3
    ).to_frames()
    first = bytearray(frames[0].bytes)
    first[0] ^= 0xFF
    bus.send(can.Message(arbitration_id=frames[0].message_id, data=bytes(first), is_extended_id=True))
    bus.send(
        can.Message(arbitration_id=frames[1].message_id, data=bytes(frames[1].bytes), is_extended_id=True)
    )
    # An unknown data type id, single frame.
    bus.send(can.Message(arbitration_id=(8 << 24) | (9999 << 8) | 10, data=b"\x00\xc0", is_extended_id=True))
    assert b.poll() == []
    assert b.dropped["not_dronecan"] == 1
    assert b.dropped["empty_frame"] == 1
    assert b.dropped["orphan_frame"] == 1
    assert b.dropped["bad_transfer"] == 1
    assert b.dropped["unknown_type"] == 1
    # The port still works afterwards.
    a.broadcast(raw_command([5] * 6))
    assert [list(r.payload.cmd) for r in b.poll()] == [[5] * 6]


@pytest.mark.parametrize("q", [[float("nan"), 0, 0, 1], [0, 0, 0, 0], [0, 0, 3, 3]])
def test_bad_ahrs_solution_is_rejected(q):
    msg = dronecan.uavcan.equipment.ahrs.Solution()
    msg.orientation_xyzw = q
    with pytest.raises(AhrsDecodeError):
        ahrs_from_dronecan(msg)


def test_can_spec_rejects_multicast():
    from drivers.errors import ConfigError

    with pytest.raises(ConfigError):
        CanSpec.parse("udp_multicast:239.0.0.1")
    assert str(CanSpec.parse("socketcan:vcan0")) == "socketcan:vcan0"


class _FailingBus(can.BusABC):
    """A bus whose send fails on the frames it is told to (a full queue), recording the rest."""

    def __init__(self, fail_at: set[int]) -> None:
        super().__init__(channel="failing")
        self.fail_at, self.calls, self.sent = fail_at, 0, []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.calls += 1
        if self.calls in self.fail_at:
            raise can.CanOperationError("No buffer space available")
        self.sent.append(msg)

    def _recv_internal(self, timeout: float | None):
        return None, False


def test_a_transfer_with_a_failed_frame_is_abandoned_whole():
    bus = _FailingBus(fail_at={2})
    port = DroneCANPort(bus, node_id=10)
    payload = dronecan.uavcan.equipment.esc.RawCommand(cmd=list(range(100, 2100, 100)))
    frames = len(dronecan.transport.Transfer(payload=payload, source_node_id=10).to_frames())
    assert frames >= 3
    port.broadcast(payload)
    assert len(bus.sent) == 1  # the first frame went out; the second failed; the rest were not sent
    assert port.dropped["tx_error"] == 1 and port.dropped["tx_abandoned"] == frames - 2
    port.broadcast(payload)  # the next transfer goes out whole, and a receiver takes it
    assert len(bus.sent) == 1 + frames
    channel = f"test-dronecan-{next(_n)}"
    a = DroneCANPort(can.Bus(interface="virtual", channel=channel), node_id=10)
    b = DroneCANPort(can.Bus(interface="virtual", channel=channel), node_id=20)
    for msg in bus.sent:
        a.bus.send(msg)
    (r,) = b.poll()
    assert list(r.payload.cmd) == list(range(100, 2100, 100))
    a.close()
    b.close()
    port.close()
