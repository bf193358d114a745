"""The Ping360-protocol client and detector: golden round trip with bluerobotics-ping, bad input counted
per reason before anything reaches the tracker, CFAR on synthetic lines."""

import math
import socket
import time

import numpy as np
import pytest
from brping import definitions
from brping.pingmessage import PingMessage, PingParser

from drivers.ping360 import (
    DetectorParams,
    Ping,
    Ping360Client,
    Pose,
    SonarProfile,
    cfar,
    cluster,
    transducer_request,
    whole_messages,
)
from sitl.sonar import device_data


def parse(data: bytes) -> PingMessage:
    p = PingParser()
    for b in data:
        if p.parse_byte(b) == PingParser.NEW_MESSAGE:
            return p.rx_msg
    raise AssertionError("no message")


def test_transducer_request_is_a_valid_ping360_message():
    prof = SonarProfile()
    m = parse(transducer_request(prof, -30))
    assert m.message_id == definitions.PING360_TRANSDUCER
    assert m.angle == 370 and m.transmit == 1 and m.number_of_samples == 1200
    # 1200 samples over 120 m: 2 R / c / N = 133.3 us = 5333 ticks of 25 ns.
    assert m.sample_period == 5333 and prof.sample_m == pytest.approx(0.1, abs=1e-3)


class FakeSonar:
    """A UDP peer on loopback that answers with whatever the test gives it."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]

    def request(self):
        data, peer = self.sock.recvfrom(65535)
        return parse(data), peer

    def close(self):
        self.sock.close()


@pytest.fixture
def rig():
    sonar = FakeSonar()
    client = Ping360Client("127.0.0.1", sonar.port)
    yield sonar, client
    client.close()
    sonar.close()


def pose(t):
    return Pose(t, 0.0, 0.0, 0.0)


def poll_until(client, t, n=50):
    out = []
    for _ in range(n):
        pings, _ = client.poll(0.0, pose(t))
        out += pings
        if out:
            break
    return out


def test_round_trip_and_bad_input_counted_per_reason(rig):
    sonar, client = rig
    client.poll(0.0, pose(1.0))
    req, peer = sonar.request()
    good = device_data(req.angle, bytes(1200), req)
    # Garbage, a truncated frame, a corrupted checksum, an unexpected message, a wrong length.
    sonar.sock.sendto(b"\x00\x01garbage", peer)
    sonar.sock.sendto(good[:40], peer)
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    sonar.sock.sendto(bytes(bad), peer)
    other = PingMessage(definitions.PING360_TRANSDUCER)
    sonar.sock.sendto(bytes(other.pack_msg_data()), peer)
    short = device_data(req.angle, bytes(100), req)
    sonar.sock.sendto(short, peer)
    pings = poll_until(client, 1.0)
    assert pings == []
    assert client.rejected["unexpected_message"] == 1
    assert client.rejected["wrong_length"] == 1
    assert client.rejected["bad_frame"] >= 1
    # The next request (sent with the pose at t = 1.0) gets a good answer, and it comes through.
    req, peer = sonar.request()
    sonar.sock.sendto(device_data(req.angle, bytes(range(256)) * 4 + bytes(176), req), peer)
    (ping,) = poll_until(client, 2.0)
    assert ping.stamp_s == 1.0 and len(ping.samples) == 1200 and ping.samples[255] == 255
    # That poll sent the next request with the pose at t = 2.0; answer it.
    req, peer = sonar.request()
    sonar.sock.sendto(device_data(req.angle, bytes(1200), req), peer)
    (ping,) = poll_until(client, 1.5)  # ... and this poll's request carries an older pose
    assert ping.stamp_s == 2.0
    req, peer = sonar.request()
    sonar.sock.sendto(device_data(req.angle, bytes(1200), req), peer)
    assert poll_until(client, 1.6, n=20) == []
    assert client.rejected["bad_pose"] == 1  # ping times out of order never reach the tracker


def test_a_flood_is_bounded_per_poll_and_an_oversize_datagram_never_parsed(rig):
    sonar, client = rig
    client.max_datagrams_per_poll = 4
    client.poll(0.0, pose(1.0))
    req, peer = sonar.request()
    for _ in range(10):
        sonar.sock.sendto(b"\x00" * 5000, peer)  # each over any Ping360 message
    time.sleep(0.05)
    assert client.poll(0.0, pose(1.0)) == ([], False)
    assert client.rejected["oversize_datagram"] == 4  # the poll's budget, the rest left queued
    assert client.rejected["bad_frame"] == 0  # dropped unread, not fed byte by byte to the parser
    for _ in range(3):
        client.poll(0.0, pose(1.0))
    assert client.rejected["oversize_datagram"] == 10
    # The sonar's answer after the flood still comes through.
    sonar.sock.sendto(device_data(req.angle, bytes(1200), req), peer)
    (ping,) = poll_until(client, 1.0)
    assert ping.stamp_s == 1.0


def test_an_unanswered_beam_is_asked_again_before_it_is_given_up(rig):
    sonar, client = rig
    client.poll(0.0, pose(1.0))
    first, peer = sonar.request()
    angles = [first.angle]
    for k in range(1, 4):  # each poll after the 1 s timeout, nothing answered
        client.poll(1.5 * k, pose(1.0 + k))
        req, peer = sonar.request()
        angles.append(req.angle)
    # Asked three times (twice again), then the next beam.
    assert angles[:3] == [first.angle] * 3 and angles[3] != first.angle
    assert client.rejected["timeout"] == 3 and client.rejected["beam_lost"] == 1
    # A beam answered on its second asking: no loss, and the retries start afresh for the next.
    client.poll(6.0, pose(5.0))
    again, peer = sonar.request()
    assert again.angle == req.angle
    sonar.sock.sendto(device_data(again.angle, bytes(1200), again), peer)
    (ping,) = poll_until(client, 6.0)
    assert ping.stamp_s == 5.0 and client.rejected["beam_lost"] == 1 and client._retries == 0


def test_wrong_angle_and_unrequested_answers(rig):
    sonar, client = rig
    client.poll(0.0, pose(1.0))
    req, peer = sonar.request()
    wrong = device_data((req.angle + 7) % 400, bytes(1200), req)
    sonar.sock.sendto(wrong, peer)
    assert poll_until(client, 1.0, n=20) == []
    assert client.rejected["wrong_angle"] == 1


def line_with_echo(at_m, level, sample_m=0.1, n=1200, seed=0):
    rng = np.random.default_rng(seed)
    x = 10 * rng.rayleigh(1 / math.sqrt(math.pi / 2), n)
    r = (np.arange(n) + 0.5) * sample_m
    return x + level * np.exp(-0.5 * ((r - at_m) / 0.75) ** 2)


def test_cfar_finds_the_echo_and_not_the_speckle():
    ping = Ping(0.0, 0.1, line_with_echo(63.0, 120.0), 0.1, pose(0.0))
    echoes = cfar(ping, DetectorParams())
    assert len(echoes) == 1 and echoes[0].range_m == pytest.approx(63.0, abs=0.3)
    quiet = Ping(0.0, 0.1, line_with_echo(63.0, 0.0, seed=4), 0.1, pose(0.0))
    assert cfar(quiet, DetectorParams()) == []


def test_clustering_joins_neighbouring_beams():
    prof = SonarProfile()
    step = prof.step_grad * 2 * math.pi / 400
    echoes = []
    for k, level in enumerate((60.0, 140.0, 70.0)):
        ping = Ping(
            float(k), 0.5 + k * step, line_with_echo(40.0 + 0.1 * k, level, seed=k), 0.1, pose(float(k))
        )
        echoes += cfar(ping, DetectorParams())
    (d,) = cluster(echoes, prof, DetectorParams())
    assert d.beams == 3 and d.bearing_rad == pytest.approx(0.5 + step, abs=0.3 * step)
    assert d.range_m == pytest.approx(40.1, abs=0.3)


def sweep(sonar, client, t=1.0):
    """Answer requests until the client reports a sweep's end; the requested angles, signed."""
    angles = []
    client.poll(0.0, pose(t))
    for _ in range(400):
        req, peer = sonar.request()
        angles.append((req.angle + 200) % 400 - 200)
        sonar.sock.sendto(device_data(req.angle, bytes(1200), req), peer)
        swept = False
        for _ in range(50):
            pings, swept = client.poll(0.0, pose(t))
            if pings:
                break
        if swept:
            return angles
    raise AssertionError("no sweep end")


