"""The autopilot's DroneCAN node beside the SITL's in one process (python-can's virtual bus): every
node seen by dronecan's NodeMonitor with its info, health that follows an ESC going silent, the ESCs'
ids from the autopilot's allocator (the same after a restart), and arming refused for a wrong index."""

import dataclasses
import math
import time

import can
import pytest
from dronecan.app.node_monitor import NodeMonitor
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.commands import command_long
from autopilot.config import AutopilotConfig
from drivers.canbus import DroneCANPort
from sitl.scenario import EscSpec, Scenario, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop


def scenario(**escs) -> Scenario:
    return Scenario(
        name="nodes",
        track=TrackSpec(points=[(30.0, 0.0)]),
        sim=SimSpec(duration_s=120, seed=3),
        escs=EscSpec(**escs),
    )


def config(**can) -> AutopilotConfig:
    c = AutopilotConfig()
    return dataclasses.replace(c, can=dataclasses.replace(c.can, **can))


def run_wall(loop: InProcessLoop, tool: DroneCANPort | None, wall_s: float, until=lambda: False) -> None:
    end = time.monotonic() + wall_s
    while time.monotonic() < end and not until():
        loop.tick()
        if tool is not None:
            tool.poll(0.0)
        time.sleep(0.004)


def test_every_node_seen_with_info_and_health_follows_a_stopped_esc():
    # ESC 2 stops at 12 s simulated: the lockstep loop runs several times faster than the wall clock
    # the monitor's GetNodeInfo round trips take, and at 4 s a loaded machine saw it stop first.
    loop = InProcessLoop(scenario(stop_at_s=[-1, -1, 12.0, -1, -1, -1]), AutopilotConfig())
    tool = DroneCANPort(can.Bus(interface="virtual", channel=loop.channel), 100)
    monitor = NodeMonitor(tool.node)
    try:
        loop.start_auto()
        everyone = {10, 20, 21, 22, 23, 24, 25, 30}

        def all_known() -> bool:
            ids = set(monitor.get_all_node_id())
            return everyone <= ids and all(monitor.get(n).info is not None for n in everyone)

        run_wall(loop, tool, 8.0, all_known)
        assert all_known(), sorted(monitor.get_all_node_id())
        names = {n: bytes(monitor.get(n).info.name).decode() for n in everyone}
        assert names[10] == "io.ukwial.autopilot"
        assert {names[n] for n in range(20, 26)} == {"io.ukwial.sitl.esc"}
        assert names[30] == "io.ukwial.sitl.ahrs"
        assert monitor.get(10).info.software_version.major == 0
        assert monitor.get(10).info.hardware_version.unique_id.to_bytes() != bytes(16)
        assert loop.runner.sim.t_s < 12.0
        assert monitor.get(10).status.health == 0 and monitor.get(10).status.mode == 0
        # ESC 2 goes silent at 12 s of simulated time: the autopilot sees it offline after 3 s.
        run_wall(loop, tool, 10.0, lambda: monitor.exists(10) and monitor.get(10).status.health != 0)
        assert monitor.get(10).status.health == 1  # WARNING
        assert loop.app.bus.problems == ["ESC 2 missing"]
        assert not monitor.exists(22)
    finally:
        monitor.close()
        tool.close()
        loop.close()


def test_escs_get_dynamic_ids_from_the_autopilot_the_same_after_restart(tmp_path):
    ids = []
    for _ in range(2):
        loop = InProcessLoop(
            scenario(dynamic_node_id=True), AutopilotConfig(), state_dir=tmp_path, find_escs=False
        )
        try:
            loop.wait_for_escs(wall_s=30.0)
            ids.append(loop.runner.nodes.esc_node_ids)
            assert sorted(e.esc_index for e in loop.app.bus.escs.escs) == list(range(6))
            loop.start_auto()
            loop.run_until(loop.runner.sim.t_s + 20.0)
            assert loop.truth[-1]["own"]["u_mps"] > 0.3
        finally:
            loop.close()
    assert ids[0] == ids[1]
    assert all(i is not None and 20 <= i <= 125 for i in ids[0])
    assert (tmp_path / "dna.sqlite").exists()


@pytest.mark.parametrize(
    ("escs", "reason"),
    [
        ({"index": [0, 1, 3, 3, 4, 5]}, "Arm: ESC 2 missing (+1)"),
        ({"direction": [0, 0, 0, 1, 0, 0]}, "Arm: ESC 3 (node 23) ctl_dir 1"),
    ],
)
def test_arming_refused_when_the_escs_do_not_match_the_layout(escs, reason):
    loop = InProcessLoop(scenario(**escs), config(esc_discovery_s=0.0), find_escs=False)
    try:
        d = loop.app.bus.escs
        run_wall(loop, None, 10.0, lambda: len(d.found) == 6 and not d.pending)
        loop.run_until(loop.runner.sim.t_s + 1.0)
        loop.app.core.take_events()
        ack = loop.send(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))[0]
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert (mavlink.MAV_SEVERITY_WARNING, reason) in loop.app.core.take_events()
        assert not loop.app.core.armed
    finally:
        loop.close()


