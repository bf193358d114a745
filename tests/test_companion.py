"""The companion's pure parts: what it learns of the FC, the mission download, and the takeover."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.avoidance.types import Command, Phase
from autopilot.companion.app import heartbeat
from autopilot.companion.fc_view import FcView
from autopilot.companion.mission_download import MissionDownload
from autopilot.companion.takeover import Stage, Takeover
from autopilot.mission import Origin, track_items
from autopilot.modes import Mode
from autopilot.setpoint import body_velocity, from_mavlink
from autopilot.telemetry import heartbeat as fc_heartbeat

FC = (1, 1)


def from_fc(msg, src=FC):
    """A message as received: packed and parsed, with the sender's ids."""
    codec = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    return codec.parse_char(msg.pack(codec))


def test_the_view_takes_the_fcs_own_messages_only_and_drops_what_is_not_finite():
    v = FcView()
    assert v.update(from_fc(fc_heartbeat(Mode.AUTO, True)), 0.0)
    assert (v.mode, v.armed) == (Mode.AUTO, True)
    # The same from another component (a camera, a second autopilot) is not the FC.
    assert not v.update(from_fc(fc_heartbeat(Mode.MANUAL, False), src=(1, 100)), 0.1)
    assert v.mode == Mode.AUTO
    att = mavlink.MAVLink_attitude_message(10_000, 0.0, 0.0, math.radians(90.0), 0.0, 0.0, 0.1)
    assert v.update(from_fc(att), 0.0)
    bad = mavlink.MAVLink_attitude_message(10_100, 0.0, 0.0, math.nan, 0.0, 0.0, 0.1)
    assert not v.update(from_fc(bad), 0.05) and v.rejected["attitude_not_finite"] == 1
    assert math.isclose(v.heading_rad, math.radians(90.0), rel_tol=1e-6)  # a float32 on the wire
    pos = mavlink.MAVLink_local_position_ned_message(10_000, 5.0, 2.0, 0.0, 0.0, 1.0, 0.0)
    assert v.update(from_fc(pos), 0.0)
    own = v.own_ship(0.5)
    # Carried on to now on the FC's clock: 0.5 s later, 0.5 m further on (east, along an arc turning
    # 0.05 rad), the heading and the velocity turned with it: all surge, no sway.
    assert own is not None and own.healthy
    assert math.isclose(own.stamp_s, 10.5) and math.isclose(own.east_m, 2.0 + 0.5 * math.cos(0.025))
    assert math.isclose(own.north_m, 5.0 - 0.5 * math.sin(0.025), rel_tol=1e-6)
    assert math.isclose(own.heading_rad, math.radians(90.0) + 0.05, rel_tol=1e-6)
    assert math.isclose(own.u_mps, 1.0, rel_tol=1e-6) and abs(own.v_mps) < 1e-6
    # A second later no position has come: no position to steer by; later still, no heading either.
    stale = v.own_ship(1.2, max_age_s=1.0)
    assert stale is None
    v.update(from_fc(mavlink.MAVLink_attitude_message(11_200, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)), 1.2)
    own = v.own_ship(1.2, max_age_s=1.0)
    assert own is not None and not own.healthy


def test_mission_download_runs_the_protocol_and_retries_a_lost_request():
    origin = Origin(54.5, 18.5)
    items = track_items([(100.0, 0.0), (100.0, 50.0)], origin)
    d = MissionDownload()
    out = d.start(0.0)
    assert [m.get_type() for m in out] == ["MISSION_REQUEST_LIST"]
    assert d.tick(0.5) == [] and d.tick(1.0)[0].get_type() == "MISSION_REQUEST_LIST"  # lost: asked again
    out = d.handle(from_fc(mavlink.MAVLink_mission_count_message(255, 196, len(items))), 1.1)
    assert out[0].get_type() == "MISSION_REQUEST_INT" and out[0].seq == 0
    for k, item in enumerate(items):
        if k == 1:
            assert d.tick(2.3)[0].seq == 1  # item 1 lost once: requested again
        out = d.handle(from_fc(item.to_message(255, 196)), 1.2 + 1.2 * k)
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == mavlink.MAV_MISSION_ACCEPTED
    assert d.items == items and not d.active
    # An item out of order is not taken.
    d.start(3.0)
    d.handle(from_fc(mavlink.MAVLink_mission_count_message(255, 196, 3)), 3.0)
    assert d.handle(from_fc(items[2].to_message(255, 196)), 3.1) == []


def test_mission_download_gives_up_after_its_retries():
    d = MissionDownload(max_retries=2)
    d.start(0.0)
    sent = [m for t in (1.0, 2.0, 3.0, 4.0) for m in d.tick(t)]
    assert len(sent) == 2 and not d.active and d.failures == 1


