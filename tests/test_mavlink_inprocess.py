"""The MAVLink endpoint against a pymavlink ground station on 127.0.0.1, with the SITL in-process:
identity, streams, commands, parameters, missions, routing, .tlog, and hostile input."""

from __future__ import annotations

import contextlib
import math
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from autopilot.mission import Origin, track_items
from autopilot.modes import Mode
from autopilot.params import PARAMS
from autopilot.setpoint import velocity_setpoint
from sitl.scenario import Scenario, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop
from ukwial.gcs import GroundStation
from ukwial.stack import free_port

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED


class Session:
    """An in-process loop plus a ground station; ``until`` runs the loop while waiting for a message."""

    def __init__(self, tmp_path: Path, points=(), extra_endpoints=(), forward=False) -> None:
        self.port = free_port()
        scenario = Scenario(
            name="t", track=TrackSpec(points=list(points)), sim=SimSpec(duration_s=600, seed=5)
        )
        self.loop = InProcessLoop(
            scenario,
            AutopilotConfig(),
            mavlink=[f"udpin:127.0.0.1:{self.port}", *extra_endpoints],
            forward=[f"udpin:127.0.0.1:{self.port}", *extra_endpoints] if forward else [],
            state_dir=tmp_path,
        )
        self.gcs = GroundStation(self.port)
        self.mark = 0

    def run(self, sim_s: float) -> list:
        self.loop.run_until(self.loop.runner.sim.t_s + sim_s)
        return self.gcs.drain()

    def run_wall(self, wall_s: float) -> list:
        """Telemetry streams run on the wall clock; lockstep simulation runs faster than it."""
        out = []
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            out += self.run(0.05)
        return out

    def until(self, kind: str, predicate=lambda m: True, sim_s: float = 10.0, wall_s: float = 3.0):
        """The first matching message after the previous match (messages in between stay readable).
        Waits ``sim_s`` simulated and at least ``wall_s`` wall seconds: the lockstep simulation can run
        ten times faster than the wall clock that paces the 1 Hz heartbeat."""
        end = self.loop.runner.sim.t_s + sim_s
        wall_end = time.monotonic() + wall_s
        while True:
            seen = self.gcs.seen
            for i in range(self.mark, len(seen)):
                if seen[i].get_type() == kind and predicate(seen[i]):
                    self.mark = i + 1
                    return seen[i]
            if self.loop.runner.sim.t_s >= end and time.monotonic() >= wall_end:
                break
            self.run(0.1)
        raise AssertionError(f"no {kind}; saw {sorted({m.get_type() for m in self.gcs.seen})}")

    def command(self, cmd: int, *params: float, target: int = 1):
        p = (*params, 0, 0, 0, 0, 0, 0, 0)[:7]
        self.gcs.send(mavlink.MAVLink_command_long_message(target, 1, cmd, 0, *p))
        return self.until("COMMAND_ACK", lambda m: m.command == cmd)

    def connect(self):
        """First heartbeat, then two simulated seconds for navigation to converge on the DVL."""
        self.gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        hb = self.until("HEARTBEAT")
        self.run(2.0)
        return hb

    def close(self) -> None:
        self.loop.close()
        self.gcs.close()


@pytest.fixture
def session(tmp_path):
    s = Session(tmp_path)
    s.connect()
    yield s
    s.close()


def test_identity_is_an_ardusub(session):
    from pymavlink import mavutil

    hb = session.until("HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_SUBMARINE and hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert mavutil.mode_string_v10(hb) == "MANUAL"
    assert session.command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.POSHOLD).result == ACCEPTED
    hb = session.until("HEARTBEAT", lambda m: m.custom_mode == Mode.POSHOLD)
    assert mavutil.mode_string_v10(hb) == "POSHOLD"
    kinds = {m.get_type() for m in session.run_wall(5.5)}
    for k in (
        "SYS_STATUS",
        "ATTITUDE",
        "LOCAL_POSITION_NED",
        "GLOBAL_POSITION_INT",
        "VFR_HUD",
        "NAV_CONTROLLER_OUTPUT",
        "POSITION_TARGET_LOCAL_NED",
        "SERVO_OUTPUT_RAW",
        "ESC_TELEMETRY_1_TO_4",
        "ESC_TELEMETRY_5_TO_8",
        "MISSION_CURRENT",
        "HOME_POSITION",
    ):
        assert k in kinds, k


