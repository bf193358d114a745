"""Exposure and who may command, over real sockets on 127.0.0.1 (and 127.0.0.2 as a stranger on the
same machine): udpout binds its own side and hears its peer only; udpin keeps a bounded set of peers
that expire; the sonar client takes echoes from its sonar only; commands from a system id other than
the ground station's are refused; one mission upload at a time."""

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.link_policy import Commanders
from autopilot.mission import MissionServer, Origin
from drivers.mavlink_port import open_endpoint
from drivers.ping360 import Ping360Client
from ukwial.stack import free_port

ARM = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


def packed(msg, sys_id=255, comp=190) -> bytes:
    return msg.pack(mavlink.MAVLink(None, srcSystem=sys_id, srcComponent=comp))


def sender(host="127.0.0.1") -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    return s


def test_udpout_binds_loopback_and_hears_its_peer_only():
    gcs = sender()
    ep = open_endpoint(f"udpout:127.0.0.1:{gcs.getsockname()[1]}")
    stranger = sender("127.0.0.2")
    try:
        assert ep.address[0] == "127.0.0.1"  # not 0.0.0.0
        ep.write(packed(mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3), 1, 1))
        _, vehicle = gcs.recvfrom(65535)
        stranger.sendto(packed(ARM), vehicle)
        gcs.sendto(packed(ARM), vehicle)
        time.sleep(0.01)
        got = ep.poll()
        assert [m.get_type() for m, _ in got] == ["COMMAND_LONG"]
        assert ep.dropped["foreign_sender"] == 1
    finally:
        ep.close()
        gcs.close()
        stranger.close()


def test_udpin_peers_are_bounded_and_expire():
    port = free_port()
    ep = open_endpoint(f"udpin:127.0.0.1:{port}", max_peers=4)
    ep.peer_timeout_s = 0.2
    senders = [sender() for _ in range(10)]
    try:
        for s in senders:
            s.sendto(packed(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), ("127.0.0.1", port))
        time.sleep(0.01)
        assert len(ep.poll()) == 4
        assert len(ep.peers) == 4 and ep.dropped["too_many_peers"] == 6
        time.sleep(0.3)  # the four fall silent
        senders[9].sendto(packed(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), ("127.0.0.1", port))
        time.sleep(0.01)
        assert len(ep.poll()) == 1
        assert list(ep.peers) == [senders[9].getsockname()]
    finally:
        ep.close()
        for s in senders:
            s.close()


def test_sonar_echoes_from_anywhere_else_are_dropped():
    sonar = sender()
    client = Ping360Client("127.0.0.1", sonar.getsockname()[1])
    stranger = sender("127.0.0.2")
    try:
        assert client._sock.getsockname()[0] == "127.0.0.1"
        stranger.sendto(b"BR\x00\x00", client._sock.getsockname())
        time.sleep(0.01)
        pings, _ = client.poll(time.monotonic(), None)
        assert pings == [] and client.rejected["foreign_sender"] == 1
    finally:
        client.close()
        sonar.close()
        stranger.close()


def test_only_the_ground_station_and_trusted_components_may_command():
    c = Commanders(245, 255, frozenset({(1, 196)}))
    assert c.may_change("COMMAND_LONG", 255, 190) and c.may_change("COMMAND_LONG", 245, 1)
    assert c.may_change("SET_POSITION_TARGET_LOCAL_NED", 1, 196)
    assert not c.may_change("COMMAND_LONG", 213, 1)
    assert not c.may_change("PARAM_SET", 1, 191) and not c.may_change("MISSION_CLEAR_ALL", 200, 1)
    assert c.may_change("HEARTBEAT", 213, 1) and c.may_change("PARAM_REQUEST_LIST", 213, 1)


def test_one_mission_upload_at_a_time():
    server = MissionServer(Origin(54.52, 18.60), 1, 1)
    a = mavlink.MAVLink_mission_count_message(1, 1, 3, 0)
    a._header.srcSystem, a._header.srcComponent = 255, 190
    b = mavlink.MAVLink_mission_count_message(1, 1, 2, 0)
    b._header.srcSystem, b._header.srcComponent = 255, 191
    ((req, _),) = server.handle(a, "peer-a", 0.0)
    assert req.get_type() == "MISSION_REQUEST_INT"
    ((ack, _),) = server.handle(b, "peer-b", 0.1)
    assert ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_DENIED
    assert server.upload is not None and server.upload.peer == "peer-a"


def test_tcpin_clients_are_bounded_and_one_more_is_closed():
    port = free_port()
    ep = open_endpoint(f"tcpin:127.0.0.1:{port}", max_peers=2)
    clients = []
    try:
        for _ in range(3):
            c = socket.create_connection(("127.0.0.1", port), timeout=2.0)
            clients.append(c)
            time.sleep(0.02)
            ep.poll()
        assert len(ep.clients) == 2 and ep.dropped["too_many_clients"] == 1
        assert clients[2].recv(16) == b""  # closed by the vehicle
        clients[0].sendall(packed(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        time.sleep(0.02)
        assert [m.get_type() for m, _ in ep.poll()] == ["HEARTBEAT"]  # the first two are served
        clients[0].close()
        time.sleep(0.02)
        ep.poll()  # a client that leaves frees its place
        c = socket.create_connection(("127.0.0.1", port), timeout=2.0)
        clients.append(c)
        time.sleep(0.02)
        ep.poll()
        assert len(ep.clients) == 2 and ep.dropped["too_many_clients"] == 1
    finally:
        ep.close()
        for c in clients:
            c.close()


def test_the_peer_timeout_comes_from_the_config():
    from autopilot.config import MavlinkSection

    with pytest.raises(ValueError, match="peer_timeout_s"):
        MavlinkSection(peer_timeout_s=0.0).validate()
    ep = open_endpoint(f"udpin:127.0.0.1:{free_port()}", max_peers=3, peer_timeout_s=5.0)
    try:
        assert ep.peer_timeout_s == 5.0 and ep.max_peers == 3
    finally:
        ep.close()


def test_a_tcpin_client_flooding_is_read_a_bounded_slice_per_poll_and_loses_nothing():
    import threading

    port = free_port()
    ep = open_endpoint(f"tcpin:127.0.0.1:{port}")
    c = socket.create_connection(("127.0.0.1", port), timeout=2.0)
    try:
        time.sleep(0.02)
        ep.poll()
        hb = packed(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        flood = hb * (1_000_000 // len(hb))  # 1 MB of heartbeats, 15 times the budget
        sender = threading.Thread(target=c.sendall, args=(flood,), daemon=True)
        sender.start()
        got, polls, biggest = 0, 0, 0
        deadline = time.monotonic() + 30
        while got < len(flood) // len(hb) and time.monotonic() < deadline:
            before = ep.received
            got += len(ep.poll())
            polls += 1
            biggest = max(biggest, (ep.received - before) * len(hb))
        sender.join(5)
        assert got == len(flood) // len(hb)  # nothing lost: TCP held the rest back
        assert biggest <= ep.max_client_bytes + len(hb)  # a frame split across two polls
        assert polls >= len(flood) // ep.max_client_bytes
    finally:
        c.close()
        ep.close()
