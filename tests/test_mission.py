"""The mission protocol as the vehicle side of mavlink.io's Mission Protocol, and the mission file."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import (
    RETRIES,
    TIMEOUT_S,
    MissionItem,
    MissionServer,
    Origin,
    load,
    save,
    track_items,
)

ORIGIN = Origin(54.52, 18.60)
GCS = ("udp", ("127.0.0.1", 5))


def wire(msg, src=255):
    """Pack and parse, so the server sees what a ground station would send."""
    tx = mavlink.MAVLink(None, srcSystem=src, srcComponent=190)
    rx = mavlink.MAVLink(None)
    (out,) = rx.parse_buffer(msg.pack(tx))
    return out


def items_for(points):
    return [i.to_message(1, 1) for i in track_items(points, ORIGIN)]


def upload(server, points, now=0.0):
    msgs = items_for(points)
    ((req, _),) = server.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, len(msgs), 0)), GCS, now)
    replies = [req]
    while replies[-1].get_type() == "MISSION_REQUEST_INT":
        out = server.handle(wire(msgs[replies[-1].seq]), GCS, now)
        replies.append(out[0][0])
    return replies


def test_origin_round_trip_and_scale():
    n, e = ORIGIN.to_ned(*ORIGIN.to_global(123.4, -56.7))
    assert (n, e) == pytest.approx((123.4, -56.7), abs=1e-6)
    lat, _ = ORIGIN.to_global(1852.0 * 60, 0.0)  # 60 nautical miles north is about one degree
    assert lat - ORIGIN.lat_deg == pytest.approx(1.0, abs=0.01)


def test_upload_then_download_is_identical():
    server = MissionServer(ORIGIN)
    points = [(60.0, 0.0), (110.0, 50.0), (110.0, 120.0), (40.0, 150.0)]
    replies = upload(server, points)
    assert [r.get_type() for r in replies] == ["MISSION_REQUEST_INT"] * 5 + ["MISSION_ACK"]
    assert replies[-1].type == mavlink.MAV_MISSION_ACCEPTED and server.changed
    got = [c for p in server.track() for c in p]
    assert got == pytest.approx([c for p in points for c in p], abs=0.02)  # degE7 is about 1 cm
    ((count, _),) = server.handle(wire(mavlink.MAVLink_mission_request_list_message(1, 1, 0)), GCS, 1.0)
    assert count.count == 5
    sent = items_for(points)
    for seq in range(5):
        ((item, _),) = server.handle(
            wire(mavlink.MAVLink_mission_request_int_message(1, 1, seq, 0)), GCS, 1.0
        )
        a, b = MissionItem.from_message(item), MissionItem.from_message(sent[seq])
        assert (a.x, a.y, a.command, a.frame, a.seq) == (b.x, b.y, b.command, b.frame, b.seq)


def test_upload_retries_then_cancels():
    server = MissionServer(ORIGIN)
    server.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 3, 0)), GCS, 0.0)
    assert server.tick(TIMEOUT_S / 2) == []
    t = 0.0
    for _ in range(RETRIES):
        t += TIMEOUT_S + 0.01
        ((req, peer),) = server.tick(t)
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0 and peer == GCS
    ((ack, _),) = server.tick(t + TIMEOUT_S + 0.01)
    assert ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert server.upload is None and server.items == []


def test_out_of_order_item_is_re_requested():
    server = MissionServer(ORIGIN)
    msgs = items_for([(10.0, 0.0), (20.0, 0.0)])
    server.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 3, 0)), GCS, 0.0)
    ((req, _),) = server.handle(wire(msgs[2]), GCS, 0.1)
    assert req.seq == 0


@pytest.mark.parametrize(
    ("change", "result"),
    [
        ({"command": mavlink.MAV_CMD_NAV_LAND}, mavlink.MAV_MISSION_UNSUPPORTED),
        ({"frame": mavlink.MAV_FRAME_BODY_NED}, mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        ({"param1": math.inf}, mavlink.MAV_MISSION_INVALID),
        ({"z": math.nan}, mavlink.MAV_MISSION_INVALID_PARAM7),
        ({"x": 95 * 10**7}, mavlink.MAV_MISSION_INVALID_PARAM5_X),
    ],
)
def test_bad_items_are_refused_and_keep_the_old_mission(change, result):
    server = MissionServer(ORIGIN)
    upload(server, [(10.0, 0.0)])
    old = list(server.items)
    msgs = items_for([(10.0, 0.0)])
    server.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 2, 0)), GCS, 0.0)
    server.handle(wire(msgs[0]), GCS, 0.0)
    bad = MissionItem.from_message(msgs[1])
    fields = {**bad.__dict__, **change}
    ((ack, _),) = server.handle(wire(MissionItem(**fields).to_message(1, 1)), GCS, 0.0)
    assert ack.type == result
    assert server.items == old


@pytest.mark.parametrize(("lat", "lon"), [(0.0, 0.0), (-90.0, 180.0), (54.52, 18.80)])
def test_a_waypoint_beyond_the_fence_is_refused_and_keeps_the_old_mission(lat, lon):
    """(0, 0), a ground station's unset position, is 6 000 km off; 0.2 deg of longitude is 12.9 km."""
    server = MissionServer(ORIGIN, max_distance_m=10_000.0)
    upload(server, [(10.0, 0.0)])
    old = list(server.items)
    msgs = items_for([(10.0, 0.0)])
    server.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, 2, 0)), GCS, 0.0)
    server.handle(wire(msgs[0]), GCS, 0.0)
    far = MissionItem(
        **{**MissionItem.from_message(msgs[1]).__dict__, "x": round(lat * 1e7), "y": round(lon * 1e7)}
    )
    ((ack, _),) = server.handle(wire(far.to_message(1, 1)), GCS, 0.0)
    assert ack.type == mavlink.MAV_MISSION_INVALID_PARAM5_X
    assert server.items == old
    # 9.9 km east is inside it.
    assert upload(server, [(0.0, 9_900.0)])[-1].type == mavlink.MAV_MISSION_ACCEPTED


