"""MAVLink 2 signing at the link's edge, over real UDP sockets on 127.0.0.1: the cases A1-A13 of
SAFETY-CASES.md that are about the wire, and B7 (nothing dangerous forwarded). A6 and A7 are run
beside stock pymavlink's own check, to show why ours is needed."""

import os
import resource
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.link import Router
from drivers.errors import ConfigError
from drivers.mavlink_port import open_endpoint
from drivers.mavlink_signing import MAX_STREAMS, NEW_STREAM_WINDOW, Signing, clock_timestamp, load_key
from ukwial.stack import free_port

KEY = bytes(range(32))
OTHER = bytes(32 * [7])


def codec(sys_id=255, comp=190, key=KEY, link_id=1, timestamp=None):
    c = mavlink.MAVLink(None, srcSystem=sys_id, srcComponent=comp)
    if key is not None:
        c.signing.secret_key, c.signing.sign_outgoing, c.signing.link_id = key, True, link_id
        c.signing.timestamp = clock_timestamp() if timestamp is None else timestamp
    return c


def arm(c) -> bytes:
    data = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    out = data.pack(c)
    c.seq = (c.seq + 1) % 256
    return out


class Link:
    """A Router on udpin:127.0.0.1 with signing, a second forwarding endpoint, and a sender socket."""

    def __init__(self, tmp_path, key=KEY, forward=True):
        self.port, self.other_port = free_port(), free_port()
        a, b = f"udpin:127.0.0.1:{self.port}", f"udpin:127.0.0.1:{self.other_port}"
        self.router = Router(
            [open_endpoint(a), open_endpoint(b)],
            1,
            1,
            signing=Signing(key, store=tmp_path / "signing_timestamp"),
            forwarding=frozenset({a, b}) if forward else frozenset(),
        )
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.setblocking(False)
        # The listener is a peer of the second endpoint: whatever is forwarded reaches it.
        self.listener.sendto(arm(codec(sys_id=200, comp=1)), ("127.0.0.1", self.other_port))
        self.router.poll()

    def send(self, data: bytes) -> list:
        self.tx.sendto(data, ("127.0.0.1", self.port))
        time.sleep(0.002)
        return [m for m, _ in self.router.poll()]

    def forwarded(self) -> list[bytes]:
        out = []
        while True:
            try:
                out.append(self.listener.recv(65535))
            except BlockingIOError:
                return out

    def close(self):
        self.router.close()
        self.tx.close()
        self.listener.close()


@pytest.fixture
def link(tmp_path):
    lk = Link(tmp_path)
    yield lk
    lk.close()


def test_a1_unsigned_command_rejected_and_not_forwarded(link):
    before = link.router.signing.counters.rejected
    assert link.send(arm(codec(key=None))) == []
    setpoint = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 7, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0
    )
    assert link.send(setpoint.pack(codec(key=None))) == []
    assert link.router.signing.counters.rejected == before + 2
    assert link.forwarded() == []


def test_signed_command_accepted(link):
    (m,) = link.send(arm(codec()))
    assert m.get_type() == "COMMAND_LONG" and link.router.signing.counters.good >= 1


def test_a2_replay_rejected(link):
    packet = arm(codec())
    assert len(link.send(packet)) == 1
    for _ in range(3):  # +0.1 s, +1 s, ... the same bytes: the stream's timestamp is not later
        time.sleep(0.1)
        assert link.send(packet) == []


def test_a3_wrong_key_rejected(link):
    bad = link.router.signing.counters.bad
    assert link.send(arm(codec(key=OTHER))) == []
    assert link.router.signing.counters.bad == bad + 1


def test_a4_mavlink1_rejected(link):
    c = codec(key=None)
    data = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    assert link.send(data.pack(c, force_mavlink1=True)) == []


def test_a5_new_stream_window(link):
    local = link.router.signing.timestamp
    assert link.send(arm(codec(comp=191, timestamp=local - NEW_STREAM_WINDOW - 100_000))) == []  # 61 s
    assert len(link.send(arm(codec(comp=192, timestamp=local - NEW_STREAM_WINDOW + 100_000)))) == 1  # 59 s


