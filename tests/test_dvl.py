"""The Water Linked DVL-A50 JSON protocol: golden reports, bad input counted, the TCP client."""

import json
import socket
import threading
import time

import pytest

from drivers.dvl import (
    DvlClient,
    DvlDeadReckoning,
    DvlParseError,
    DvlVelocity,
    dead_reckoning_report,
    parse_report,
    velocity_report,
)

# As documented by Water Linked for protocol json_v3.1.
GOLDEN_VELOCITY = (
    '{"time": 106.39, "vx": -3.7e-05, "vy": 5.4e-05, "vz": 2.7e-05, "fom": 0.00037, '
    '"covariance": [[1e-7, 0, 0], [0, 1e-7, 0], [0, 0, 1e-8]], "altitude": 0.4292, '
    '"transducers": [{"id": 0, "velocity": 0.0, "distance": 0.5, "rssi": -30.5, "nsd": -88.0, '
    '"beam_valid": true}], '
    '"velocity_valid": true, "status": 0, "time_of_validity": 1638191471563017, '
    '"time_of_transmission": 1638191471752336, "format": "json_v3.1", "type": "velocity"}'
)
GOLDEN_DEAD_RECKONING = (
    '{"ts": 49056.809, "x": 12.4, "y": 64.1, "z": 1.65, "std": 0.498, "roll": 0.57, "pitch": 1.81, '
    '"yaw": 152.9, "type": "position_local", "status": 0, "format": "json_v3.1"}'
)


def test_golden_velocity_report():
    r = parse_report(GOLDEN_VELOCITY)
    assert isinstance(r, DvlVelocity)
    assert r.vx_mps == pytest.approx(-3.7e-05) and r.valid and r.stamp_s == pytest.approx(1638191471.563017)


def test_golden_dead_reckoning_report():
    r = parse_report(GOLDEN_DEAD_RECKONING)
    assert isinstance(r, DvlDeadReckoning)
    assert r.x_m == pytest.approx(12.4) and r.yaw_rad == pytest.approx(2.6686, abs=1e-3)


def test_our_encoder_round_trips():
    v = DvlVelocity(12.5, 1.0, -0.2, 0.01, 0.006, True, 8.0)
    assert parse_report(velocity_report(v, transmit_s=12.51, sigma_mps=0.003)) == v
    d = DvlDeadReckoning(3.0, 1.0, 2.0, 0.0, 0.1, 0.5)
    assert parse_report(dead_reckoning_report(d)) == d


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"{not json", "bad_json"),
        (b"\xff\xfe", "bad_json"),
        (b"[1, 2]", "bad_json"),
        (GOLDEN_VELOCITY.replace('"vx": -3.7e-05', '"vx": NaN').encode(), "non_finite"),
        (GOLDEN_VELOCITY.replace('"vx": -3.7e-05', '"vx": 99.0').encode(), "out_of_range"),
        (GOLDEN_VELOCITY.replace('"fom": 0.00037, ', "").encode(), "missing_field"),
        (
            GOLDEN_VELOCITY.replace('"velocity_valid": true', '"velocity_valid": "yes"').encode(),
            "missing_field",
        ),
    ],
)
def test_bad_reports_raise_with_a_reason(line, reason):
    with pytest.raises(DvlParseError) as err:
        parse_report(line)
    assert err.value.reason == reason


def test_other_report_types_are_ignored():
    assert parse_report(json.dumps({"type": "response", "success": True})) is None


def _connected() -> tuple[socket.socket, DvlClient, socket.socket]:
    """A DVL server on loopback, a client connected to it, and the server's end of the link."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    client = DvlClient("127.0.0.1", server.getsockname()[1])
    client.poll(time.monotonic())
    conn, _ = server.accept()
    return server, client, conn


def test_client_reads_lines_over_tcp_and_counts_garbage():
    server, client, conn = _connected()
    try:
        conn.sendall(GOLDEN_VELOCITY.encode() + b"\n{garbage\n" + GOLDEN_DEAD_RECKONING.encode()[:40])
        reports = []
        deadline = time.monotonic() + 5
        while len(reports) < 1 and time.monotonic() < deadline:
            reports += client.poll(time.monotonic())
        conn.sendall(GOLDEN_DEAD_RECKONING.encode()[40:] + b"\n")
        while len(reports) < 2 and time.monotonic() < deadline:
            reports += client.poll(time.monotonic())
        assert [type(r) for r in reports] == [DvlVelocity, DvlDeadReckoning]
        assert client.rejected["bad_json"] == 1
        conn.close()
        while client.connected and time.monotonic() < deadline:
            client.poll(time.monotonic())
        assert not client.connected  # the peer closed; the client will reconnect later
    finally:
        client.close()
        server.close()


def test_an_over_long_line_is_dropped_as_it_streams_past_and_the_next_line_is_read():
    good = GOLDEN_VELOCITY.encode()
    client = DvlClient("127.0.0.1", max_line=len(good) + 10)
    # Split across chunks: counted once, never assembled, and the line after it is whole.
    assert client._lines(b"x" * 60) == []
    assert client._lines(b"x" * 600) == [] and client.rejected["line_too_long"] == 1
    assert len(client._buffer) == 0 and client._discarding
    assert client._lines(b"x" * 600 + b"\n" + good[:50]) == []
    assert client._lines(good[50:] + b"\n") == [good]
    # Whole inside one chunk, between two good lines: the same.
    assert client._lines(good + b"\n" + b"y" * 5000 + b"\n" + good + b"\n") == [good, good]
    assert client.rejected["line_too_long"] == 2 and not client._discarding


def test_an_8_mb_line_over_tcp_is_read_a_bounded_slice_per_poll():
    server, client, conn = _connected()
    try:
        flood = b"z" * (8 << 20) + b"\n" + GOLDEN_VELOCITY.encode() + b"\n"
        sender = threading.Thread(target=conn.sendall, args=(flood,))
        sender.start()
        reports, polls = [], 0
        deadline = time.monotonic() + 30
        while not reports and time.monotonic() < deadline:
            reports += client.poll(time.monotonic())
            polls += 1
            assert client.last_poll_bytes <= client.max_poll_bytes
            assert len(client._buffer) <= client.max_line
        sender.join(5)
        assert [type(r) for r in reports] == [DvlVelocity]
        assert client.rejected["line_too_long"] == 1
        assert polls >= len(flood) // client.max_poll_bytes
        conn.close()
    finally:
        client.close()
        server.close()