def test_the_fence_is_checked_in_the_config_too(tmp_path):
    from autopilot.config import AutopilotConfig
    from drivers.errors import ConfigError

    bad = tmp_path / "bad.toml"
    for text in ("[mission]\nmax_distance_m = -1.0\n", "[mission]\ntrack = [[20000.0, 0.0]]\n"):
        bad.write_text(text)
        with pytest.raises(ConfigError, match="max_distance_m"):
            AutopilotConfig.load(bad)
    good = tmp_path / "good.toml"
    good.write_text("[mission]\nmax_distance_m = 30000.0\ntrack = [[20000.0, 0.0]]\n")
    assert AutopilotConfig.load(good).mission.max_distance_m == 30_000.0


def test_clear_and_set_current():
    server = MissionServer(ORIGIN)
    upload(server, [(10.0, 0.0), (20.0, 0.0)])
    ((cur, _),) = server.handle(wire(mavlink.MAVLink_mission_set_current_message(1, 1, 2)), GCS, 0.0)
    assert cur.get_type() == "MISSION_CURRENT" and cur.seq == 2
    assert cur.total == 2  # the items after home, so a companion sees the mission change
    ((ack, _),) = server.handle(wire(mavlink.MAVLink_mission_set_current_message(1, 1, 9)), GCS, 0.0)
    assert ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    ((ack, _),) = server.handle(wire(mavlink.MAVLink_mission_clear_all_message(1, 1, 0)), GCS, 0.0)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and server.items == []
    assert server.current_message().total == 0xFFFF  # no mission, as the field's definition says


def test_other_mission_types_are_unsupported():
    server = MissionServer(ORIGIN)
    msg = mavlink.MAVLink_mission_count_message(1, 1, 2, mavlink.MAV_MISSION_TYPE_FENCE)
    ((ack, _),) = server.handle(wire(msg), GCS, 0.0)
    assert ack.type == mavlink.MAV_MISSION_UNSUPPORTED


def test_qgc_wpl_file_round_trip(tmp_path):
    items = track_items([(60.0, 0.0), (110.0, 50.0)], ORIGIN)
    path = tmp_path / "m.waypoints"
    save(path, items)
    assert path.read_text().startswith("QGC WPL 110\n")
    assert load(path) == items


def test_unreadable_mission_file_gives_an_empty_mission(tmp_path):
    path = tmp_path / "m.waypoints"
    path.write_text("QGC WPL 110\n0\t0\t0\tgarbage\n")
    assert load(path) == []