def test_a6_forged_future_timestamp_locks_out_stock_pymavlink_not_us(link):
    gcs = codec()
    forged = codec(key=OTHER, timestamp=2**48 - 1)  # the GCS's (link, sys, comp), a bad signature
    forged_packet = arm(forged)
    first, second = arm(gcs), arm(gcs)
    # Stock pymavlink 2.4.50, judging the same three packets with the key.
    stock = mavlink.MAVLink(None)
    stock.signing.secret_key = KEY
    stock.signing.timestamp = clock_timestamp()
    stock.parse_buffer(first)
    with pytest.raises(mavlink.MAVError):
        stock.parse_buffer(forged_packet)
    with pytest.raises(mavlink.MAVError):  # locked out: the forged timestamp was recorded first
        stock.parse_buffer(second)
    # Ours.
    assert len(link.send(first)) == 1
    streams = dict(link.router.signing.streams)
    assert link.send(forged_packet) == []
    assert dict(link.router.signing.streams) == streams
    assert len(link.send(second)) == 1


def test_a7_forged_flood_keeps_the_stream_table_bounded(link):
    import random

    rng = random.Random(7)
    stock = mavlink.MAVLink(None)
    stock.signing.secret_key = KEY
    stock.signing.timestamp = clock_timestamp()
    stock.robust_parsing = True
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    sent = 0
    for _ in range(100):
        batch = []
        for _ in range(1000):
            c = codec(
                sys_id=rng.randrange(1, 256), comp=rng.randrange(256), key=OTHER, link_id=rng.randrange(256)
            )
            c.signing.timestamp = rng.randrange(2**48)
            batch.append(arm(c))
        for packet in batch[:50]:
            stock.parse_buffer(packet)
        for packet in batch:
            link.tx.sendto(packet, ("127.0.0.1", link.port))
            sent += 1
            if sent % 200 == 0:
                link.router.poll()
        link.router.poll()
    link.router.poll()
    rss_growth_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0
    print(
        f"stock pymavlink streams after 5000 forged: {len(stock.signing.stream_timestamps)}; "
        f"ours after {sent}: {len(link.router.signing.streams)}; RSS growth {rss_growth_kb} kB"
    )
    assert len(stock.signing.stream_timestamps) > 4000
    assert len(link.router.signing.streams) <= MAX_STREAMS
    assert rss_growth_kb < 5 * 1024
    t0 = time.perf_counter()
    assert len(link.send(arm(codec()))) == 1  # a legitimate command still goes through
    assert time.perf_counter() - t0 < 0.05


def test_stream_table_never_exceeds_64_even_for_good_packets(link):
    for comp in range(100):
        link.send(arm(codec(comp=comp)))
    assert len(link.router.signing.streams) == MAX_STREAMS


def test_a8_unknown_message_id_dropped_before_any_handler(link):
    c = codec()
    good = bytearray(arm(c))
    # A frame of msgid 60000 (not in the dialect) with a valid-looking layout.
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")
    assert link.send(bytes(unknown)) == []
    assert link.router.endpoints[0].dropped["unknown_msgid"] == 1
    assert link.forwarded() == []


def test_a9_signing_survives_a_codec_reset(link):
    packet = arm(codec())
    assert len(link.send(packet)) == 1
    link.send(b"\xfd\x09\x01\x00\x00")  # a truncated datagram: the peer's codec is replaced
    assert link.router.endpoints[0].dropped["truncated"] >= 1
    assert link.send(packet) == []  # the replay is still refused
    assert link.send(arm(codec(key=None))) == []
    assert link.router.signing.key == KEY


def test_a10_radio_status_may_be_unsigned_heartbeat_not(link):
    radio = mavlink.MAVLink_radio_status_message(200, 190, 0, 0, 50, 0, 0).pack(codec(sys_id=51, key=None))
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(codec(key=None))
    assert [m.get_type() for m in link.send(radio)] == ["RADIO_STATUS"]
    assert link.send(hb) == []
    assert link.router.signing.counters.unsigned == 1


def test_a11_outgoing_signed_and_increasing_across_restarts(tmp_path, monkeypatch):
    store = tmp_path / "signing_timestamp"
    stamps = []
    real_time = time.time
    for restart in range(3):
        if restart == 2:
            monkeypatch.setattr(time, "time", lambda: real_time() - 3600.0)  # the clock set back 1 h
        s = Signing(KEY, store=store)
        c = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        s.arm_codec(c)
        for _ in range(5):
            s.before_send(c)
            packet = mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 4, 3).pack(c)
            s.after_send(c)
            assert packet[2] & mavlink.MAVLINK_IFLAG_SIGNED
            stamps.append(int.from_bytes(packet[-12:-6], "little"))
        if restart == 0:
            s.close()  # a clean stop; the next is a power cut (nothing stored since boot)
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)


def test_a12_setup_signing_never_forwarded(link):
    msg = mavlink.MAVLink_setup_signing_message(42, 1, list(OTHER), 0)
    assert link.send(msg.pack(codec())) == []  # for system 42: not ours, and not passed on
    assert link.router.dropped["not_forwarded"] == 1 and link.forwarded() == []