def test_steering_moves_the_next_sweep_and_stops_short_of_the_stern(rig):
    sonar, client = rig
    angles = set(client.profile.angles())
    assert set(sweep(sonar, client)) == angles
    # 50 gradians to starboard: the sweep under way (its first request is out) finishes as it was.
    client.steer(math.radians(45.0))
    # (Back and forth: a sweep after the first starts a step in from the end the last one ended at.)
    assert set(sweep(sonar, client)) <= angles
    third = sweep(sonar, client)
    assert set(third) <= {a + 50 for a in angles} and len(third) == len(angles) - 1
    assert client.swept_centre_rad == pytest.approx(math.radians(45.0))
    client.steer(math.radians(170.0))  # clamped: the sector's edge stays a step short of the stern
    sweep(sonar, client)
    third = sweep(sonar, client)
    assert max(third) <= 200 - client.profile.step_grad and max(third) > max(angles) + 120
    client.steer(math.nan)
    assert client.rejected["bad_steer"] == 1


def test_a_full_circle_sweep_pings_every_bearing_once_then_sectors_resume(rig):
    sonar, client = rig
    sweep(sonar, client)
    client.steer(0.0, full_circle=True)
    sweep(sonar, client)  # the sweep under way when it was asked for
    circle = sweep(sonar, client)
    step = client.profile.step_grad
    assert client.swept_circle and len(circle) == len(set(circle)) == 400 // step + (400 % step > 0)
    assert {a % 400 for a in circle} == {a % 400 for a in range(-200, 200, step)}
    client.steer(0.0)
    sweep(sonar, client)  # the circle under way when the sector was asked for
    sector = sweep(sonar, client)
    assert not client.swept_circle and set(sector) <= set(client.profile.angles())


def test_only_whole_ping_messages_reach_the_parser():
    """A datagram is screened whole (start bytes, length, checksum) before brping parses it a byte
    at a time, so garbage from the sonar's own address costs a sum per datagram."""
    req = parse(transducer_request(SonarProfile(), 10))
    good = device_data(req.angle, bytes(1200), req)
    assert whole_messages(good) and whole_messages(good + good)
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    for data in (b"", good[:40], bytes(bad), good + b"\0", b"BR" + bytes(8), b"xx" + good[2:]):
        assert not whole_messages(data) or data == b""
    assert whole_messages(b"")  # nothing to parse is not a bad frame; recvfrom never gives it
    shaped = b"BR" + (1190).to_bytes(2, "little") + (2300).to_bytes(2, "little") + bytes(1192)
    assert not whole_messages(shaped)  # a device_data header around a wrong checksum