def view(mode: Mode = Mode.AUTO, armed: bool = True) -> FcView:
    v = FcView()
    v.mode, v.armed = mode, armed
    return v


TURN = Command(1.0, math.radians(60.0), None, Phase.TURN, (3,))
TRACK = Command(1.0, 0.0, None, Phase.TRACK)
SP = body_velocity(0.0, surge_mps=1.0, heading_rad=math.radians(60.0))


def ack(result=mavlink.MAV_RESULT_ACCEPTED):
    return mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_SET_MODE, result, 0, 0, 1, 196)


def taken_over() -> tuple[Takeover, FcView]:
    t, v = Takeover(setpoint_period_s=0.1), view()
    out = t.step(0.0, v, TURN, SP, 2, True)
    assert [m.get_type() for m in out] == ["COMMAND_LONG"] and out[0].param2 == Mode.GUIDED
    t.on_ack(ack(), v)
    assert t.stage == Stage.AVOIDING and v.mode == Mode.GUIDED
    return t, v


def test_takeover_streams_velocity_and_heading_then_resumes_the_mission_at_its_item():
    t, v = taken_over()
    sent = [m for k in range(10) for m in t.step(0.05 * (k + 1), v, TURN, SP, 2, True)]
    # 0.5 s at 10 Hz: five setpoints, each what GUIDED follows (body velocity plus heading).
    assert len(sent) == 5 and all(m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for m in sent)
    sp = from_mavlink(sent[0], 0.0)
    assert sp.vx_mps == 1.0 and math.isclose(sp.heading_rad, math.radians(60.0))
    assert (sent[0].target_system, sent[0].target_component) == FC
    out = t.step(1.0, v, TRACK, SP, 2, True)
    kinds = [m.get_type() for m in out]
    assert (
        kinds[:2] == ["MISSION_SET_CURRENT", "COMMAND_LONG"]
        and out[0].seq == 2
        and out[1].param2 == Mode.AUTO
    )
    assert t.stage == Stage.HANDING_BACK and len(out) == 2  # no setpoint once AUTO is asked for
    assert t.step(1.5, v, TRACK, SP, 2, True) == []
    t.on_ack(ack(), v)
    assert t.stage == Stage.WATCHING and v.mode == Mode.AUTO
    assert t.step(1.2, v, TRACK, SP, 2, True) == []


def test_takeover_needs_auto_armed_and_a_position():
    for v, position in ((view(Mode.MANUAL), True), (view(armed=False), True), (view(), False)):
        t = Takeover()
        assert t.step(0.0, v, TURN, SP, 1, position) == [] and t.stage == Stage.WATCHING


def test_a_mode_change_by_the_operator_stops_the_setpoints_at_once_and_stands_down():
    t, v = taken_over()
    assert t.step(0.1, v, TURN, SP, 2, True)
    v.mode = Mode.POSHOLD  # the operator's HEARTBEAT-visible mode change
    assert t.step(0.2, v, TURN, SP, 2, True) == []
    assert t.stage == Stage.STOOD_DOWN and t.stand_down
    assert any("operator" in text for _, text in t.events)
    # It stays down, threat or not, until re-enabled.
    v.mode = Mode.AUTO
    assert t.step(5.0, v, TURN, SP, 2, True) == []
    t.re_enable()
    assert t.stage == Stage.WATCHING and t.step(6.0, v, TURN, SP, 2, True)[0].get_type() == "COMMAND_LONG"


def test_disarm_or_pilot_input_during_a_takeover_hands_the_vehicle_back():
    t, v = taken_over()
    v.armed = False
    assert t.step(0.1, v, TURN, SP, 2, True) == [] and t.stage == Stage.STOOD_DOWN
    t, v = taken_over()
    t.operator_override("pilot input")
    assert t.step(0.1, v, TURN, SP, 2, True) == [] and t.stage == Stage.STOOD_DOWN


def test_guided_refused_three_times_stands_down_without_a_setpoint():
    t, v = Takeover(mode_retry_s=1.0), view()
    asked = [m for k in range(40) for m in t.step(0.1 * k, v, TURN, SP, 1, True)]
    assert [m.param2 for m in asked[:3]] == [Mode.GUIDED] * 3
    # Unanswered, then AUTO at the item it flew, behind them: a late acceptance must not leave the FC
    # holding in GUIDED with nobody sending setpoints.
    assert [m.get_type() for m in asked[3:]] == ["MISSION_SET_CURRENT", "COMMAND_LONG"]
    assert asked[3].seq == 1 and asked[4].param2 == Mode.AUTO
    assert t.stage == Stage.STOOD_DOWN
    t2, v2 = Takeover(), view()
    t2.step(0.0, v2, TURN, SP, 1, True)
    t2.on_ack(ack(mavlink.MAV_RESULT_DENIED), v2)
    assert t2.stage == Stage.TAKING and v2.mode == Mode.AUTO  # a refusal changes nothing yet


