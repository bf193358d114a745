"""DroneCAN node conformance on python-can's virtual bus: NodeStatus and GetNodeInfo as dronecan's own
NodeMonitor reads them, RestartNode, param.GetSet, dynamic node id allocation with dronecan's
CentralizedServer, the thruster-map check, and a receive path that counts garbage instead of raising."""

import itertools
import random
import time

import can
import dronecan
import pytest
from dronecan.app.dynamic_node_id import CentralizedServer
from dronecan.app.node_monitor import NodeMonitor

from autopilot.thruster_map import layout_problems
from drivers.canbus import MAX_FRAMES_PER_TRANSFER, DroneCANPort, node_info
from drivers.dna import Allocatee, Allocation
from drivers.esc_nodes import EscFound
from drivers.node_services import (
    RESTART_MAGIC,
    Param,
    ParamTable,
    read_param,
    serve_restart,
    stable_unique_id,
)

_n = itertools.count()


def bus(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel)


@pytest.fixture
def channel():
    return f"test-nodes-{next(_n)}"


def pump(ports, until, wall_s: float = 6.0) -> None:
    end = time.monotonic() + wall_s
    while not until():
        if time.monotonic() > end:
            raise AssertionError("condition not reached on the bus")
        for p in ports:
            p.poll(0.002)


def test_node_monitor_sees_status_and_info(channel):
    device = DroneCANPort(bus(channel), 20, node_info("io.ukwial.test.esc", stable_unique_id("t", "20")))
    device.node.mode = 0
    tool = DroneCANPort(bus(channel), 100)
    monitor = NodeMonitor(tool.node)
    try:
        pump([device, tool], lambda: monitor.exists(20) and monitor.get(20).info is not None)
        entry = monitor.get(20)
        assert bytes(entry.info.name).decode() == "io.ukwial.test.esc"
        assert entry.info.hardware_version.unique_id.to_bytes() == stable_unique_id("t", "20")
        assert entry.status.health == 0 and entry.status.mode == 0
    finally:
        device.close()
        tool.close()


def test_unique_id_is_stable():
    assert stable_unique_id("a", "1") == stable_unique_id("a", "1") != stable_unique_id("a", "2")
    assert len(stable_unique_id("x")) == 16


def test_param_getset_and_restart(channel):
    device = DroneCANPort(bus(channel), 21)
    table = ParamTable([Param("esc_index", 1, 1, 0, 31), Param("ctl_dir", 0, 0, 0, 1)])
    table.serve(device.node)
    restarted = []
    serve_restart(device.node, lambda: restarted.append(1) or True)
    tool = DroneCANPort(bus(channel), 100)
    answers = []
    try:
        read_param(tool.node, 21, "esc_index", answers.append)
        read_param(tool.node, 21, "no_such", answers.append)
        pump([device, tool], lambda: len(answers) == 2)
        assert (answers[0].value, answers[0].answered) == (1, True)
        assert answers[1].value is None and answers[1].answered

        got = []
        GetSet = dronecan.uavcan.protocol.param.GetSet
        req = GetSet.Request(name=b"esc_index", value=dronecan.uavcan.protocol.param.Value(integer_value=4))
        tool.node.request(req, 21, got.append)
        bad = GetSet.Request(name=b"ctl_dir", value=dronecan.uavcan.protocol.param.Value(integer_value=7))
        tool.node.request(bad, 21, got.append)
        pump([device, tool], lambda: len(got) == 2)
        assert table.get("esc_index").value == 4 and got[0].response.value.integer_value == 4
        assert table.get("ctl_dir").value == 0 and table.rejected == 1  # out of bounds: kept

        replies = []
        Restart = dronecan.uavcan.protocol.RestartNode
        tool.node.request(Restart.Request(magic_number=123), 21, replies.append)
        pump([device, tool], lambda: len(replies) == 1)
        tool.node.request(Restart.Request(magic_number=RESTART_MAGIC), 21, replies.append)
        pump([device, tool], lambda: len(replies) == 2)
        assert [r.response.ok for r in replies] == [False, True] and restarted == [1]
    finally:
        device.close()
        tool.close()


def test_allocatee_state_machine():
    uid = bytes(range(16))
    a = Allocatee(uid, preferred_node_id=20, rng=random.Random(1))
    first = None
    t = 0.0
    while first is None:
        first = a.due(t)
        t += 0.1
    assert first.first_part_of_unique_id and bytes(first.unique_id) == uid[:6]
    echo = Allocation(node_id=0)
    echo.unique_id = list(uid[:6])
    second = a.accept(echo, 10, t)
    assert not second.first_part_of_unique_id and bytes(second.unique_id) == uid[6:12]
    echo.unique_id = list(uid[:12])
    third = a.accept(echo, 10, t)
    assert bytes(third.unique_id) == uid[12:] and third.node_id == 20
    assert a.accept(echo, 0, t) is None  # another allocatee's request is not an answer
    final = Allocation(node_id=23)
    final.unique_id = list(uid)
    assert a.accept(final, 10, t) is None and a.node_id == 23
    other = Allocatee(bytes(16 * [7]))
    other._confirmed = 6
    other.accept(final, 10, t)  # someone else's answer
    assert other._confirmed == 0 and other.node_id is None