def test_telemetry_values(session):
    session.run_wall(5.5)
    status = [m for m in session.gcs.seen if m.get_type() == "SYS_STATUS"][-1]
    ahrs = mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    assert status.onboard_control_sensors_health & ahrs == ahrs
    home = [m for m in session.gcs.seen if m.get_type() == "HOME_POSITION"][-1]
    assert (home.latitude, home.longitude) == (545200000, 186000000)
    esc = [m for m in session.gcs.seen if m.get_type() == "ESC_TELEMETRY_1_TO_4"][-1]
    assert list(esc.voltage) == [4800] * 4 and all(20 <= t <= 30 for t in esc.temperature)


def test_autopilot_version_on_request(session):
    ack = session.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == ACCEPTED
    v = session.until("AUTOPILOT_VERSION")
    assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert v.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert session.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999).result == mavlink.MAV_RESULT_DENIED


def _count(session, kind: str, wall_s: float) -> int:
    session.gcs.drain()
    return sum(1 for m in session.run_wall(wall_s) if m.get_type() == kind)


def test_message_interval_and_data_stream(session):
    assert (
        session.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 500_000).result
        == ACCEPTED
    )
    n = _count(session, "ATTITUDE", 2.0)
    assert 2 <= n <= 6  # 2 Hz over 2 s of wall time
    session.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert _count(session, "ATTITUDE", 1.0) == 0
    session.gcs.send(mavlink.MAVLink_request_data_stream_message(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 20, 1))
    assert _count(session, "ATTITUDE", 1.0) >= 12
    assert (
        session.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 424242, 1000).result
        == mavlink.MAV_RESULT_DENIED
    )


def test_parameters_list_set_range_and_persistence(tmp_path):
    s = Session(tmp_path)
    try:
        s.connect()
        s.gcs.send(mavlink.MAVLink_param_request_list_message(1, 1))
        s.until("PARAM_VALUE", lambda m: m.param_index == len(PARAMS) - 1)
        values = {m.param_id: m for m in s.gcs.seen if m.get_type() == "PARAM_VALUE"}
        assert set(values) == {p.name for p in PARAMS}
        assert all(m.param_count == len(PARAMS) for m in values.values())
        assert values["WPNAV_SPEED"].param_value == pytest.approx(1.0)
        s.gcs.send(
            mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 0.6, mavlink.MAV_PARAM_TYPE_REAL32)
        )
        assert s.until("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED").param_value == pytest.approx(0.6)
        s.gcs.send(
            mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 9.0, mavlink.MAV_PARAM_TYPE_REAL32)
        )
        assert s.until("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED").param_value == pytest.approx(0.6)
        s.gcs.send(
            mavlink.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", math.nan, mavlink.MAV_PARAM_TYPE_REAL32)
        )
        assert s.until("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED").param_value == pytest.approx(0.6)
        s.gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"ATC_RATE_Y_MAX", -1))
        assert s.until("PARAM_VALUE", lambda m: m.param_id == "ATC_RATE_Y_MAX").param_value == pytest.approx(
            10.0
        )
        assert s.loop.app.core.params.guidance.cruise_speed_mps == pytest.approx(0.6)
    finally:
        s.close()
    assert "WPNAV_SPEED = 0.6" in (tmp_path / "params.toml").read_text()
    s2 = Session(tmp_path)
    try:
        assert s2.loop.app.core.params.guidance.cruise_speed_mps == pytest.approx(0.6)
    finally:
        s2.close()


def upload(s: Session, points) -> None:
    items = [i.to_message(1, 1) for i in track_items(points, Origin(54.52, 18.60))]
    s.gcs.send(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0))
    while True:
        got = None
        end = s.loop.runner.sim.t_s + 5.0
        while got is None and s.loop.runner.sim.t_s < end:
            for x in s.run(0.05):
                if x.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"):
                    got = x
        assert got is not None, "no mission request or ack"
        if got.get_type() == "MISSION_ACK":
            assert got.type == mavlink.MAV_MISSION_ACCEPTED
            return
        s.gcs.send(items[got.seq])


def test_mission_upload_auto_and_items_reached_in_order(tmp_path):
    s = Session(tmp_path)
    points = [(25.0, 0.0), (40.0, 20.0)]
    try:
        s.connect()
        s.run(2.0)
        upload(s, points)
        assert s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        assert s.command(mavlink.MAV_CMD_MISSION_START, 0, 0).result == ACCEPTED
        assert s.until("HEARTBEAT", lambda m: m.custom_mode == Mode.AUTO).custom_mode == Mode.AUTO
        s.until("MISSION_ITEM_REACHED", lambda m: m.seq == 2, sim_s=120)
        reached = [m.seq for m in s.gcs.seen if m.get_type() == "MISSION_ITEM_REACHED"]
        assert reached == [1, 2]
    finally:
        s.close()
    assert (tmp_path / "mission.waypoints").read_text().count("\n") == 4  # header, home, 2 items