def test_b7_reboot_serial_and_ftp_never_forwarded(link):
    c = codec()
    reboot = mavlink.MAVLink_command_long_message(
        42, 1, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 42, 24, 71, 0, 0, 0, 0
    )
    serial = mavlink.MAVLink_serial_control_message(0, 0, 0, 0, 0, [0] * 70)
    ftp = mavlink.MAVLink_file_transfer_protocol_message(0, 42, 1, [0] * 251)
    ok = mavlink.MAVLink_command_long_message(42, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
    for m in (reboot, serial, ftp):
        link.send(m.pack(c))
    assert link.forwarded() == []
    assert link.router.dropped["not_forwarded"] == 3
    link.send(ok.pack(c))
    time.sleep(0.01)
    assert len(link.forwarded()) == 1  # forwarding itself works


def test_a_message_for_another_component_of_ours_is_forwarded_and_one_for_us_is_not(link):
    """A ground station's PARAM_SET for a companion (component 196 of our system) goes on to it, as
    ArduPilot routes by component; one for our own component stays here."""
    c = codec()
    for comp in (196, 1):
        msg = mavlink.MAVLink_param_set_message(1, comp, b"AVD_ENABLE", 1.0, mavlink.MAV_PARAM_TYPE_INT32)
        assert len(link.send(msg.pack(c))) == 1  # ours to see either way (the core checks the component)
        c.seq = (c.seq + 1) % 256
    time.sleep(0.01)
    got = [m for raw in link.forwarded() for m in mavlink.MAVLink(None).parse_buffer(raw) or []]
    assert [m.target_component for m in got] == [196]


def test_forwarding_is_off_unless_configured(tmp_path):
    lk = Link(tmp_path, forward=False)
    try:
        ok = mavlink.MAVLink_command_long_message(42, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
        lk.send(ok.pack(codec()))
        time.sleep(0.01)
        assert lk.forwarded() == [] and lk.router.forwarded == 0
    finally:
        lk.close()


def test_key_file_formats(tmp_path):
    raw, hexed, bad = tmp_path / "raw", tmp_path / "hex", tmp_path / "bad"
    raw.write_bytes(KEY)
    hexed.write_text(KEY.hex() + "\n")
    bad.write_text("not a key")
    assert load_key(raw) == KEY == load_key(hexed)
    with pytest.raises(ConfigError) as err:
        load_key(bad)
    assert "not a key" not in str(err.value)
    with pytest.raises(ConfigError):
        load_key(tmp_path / "missing")
    os.chmod(raw, 0o600)


def test_b9_flood_of_valid_signed_messages_is_bounded_and_accounted(link):
    """Ten rounds of 3 000 signed requests at once (far above any ground station's rate), one poll
    each: a poll returns at most its queue's worth, the newest; every datagram is returned or
    counted (our queue's overflow, or the kernel's full buffer, whose count Linux hands over with a
    later datagram); memory stays flat."""
    ep = link.router.endpoints[0]
    gcs = codec(comp=195)
    handled, rss0 = 0, None
    for round_ in range(10):
        for i in range(3000):
            m = mavlink.MAVLink_param_request_read_message(1, 1, b"", i)
            link.tx.sendto(m.pack(gcs), ("127.0.0.1", link.port))
        time.sleep(0.02)
        got = [m for m, _ in link.router.poll()]
        assert len(got) <= ep.max_datagrams
        handled += len(got)
        if ep.dropped["input_overflow"]:
            assert got[-1].param_index == max(m.param_index for m in got)  # the newest kept
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        rss0 = rss if round_ == 1 else rss0
    last = mavlink.MAVLink_param_request_read_message(1, 1, b"", 0)
    handled += len(link.send(last.pack(gcs)))  # it carries the kernel's last drop count
    counted = ep.dropped["input_overflow"] + ep.dropped["kernel_overflow"]
    print(f"handled {handled}, drops {dict(ep.dropped)}")
    assert handled + counted == 30_001
    assert rss - rss0 < 5 * 1024  # kB, after the first rounds warmed up
    # Our own queue, smaller than the kernel's buffer: the oldest give way, counted.
    ep.max_datagrams = 50
    for i in range(200):
        link.tx.sendto(
            mavlink.MAVLink_param_request_read_message(1, 1, b"", i).pack(gcs), ("127.0.0.1", link.port)
        )
    time.sleep(0.02)
    got = [m.param_index for m, _ in link.router.poll()]
    assert got == list(range(150, 200)) and ep.dropped["input_overflow"] == 150