def test_mode_requests_are_retried_on_the_fcs_clock_not_the_companions():
    """A slowed FC (a busy one, or lockstep SITL at a third of real time) is given its own second."""
    t, v = Takeover(mode_retry_s=1.0), view()
    v.attitude_stamp_s = 100.0
    assert t.step(0.0, v, TURN, SP, 1, True)[0].param2 == Mode.GUIDED
    # Ten companion seconds, only 0.9 s of the FC's: no second request, and no standing down.
    for k in range(1, 101):
        v.attitude_stamp_s = 100.0 + 0.009 * k
        assert t.step(0.1 * k, v, TURN, SP, 1, True) == []
    assert t.stage == Stage.TAKING
    v.attitude_stamp_s = 101.0
    assert t.step(10.1, v, TURN, SP, 1, True)[0].param2 == Mode.GUIDED


def test_the_companion_heartbeat_is_an_onboard_controllers():
    hb = heartbeat(Stage.AVOIDING)
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    assert heartbeat(Stage.WATCHING).system_status == mavlink.MAV_STATE_STANDBY
    # The FC's view ignores an onboard controller's heartbeat even on the FC's own ids.
    v = FcView()
    assert not v.update(from_fc(hb), 0.0) and v.mode is None


def test_avd_enable_to_component_196_stands_the_companion_down_and_up_over_udp(tmp_path):
    """The operator's switch: PARAM_SET AVD_ENABLE to 1:196 over a real socket; one for the FC (1:1)
    is not the companion's."""
    import socket
    import time

    from autopilot.config import AutopilotConfig, CompanionSection, SonarSection
    from ukwial.runtime import build_companion
    from ukwial.stack import free_port

    port = free_port()
    config = AutopilotConfig(
        companion=CompanionSection(fc=f"udpin:127.0.0.1:{port}"), sonar=SonarSection(enabled=False)
    )
    app = build_companion(config, state_dir=tmp_path)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def param_set(value: float, component: int) -> None:
        msg = mavlink.MAVLink_param_set_message(
            1, component, b"AVD_ENABLE", value, mavlink.MAV_PARAM_TYPE_INT32
        )
        tx.sendto(msg.pack(gcs), ("127.0.0.1", port))
        time.sleep(0.01)
        app.spin_once(idle_s=0.0)

    try:
        param_set(0.0, 1)
        assert app.config.avoidance.enabled
        app.takeover.stage, app.takeover.stand_down = Stage.AVOIDING, False
        app.takeover.operator_override("mode 16 set by the operator")
        app.spin_once(idle_s=0.0)
        app.spin_once(idle_s=0.0)
        assert app.takeover.stage == Stage.STOOD_DOWN and not app.config.avoidance.enabled
        param_set(1.0, 196)
        assert app.config.avoidance.enabled and app.takeover.stage == Stage.WATCHING
        assert app.shadow.params.avoidance.enabled
    finally:
        tx.close()
        app.close()


def test_a_pass_that_raises_is_counted_and_the_loop_goes_on_kicking_the_watchdog(tmp_path, monkeypatch):
    import socket

    from autopilot.config import AutopilotConfig, CompanionSection, SonarSection
    from drivers.sd_notify import ServiceNotifier
    from ukwial.runtime import build_companion
    from ukwial.stack import free_port

    config = AutopilotConfig(
        companion=CompanionSection(fc=f"udpin:127.0.0.1:{free_port()}"), sonar=SonarSection(enabled=False)
    )
    app = build_companion(config, state_dir=tmp_path)
    passes = []

    def broken(idle_s: float = 0.0) -> None:
        passes.append(1)
        if len(passes) % 2:
            raise RuntimeError("a bug in the shadow")

    monkeypatch.setattr(app, "spin_once", broken)
    systemd = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    systemd.bind(str(tmp_path / "notify"))
    try:
        service = ServiceNotifier(str(tmp_path / "notify"), watchdog_interval_s=0.0)
        app.run(should_stop=lambda: len(passes) >= 6, service=service)
        assert app.faults == 3
        assert service.sent == {"READY=1": 1, "WATCHDOG=1": 6, "STOPPING=1": 1}
    finally:
        systemd.close()
        app.close()