def test_routing_between_endpoints(tmp_path):
    companion_port = free_port()
    s = Session(tmp_path, extra_endpoints=[f"udpin:127.0.0.1:{companion_port}"], forward=True)
    companion = GroundStation(companion_port, system_id=1, component_id=191)
    try:
        s.connect()
        companion.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 4, 3))
        companion.send(
            mavlink.MAVLink_command_long_message(42, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
        )
        hb = s.until("HEARTBEAT", lambda m: m.get_srcComponent() == 191)
        assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        fwd = s.until("COMMAND_LONG", lambda m: m.target_system == 42)
        assert fwd.get_srcComponent() == 191
        assert s.loop.app.core.mode == Mode.MANUAL  # not for us: forwarded, not obeyed
        assert s.loop.app.router.forwarded >= 2
    finally:
        companion.close()
        s.close()


def test_tlog_is_read_by_mavlogdump(tmp_path):
    s = Session(tmp_path)
    try:
        s.connect()
        s.run(2.0)
    finally:
        s.close()
    tlog = tmp_path / "logs" / "ukwial.tlog"
    script = Path(sys.executable).parent / "mavlogdump.py"
    out = subprocess.run(
        [sys.executable, str(script), "--types", "HEARTBEAT", str(tlog)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "MAVLINK20": "1"},
    ).stdout
    assert out.count("HEARTBEAT") >= 2
    assert "type : 12" in out and "type : 6" in out  # ours (submarine) and the ground station's


def test_tcp_and_serial_endpoints(tmp_path):
    import pty
    import tty

    tcp_port = free_port(socket.SOCK_STREAM)
    master, slave = pty.openpty()
    tty.setraw(slave)
    s = Session(
        tmp_path, extra_endpoints=[f"tcpin:127.0.0.1:{tcp_port}", f"serial:{os.ttyname(slave)}:115200"]
    )
    tcp = socket.create_connection(("127.0.0.1", tcp_port))
    tcp.setblocking(False)
    os.set_blocking(master, False)
    try:
        mav_tcp, mav_ser = mavlink.MAVLink(None), mavlink.MAVLink(None)
        got_tcp = got_ser = False
        end = time.monotonic() + 10.0  # heartbeats come at 1 Hz of wall time
        while time.monotonic() < end:
            s.run(0.1)
            with contextlib.suppress(BlockingIOError):
                got_tcp |= any(
                    m.get_type() == "HEARTBEAT" for m in mav_tcp.parse_buffer(tcp.recv(65536)) or []
                )
            with contextlib.suppress(BlockingIOError):
                got_ser |= any(
                    m.get_type() == "HEARTBEAT" for m in mav_ser.parse_buffer(os.read(master, 65536)) or []
                )
            if got_tcp and got_ser:
                break
        assert got_tcp and got_ser
    finally:
        tcp.close()
        s.close()
        os.close(master)
        os.close(slave)


def test_hostile_input_is_counted_and_changes_nothing(session):
    s = session
    s.run(1.0)
    rng = random.Random(11)
    tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    good = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    frame = good.pack(tx)
    for i in range(300):
        s.gcs.send_bytes(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280))))
        if i % 20 == 0:
            s.run(0.02)  # drain, so the kernel's socket buffer does not drop our datagrams
    for cut in range(1, len(frame)):
        s.gcs.send_bytes(frame[:cut])  # truncated
    s.run(0.1)
    corrupt = bytearray(frame)
    corrupt[12] ^= 0x55
    s.gcs.send_bytes(bytes(corrupt))  # bad CRC
    s.gcs.send(
        mavlink.MAVLink_command_long_message(
            7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
    )  # another system's
    s.gcs.send(
        mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, math.nan, 0, 0, 0, 0, 0)
    )
    s.gcs.send(
        mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, math.nan, 0, 0, 0, 0, 0, 0
        )
    )
    s.gcs.send(mavlink.MAVLink_set_mode_message(1, 1, 12345))
    s.gcs.send(velocity_setpoint(surge_mps=math.nan, heading_rad=0.0))
    s.gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"NOPE", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
    s.gcs.send(mavlink.MAVLink_mission_request_int_message(1, 1, 999, 0))
    s.gcs.send(mavlink.MAVLink_manual_control_message(1, 30000, 0, 0, 0, 0))
    s.run(2.0)
    app = s.loop.app
    core = app.core
    assert not core.armed and core.mode == Mode.MANUAL
    ep = app.router.endpoints[0]
    assert ep.dropped["bad_data"] > 0 and ep.dropped["truncated"] > 0
    assert app.router.dropped["other_target"] >= 1
    assert core.rejected["bad_manual_control"] == 1
    assert app.rejected.get("param_unknown") == 1
    acks = [m for m in s.gcs.seen if m.get_type() == "COMMAND_ACK"]
    assert {a.result for a in acks} <= {mavlink.MAV_RESULT_DENIED}
    assert len(acks) == 2  # the NaN mode and the NaN arm; the other system's command got none
    # Still serving: a good command works after all that.
    s.mark = len(s.gcs.seen)
    assert s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED


def test_mission_set_current_jumps_ahead_in_auto(tmp_path):
    s = Session(tmp_path)
    try:
        s.connect()
        upload(s, [(20.0, 0.0), (40.0, 0.0), (40.0, 20.0)])
        s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert s.command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO).result == ACCEPTED
        s.run(3.0)
        s.gcs.send(mavlink.MAVLink_mission_set_current_message(1, 1, 3))
        assert s.until("MISSION_CURRENT", lambda m: m.seq == 3).seq == 3
        s.until("MISSION_ITEM_REACHED", sim_s=120)
        reached = [m.seq for m in s.gcs.seen if m.get_type() == "MISSION_ITEM_REACHED"]
        assert reached[0] == 3
    finally:
        s.close()


def test_avoidance_parameters(tmp_path):
    s = Session(tmp_path)
    try:
        s.connect()
        s.gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"AVD_DB", 40.0, mavlink.MAV_PARAM_TYPE_REAL32))
        assert s.until("PARAM_VALUE", lambda m: m.param_id == "AVD_DB").param_value == pytest.approx(40.0)
        s.gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"AVD_PASSING", 2, mavlink.MAV_PARAM_TYPE_INT32))
        assert s.until("PARAM_VALUE", lambda m: m.param_id == "AVD_PASSING").param_value == 2.0
        s.gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"AVD_ENABLE", 0, mavlink.MAV_PARAM_TYPE_INT32))
        assert s.until("PARAM_VALUE", lambda m: m.param_id == "AVD_ENABLE").param_value == 0.0
        s.gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"AVD_PASSING", 7, mavlink.MAV_PARAM_TYPE_INT32))
        assert s.until("PARAM_VALUE", lambda m: m.param_id == "AVD_PASSING").param_value == 2.0  # refused
        av = s.loop.app.core.params.avoidance
        assert (av.safe_distance_m, av.passing, av.enabled) == (40.0, "fastest", False)
    finally:
        s.close()
    text = (tmp_path / "params.toml").read_text()
    assert "AVD_DB = 40.0" in text and "AVD_PASSING = 2" in text and "AVD_ENABLE = 0" in text
    s2 = Session(tmp_path)
    try:
        assert s2.loop.app.core.params.avoidance.passing == "fastest"
    finally:
        s2.close()


def test_arm_from_another_system_id_is_refused(tmp_path):
    s = Session(tmp_path)
    stranger = GroundStation(s.port, system_id=213)
    try:
        s.connect()
        stranger.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        stranger.send(
            mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
        )
        ack = stranger.wait_for("COMMAND_ACK", 5.0, poke=lambda: s.run(0.1))
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert not s.loop.app.core.armed and s.loop.app.rejected["not_a_commander"] == 1
        assert s.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED  # the GCS may
    finally:
        stranger.close()
        s.close()


def test_a_command_whose_handler_raises_is_answered_failed_and_the_link_lives_on(session, monkeypatch):
    """Issue 28: a COMMAND_LONG that raised got no ACK, and a bug outside the expected field errors
    ended the process."""
    core = session.loop.app.core
    handle = core.handle

    def broken(msg, now_s):
        if msg.get_type() == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            raise RuntimeError("a bug in a handler")
        return handle(msg, now_s)

    monkeypatch.setattr(core, "handle", broken)
    ack = session.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 0.5)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    assert session.loop.app.rejected["failed_command_long"] == 1
    assert session.command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.POSHOLD).result == ACCEPTED


def test_run_survives_a_fault_outside_the_control_cycle_with_thrusters_stopped(session, monkeypatch):
    app = session.loop.app
    calls = []

    def broken() -> None:
        calls.append(1)
        raise RuntimeError("a bug in telemetry")

    monkeypatch.setattr(app, "_periodic", broken)
    app.run(should_stop=lambda: len(calls) >= 3)
    assert app.faults == {"RuntimeError": 3} and not app.core.armed
    assert any("Control fault (RuntimeError)" in t for _, t in app.core.take_events())
