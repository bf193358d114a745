"""DroneCAN as a stock tool sees it over vcan0: dronecan's NodeMonitor on its own SocketCAN driver
beside `ukwial sitl` and `ukwial autopilot`; ESC ids from the autopilot's allocator, the same after a
restart of the whole stack (the box track flown on them); arming refused when an ESC's index does
not match the layout."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from dronecan.app.node_monitor import NodeMonitor
from dronecan.driver.socketcan import SocketCAN
from dronecan.node import Node
from dronecan.transport import TransferError
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from ukwial.stack import ROOT, Stack

BOX = ROOT / "sitl" / "scenarios" / "box.toml"
SHORT = ROOT / "sitl" / "scenarios" / "short.toml"
ESC = "io.ukwial.sitl.esc"


def scenario_with(base: Path, out: Path, escs: str) -> Path:
    out.write_text(base.read_text() + "\n[escs]\n" + escs + "\n")
    return out


class Tool:
    """dronecan's own node and NodeMonitor on its own SocketCAN driver, as the DroneCAN GUI tool."""

    def __init__(self) -> None:
        self.node = Node(SocketCAN("vcan0"), node_id=100)
        self.monitor = NodeMonitor(self.node)
        self.broken_transfers = 0

    def spin_until(self, predicate, timeout_s: float, stack: Stack | None = None) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                self.node.spin(0.1)
            except TransferError:
                # A transfer that lost frames (a slow reader's socket overflows): the GUI tool logs
                # such a spin error and spins on.
                self.broken_transfers += 1
            if stack is not None and stack.gcs is not None:
                stack.gcs.drain()
            if predicate():
                return True
        return False

    def entries(self) -> dict[int, object]:
        return {e.node_id: e for e in self.monitor.find_all(lambda _: True)}

    def named(self, name: str) -> dict[bytes, int]:
        return {
            e.info.hardware_version.unique_id.to_bytes(): e.node_id
            for e in self.entries().values()
            if e.info is not None and bytes(e.info.name).decode() == name
        }

    def close(self) -> None:
        self.monitor.close()
        self.node.close()


def test_node_monitor_sees_every_node_with_info_and_health(stack_factory, tmp_path):
    scenario = scenario_with(SHORT, tmp_path / "esc_stops.toml", "stop_at_s = [-1, -1, 20.0, -1, -1, -1]")
    stack = stack_factory(lockstep=False, scenario=scenario)
    stack.start()
    tool = Tool()
    try:
        everyone = {10, 20, 21, 22, 23, 24, 25, 30}

        def all_known() -> bool:
            e = tool.entries()
            return everyone <= set(e) and all(e[n].info is not None for n in everyone)

        def healthy() -> bool:
            e = tool.entries()
            return all_known() and all(e[n].status.health == 0 and e[n].status.mode == 0 for n in everyone)

        assert tool.spin_until(healthy, 30.0, stack), {n: str(e) for n, e in tool.entries().items()}
        e = tool.entries()
        names = {n: bytes(e[n].info.name).decode() for n in everyone}
        print(
            {
                n: (names[n], e[n].info.software_version.major, e[n].info.software_version.minor)
                for n in everyone
            }
        )
        assert names[10] == "io.ukwial.autopilot" and names[30] == "io.ukwial.sitl.ahrs"
        assert all(names[n] == ESC for n in range(20, 26))
        assert len({e[n].info.hardware_version.unique_id.to_bytes() for n in everyone}) == len(everyone)
        assert stack.sim_time() < 20.0

        # ESC 2 (node 22) goes silent at 20 s of simulated time: the autopilot's health leaves OK, and
        # the tool's own monitor drops node 22 (on its own 3 s timer, which can trail the autopilot's).
        def escaped() -> bool:
            e = tool.entries()
            return 10 in e and e[10].status.health != 0 and 22 not in e

        assert tool.spin_until(escaped, 60.0, stack), sorted(tool.entries())
        assert stack.sim_time() >= 20.0
        said = [m.text for m in stack.gcs.seen if m.get_type() == "STATUSTEXT"]
        assert "ESC 2 missing" in said, said
    finally:
        print("transfers broken on the tool's socket:", tool.broken_transfers)
        tool.close()


@pytest.mark.timeout(1200)  # two stack starts and the box track (225-444 s in CI)
def test_escs_allocated_dynamically_same_ids_after_restart_and_fly_two_legs(vcan0, tmp_path):
    scenario = scenario_with(BOX, tmp_path / "box_dna.toml", "dynamic_node_id = true")
    workdir = tmp_path / "stack"
    allocated = []
    for run in range(2):
        stack = Stack(vcan0, workdir, True, scenario)
        tool = Tool()
        try:
            gcs = stack.start()
            assert tool.spin_until(lambda t=tool: len(t.named(ESC)) == 6, 60.0, stack), stack.logs()
            ids = tool.named(ESC)
            print(f"run {run}: ESC node ids {sorted(ids.values())}")
            assert all(20 <= i <= 125 for i in ids.values())
            allocated.append(ids)
            if run == 1:
                stack.wait_sim_time(3.0, 60)
                assert gcs.arm().result == mavlink.MAV_RESULT_ACCEPTED
                ack = gcs.command(
                    mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.AUTO
                )
                assert ack.result == mavlink.MAV_RESULT_ACCEPTED
                # Two legs and the 45 deg turn between them: every horizontal thruster worked on
                # its allocated id (the whole box is the lockstep closed-loop test's).
                stack.wait_for("STATUSTEXT", 300, lambda m: "Reached turn point 2" in m.text)
                reached = [
                    m.text for m in gcs.seen if m.get_type() == "STATUSTEXT" and "Reached turn" in m.text
                ]
                assert reached == ["Reached turn point 1", "Reached turn point 2"]
        finally:
            tool.close()
            stack.stop()
            print(stack.logs())
    assert allocated[0] == allocated[1]
    assert (workdir / "state" / "dna.sqlite").exists()


def test_arming_refused_when_an_esc_index_does_not_match(stack_factory, tmp_path):
    scenario = scenario_with(SHORT, tmp_path / "esc_swapped.toml", "index = [0, 1, 3, 3, 4, 5]")
    stack = stack_factory(lockstep=False, scenario=scenario)
    gcs = stack.start()
    stack.wait_sim_time(3.0, 60)
    ack = gcs.arm()
    assert ack.result == mavlink.MAV_RESULT_DENIED
    # The reason may reach the ground station after the ack: looked for from the start of the link.
    said = gcs.wait_for("STATUSTEXT", 10, lambda m: m.text == "Arm: ESC 2 missing (+1)", since=0)
    assert said.text == "Arm: ESC 2 missing (+1)"
    hb = gcs.wait_for("HEARTBEAT", 5)
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