def test_restart_node_on_the_autopilot_is_refused_while_armed():
    import dronecan

    from drivers.node_services import RESTART_MAGIC

    loop = InProcessLoop(scenario(), AutopilotConfig())
    tool = DroneCANPort(can.Bus(interface="virtual", channel=loop.channel), 100)
    monitor = NodeMonitor(tool.node)
    replies = []
    restart = dronecan.uavcan.protocol.RestartNode.Request(magic_number=RESTART_MAGIC)
    try:
        loop.start_auto()
        tool.node.request(restart, 10, replies.append)
        run_wall(loop, tool, 3.0, lambda: len(replies) == 1)
        assert not replies[0].response.ok  # armed
        loop.send(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0))
        run_wall(loop, tool, 2.5, lambda: monitor.exists(10) and monitor.get(10).status.uptime_sec >= 2)
        before = monitor.get(10).status.uptime_sec
        tool.node.request(restart, 10, replies.append)
        run_wall(loop, tool, 3.0, lambda: len(replies) == 2)
        assert replies[1].response.ok
        run_wall(loop, tool, 3.0, lambda: monitor.get(10).status.uptime_sec < before)
        assert monitor.get(10).status.uptime_sec < before
        assert loop.app.bus.restarts == 1
        run_wall(loop, tool, 5.0, lambda: loop.app.bus.arming_block() is None)
        assert loop.app.bus.arming_block() is None  # the ESCs found again
    finally:
        monitor.close()
        tool.close()
        loop.close()


def test_esc_status_counts_only_from_the_esc_found_at_that_index():
    """A node that is not the ESC at an index (another device, or an ESC claiming its neighbour's
    index) cannot stand in for that ESC's health or telemetry."""
    loop = InProcessLoop(scenario(), AutopilotConfig())
    impostor = DroneCANPort(can.Bus(interface="virtual", channel=loop.channel), 77)
    try:
        loop.run_until(2.0)
        at_index = {f.esc_index: nid for nid, f in loop.app.bus.escs.found.items()}
        assert sorted(at_index) == list(range(6))
        before = loop.app.esc_status[0]

        def status(index: int, rpm: int):
            import dronecan

            return dronecan.uavcan.equipment.esc.Status(
                error_count=0, voltage=1.0, current=99.0, temperature=300.0, rpm=rpm,
                power_rating_pct=100, esc_index=index,
            )  # fmt: skip

        impostor.broadcast(status(0, 12345))  # node 77 is no ESC
        loop.app.spin_once(timeout_s=0.0)
        assert loop.app.esc_status[0].rpm != 12345 and loop.app.esc_status[0].stamp_s >= before.stamp_s
        assert loop.app.rejected["esc_status_not_from_that_esc"] == 1
        neighbour = DroneCANPort(can.Bus(interface="virtual", channel=loop.channel), at_index[1])
        neighbour.broadcast(status(0, 23456))  # the ESC at index 1 speaking for index 0
        loop.app.spin_once(timeout_s=0.0)
        neighbour.close()
        assert loop.app.esc_status[0].rpm != 23456
        assert loop.app.rejected["esc_status_not_from_that_esc"] == 2
        loop.run_until(4.0)
        assert loop.app._health().escs  # the real ESCs go on reporting
    finally:
        impostor.close()
        loop.close()


def test_esc_status_that_is_not_a_number_is_counted_and_telemetry_goes_on():
    """Found by the fuzz campaign: one esc.Status with a NaN voltage (float16 carries it) from the
    ESC's own node was kept, and every ESC_TELEMETRY message after it raised, so each pass of the
    loop was a control fault that disarmed the vehicle."""
    loop = InProcessLoop(scenario(), AutopilotConfig())
    try:
        loop.run_until(2.0)
        node_of = {f.esc_index: nid for nid, f in loop.app.bus.escs.found.items()}
        esc0 = DroneCANPort(can.Bus(interface="virtual", channel=loop.channel), node_of[0])
        import dronecan

        for volts in (math.nan, -5.0):
            status = dronecan.uavcan.equipment.esc.Status(
                error_count=0, voltage=volts, current=1.0, temperature=300.0, rpm=100,
                power_rating_pct=10, esc_index=0,
            )  # fmt: skip
            esc0.broadcast(status)
            loop.app.spin_once(timeout_s=0.0)
        esc0.close()
        assert loop.app.rejected["esc_status_invalid"] == 2
        assert math.isfinite(loop.app.esc_status[0].voltage_v) and loop.app.esc_status[0].voltage_v >= 0
        loop.app._build("ESC_TELEMETRY_1_TO_4")
        loop.run_until(3.0)
        assert not loop.app.faults
    finally:
        loop.close()
