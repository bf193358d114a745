"""The SITL sonar: physical timing, echoes where the contacts are, and the automatic scan."""

import math
import socket
import time

import numpy as np
import pytest
from brping import definitions
from brping.pingmessage import PingMessage, PingParser

from drivers.ping360 import SonarProfile, transducer_request
from sitl.contacts import ContactSpec, Manoeuvre, contact_state
from sitl.scenario import SonarSpec
from sitl.sonar import SonarServer


@pytest.fixture
def sonar():
    srv = SonarServer(SonarSpec(port=0), np.random.default_rng(2))
    srv.open()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    yield srv, sock
    srv.close()
    sock.close()


def replies(sock) -> list:
    out = []
    p = PingParser()
    while True:
        try:
            data = sock.recv(65535)
        except BlockingIOError:
            return out
        for b in data:
            if p.parse_byte(b) == PingParser.NEW_MESSAGE:
                out.append(p.rx_msg)


def test_reply_waits_for_the_round_trip_and_shows_the_contact(sonar):
    srv, sock = sonar
    prof = SonarProfile()
    contact = contact_state(ContactSpec(1, 60.0, 0.0, radius_m=1.5), 0.0)
    sock.sendto(transducer_request(prof, 0), ("127.0.0.1", srv.port))
    own = np.zeros(3)
    time.sleep(0.05)
    srv.serve(0.0, own, [contact])
    srv.serve(0.15, own, [contact])  # 2 x 120 m / 1500 m/s = 0.16 s: not yet
    assert replies(sock) == []
    srv.serve(0.161, own, [contact])
    (m,) = replies(sock)
    assert m.message_id == definitions.PING360_DEVICE_DATA and m.angle == 0 and m.number_of_samples == 1200
    data = np.frombuffer(bytes(m.data), dtype=np.uint8)
    peak_m = (int(np.argmax(data)) + 0.5) * prof.sample_m
    assert peak_m == pytest.approx(60.0 - 0.75, abs=1.5)  # the near face of a 1.5 m body


def test_auto_transmit_scans_until_motor_off(sonar):
    srv, sock = sonar
    prof = SonarProfile()
    m = PingMessage(definitions.PING360_AUTO_TRANSMIT)
    m.mode, m.gain_setting, m.transmit_duration = 1, 1, 100
    m.sample_period, m.transmit_frequency, m.number_of_samples = prof.sample_period_ticks, 750, 1200
    m.start_angle, m.stop_angle, m.num_steps, m.delay = 390, 10, 5, 0
    sock.sendto(bytes(m.pack_msg_data()), ("127.0.0.1", srv.port))
    time.sleep(0.05)
    angles = []
    for k in range(200):
        srv.serve(0.02 * k, np.zeros(3), [])
        angles += [r.angle for r in replies(sock)]
    assert all(r in (390, 395, 0, 5, 10) for r in angles) and len(angles) >= 15
    assert angles[:6] == [390, 395, 0, 5, 10, 390]
    off = PingMessage(definitions.PING360_MOTOR_OFF)
    sock.sendto(bytes(off.pack_msg_data()), ("127.0.0.1", srv.port))
    time.sleep(0.05)
    for k in range(200, 230):
        srv.serve(0.02 * k, np.zeros(3), [])
    replies(sock)
    for k in range(230, 260):
        srv.serve(0.02 * k, np.zeros(3), [])
    assert replies(sock) == []


def test_contact_manoeuvres_are_piecewise_straight():
    spec = ContactSpec(
        1,
        0.0,
        0.0,
        course_deg=0.0,
        speed_mps=1.0,
        manoeuvres=[Manoeuvre(10.0, course_deg=90.0), Manoeuvre(20.0, speed_mps=2.0)],
    )
    s = contact_state(spec, 25.0)
    assert (s.north_m, s.east_m) == pytest.approx((10.0, 10.0 + 2.0 * 5.0))
    assert s.course_rad == pytest.approx(math.pi / 2) and s.speed_mps == 2.0


def test_a_reopened_sonar_answers_on_the_port_it_had():
    """Found by the soak: on an ephemeral port (port 0), a sonar closed and opened again (the
    sonar-loss fault) came back on another port, so the autopilot's requests never reached it."""
    srv = SonarServer(SonarSpec(port=0), np.random.default_rng(2))
    srv.open()
    first = srv.port
    srv.close()
    srv.open()
    try:
        assert srv.port == first
    finally:
        srv.close()