def allocate(channel, table_path, uid, preferred):
    server_port = DroneCANPort(
        bus(channel), 10, node_info("io.ukwial.test.autopilot", stable_unique_id("ap"))
    )
    monitor = NodeMonitor(server_port.node)
    server = CentralizedServer(server_port.node, monitor, str(table_path), (20, 125))
    devices = DroneCANPort(bus(channel), None)
    member = devices.add_node(None, node_info("io.ukwial.test.esc", uid))
    a = Allocatee(uid, preferred_node_id=preferred, rng=random.Random(2))
    try:
        end = time.monotonic() + 10.0
        while a.node_id is None:
            assert time.monotonic() < end, "no id allocated"
            server_port.poll(0.002)
            for r in devices.poll(0.002):
                if r.data_type_id == 1 and (
                    follow := a.accept(r.payload, r.source_node_id, time.monotonic())
                ):
                    member.broadcast_anonymous(follow)
            if (msg := a.due(time.monotonic())) is not None:
                member.broadcast_anonymous(msg)
        return a.node_id
    finally:
        server.close()
        monitor.close()
        server_port.close()
        devices.close()


def test_dynamic_node_id_allocation_is_persisted(channel, tmp_path):
    table = tmp_path / "dna.sqlite"
    uid = stable_unique_id("esc", "3")
    assert allocate(channel, table, uid, preferred=23) == 23
    # A restart of both sides: the same unique id gets the same id, whatever it now asks for.
    assert allocate(channel + "b", table, uid, preferred=0) == 23
    assert allocate(channel + "c", table, stable_unique_id("esc", "4"), preferred=23) == 24


def test_layout_problems():
    ok = [EscFound(20 + i, "esc", i, 0) for i in range(6)]
    assert layout_problems(ok, (0,) * 6) == []
    swapped = [*ok[:2], EscFound(22, "esc", 3, 0), *ok[3:]]
    assert layout_problems(swapped, (0,) * 6) == ["ESC 2 missing", "ESC 3 on nodes 22,23"]
    assert layout_problems([*ok[:5], EscFound(25, "esc", 9, 0)], (0,) * 6) == [
        "ESC node 25 index 9 not in 0-5",
        "ESC 5 missing",
    ]
    assert layout_problems(ok, (0, 0, 1, 0, 0, 0)) == ["ESC 2 (node 22) ctl_dir 0"]
    assert layout_problems([EscFound(20 + i, "esc", i, None) for i in range(6)], (1,) * 6) == []


def test_receive_path_counts_what_dronecan_would_raise_on(channel):
    rx = DroneCANPort(bus(channel), 10)
    tx = bus(channel)
    try:
        frames = dronecan.transport.Transfer(
            payload=dronecan.uavcan.equipment.esc.RawCommand(cmd=[1] * 6), source_node_id=20, transfer_id=1
        ).to_frames()
        first = frames[0]
        for _ in range(2):  # the same start twice: the first is interrupted
            tx.send(
                can.Message(arbitration_id=first.message_id, data=bytes(first.bytes), is_extended_id=True)
            )
        middle = bytearray(first.bytes)
        middle[-1] = (middle[-1] & 0x3F) ^ 0x20  # not a start, toggled
        for _ in range(MAX_FRAMES_PER_TRANSFER + 2):
            tx.send(can.Message(arbitration_id=first.message_id, data=bytes(middle), is_extended_id=True))
            middle[-1] ^= 0x20
        for tid in range(300):  # a flood of starts that never end
            data = bytes([0, 0, 0x80 | (tid & 0x1F)])
            tx.send(
                can.Message(
                    arbitration_id=(20 << 24) | ((tid // 32 + 100) << 8) | 21, data=data, is_extended_id=True
                )
            )
        tx.send(can.Message(arbitration_id=0x1E, data=b"\x01", is_extended_id=True, is_remote_frame=True))
        assert rx.poll() == []
        assert rx.dropped["interrupted_transfer"] == 1
        assert rx.dropped["oversized_transfer"] == 1
        assert rx.dropped["too_many_open_transfers"] >= 1
        assert len(rx.node._transfer_manager.active_transfers) <= 256
        assert rx.dropped["not_dronecan"] == 1
        tx.send(
            can.Message(arbitration_id=frames[0].message_id, data=bytes(frames[0].bytes), is_extended_id=True)
        )
        for f in frames[1:]:
            tx.send(can.Message(arbitration_id=f.message_id, data=bytes(f.bytes), is_extended_id=True))
        (r,) = rx.poll()
        assert list(r.payload.cmd) == [1] * 6
    finally:
        rx.close()
        tx.shutdown()


def test_a_node_with_a_monitor_answers_node_info_without_a_handler_error(channel, caplog):
    node = DroneCANPort(bus(channel), 10, node_info("io.ukwial.test.autopilot", stable_unique_id("ap")))
    monitor = NodeMonitor(node.node)  # its GetNodeInfo sniffer used to be handed our own requests
    tool = DroneCANPort(bus(channel), 100)
    answers = []
    try:
        tool.node.request(dronecan.uavcan.protocol.GetNodeInfo.Request(), 10, answers.append)
        pump([node, tool], lambda: len(answers) == 1)
        assert bytes(answers[0].response.name).decode() == "io.ukwial.test.autopilot"
        assert not [r for r in caplog.records if r.levelname == "ERROR"], caplog.text
    finally:
        monitor.close()
        node.close()
        tool.close()


def test_a_service_request_from_node_0_is_dropped_not_answered(channel, caplog):
    """Found by the fuzz campaign: dronecan answered a GetNodeInfo request from the anonymous node 0
    and failed its own assertion (``1 <= dest_node_id``), logged as a handler error each time."""
    node = DroneCANPort(bus(channel), 10, node_info("io.ukwial.test.autopilot", stable_unique_id("ap")))
    tx = bus(channel)
    try:
        request = dronecan.transport.Transfer(
            payload=dronecan.uavcan.protocol.GetNodeInfo.Request(),
            source_node_id=0,
            dest_node_id=10,
            service_not_message=True,
            request_not_response=True,
        )
        can_id = 16 << 24 | request.data_type_id << 16 | 1 << 15 | 10 << 8 | 0x80  # source 0
        tx.send(can.Message(arbitration_id=can_id, data=bytes([0xC0]), is_extended_id=True))
        pump([node], lambda: node.dropped["anonymous_service"] == 1)
        assert not [r for r in caplog.records if r.levelname == "ERROR"], caplog.text
    finally:
        node.close()
        tx.shutdown()


def test_a_node_name_that_is_not_utf8_is_counted_not_a_monitor_error(channel, caplog):
    """Found by the fuzz campaign: NodeMonitor decodes a GetNodeInfo response's name and raised on
    bytes that are not UTF-8; the screen drops such a response before the monitor sees it."""
    node = DroneCANPort(bus(channel), 10, node_info("io.ukwial.test.autopilot", stable_unique_id("ap")))
    monitor = NodeMonitor(node.node)
    liar = DroneCANPort(bus(channel), 42)
    info = node_info("ok", stable_unique_id("liar"))
    info.name = b"\xff\xfe not utf-8"
    try:
        liar.node.respond(info, 55, 0, 16)  # an answer to node 55: the monitor sniffs it
        pump([node, liar], lambda: node.dropped["bad_node_name"] >= 1)
        assert not [r for r in caplog.records if r.levelname == "ERROR"], caplog.text
    finally:
        monitor.close()
        liar.close()
        node.close()


def test_an_anonymous_transfer_of_several_frames_is_dropped(channel):
    """Found by the coverage-guided fuzz job: anonymous transfers are single-frame in DroneCAN, but
    dronecan reassembled a multi-frame one, and the allocator echoed its 17-byte unique id and raised."""
    node = DroneCANPort(bus(channel), 10)
    tx = bus(channel)
    try:
        can_id = 16 << 24 | 1 << 8  # Allocation (1), anonymous
        tx.send(can.Message(arbitration_id=can_id, data=bytes([0x64, 0xA3, 1, 2, 3, 4, 5, 0x80])))
        tx.send(can.Message(arbitration_id=can_id, data=bytes([6, 7, 8, 0x60])))
        pump([node], lambda: node.dropped["anonymous_multiframe"] == 2)
        single = bytes([0x01, 1, 2, 3, 4, 5, 0xC0])  # a first-stage request, one frame: passes
        tx.send(can.Message(arbitration_id=can_id, data=single))
        pump([node], lambda: node.dropped.total() == 2 or bool(node.poll()))
        assert node.dropped["anonymous_multiframe"] == 2
    finally:
        node.close()
        tx.shutdown()


def test_the_allocator_drops_overlong_requests_and_other_allocators(channel, caplog):
    from types import SimpleNamespace

    from drivers.dna import AllocationServer

    node = DroneCANPort(bus(channel), 10, node_info("io.ukwial.test.autopilot", stable_unique_id("ap")))
    monitor = NodeMonitor(node.node)
    server = AllocationServer(node.node, monitor, None, (20, 125), node.dropped)
    try:
        overlong = Allocation(first_part_of_unique_id=True, unique_id=list(range(7)))
        server._on_allocation_message(
            SimpleNamespace(transfer=SimpleNamespace(source_node_id=0), message=overlong)
        )
        assert node.dropped["allocation_overlong"] == 1
        request = Allocation(first_part_of_unique_id=True, unique_id=list(range(6)))
        for _ in range(3):
            event = SimpleNamespace(transfer=SimpleNamespace(source_node_id=55), message=request)
            server._on_allocation_message(event)
        assert node.dropped["allocation_from_a_node"] == 3
        assert len([r for r in caplog.records if "another DNA allocator" in r.getMessage()]) == 1
    finally:
        server.close()
        monitor.close()
        node.close()
