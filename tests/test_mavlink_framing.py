"""SAFETY-CASES B4: the same stream in any chunking decodes the same; damage costs the damaged frame only."""

from __future__ import annotations

import random
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.mavlink_framing import Framer, make_codec
from drivers.mavlink_port import open_endpoint
from ukwial.stack import free_port


def stream(n: int = 300, seed: int = 1) -> list[bytes]:
    """Packed frames of several kinds and lengths, MAVLink 2 and 1, some with start bytes inside."""
    rng = random.Random(seed)
    v2 = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    v1 = mavlink.MAVLink(None, srcSystem=254, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    frames = []
    for i in range(n):
        kind = i % 5
        if kind == 0:
            msg = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
        elif kind == 1:
            msg = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0xFD, 0xFE, 0, 0, 0, 0)
        elif kind == 2:
            text = bytes(rng.choice(b"\xfd\xfeabc ") for _ in range(rng.randint(1, 50)))
            msg = mavlink.MAVLink_statustext_message(6, text)
        elif kind == 3:
            msg = mavlink.MAVLink_param_value_message(b"AVD_DB", rng.uniform(-1e3, 1e3), 9, 80, i)
        else:
            msg = mavlink.MAVLink_manual_control_message(1, rng.randint(-1000, 1000), 0, 500, 0, 0)
        codec = v1 if i % 7 == 3 else v2
        frames.append(bytes(msg.pack(codec)))
        codec.seq = (codec.seq + 1) % 256
    return frames


# A plausible header: MAVLink 2, no flags, HEARTBEAT's id, claiming 240 bytes of payload.
FALSE_START = bytes([0xFD, 0xF0, 0, 0, 0, 255, 190, 0, 0, 0])


def decoded(framer: Framer, chunks, *, dt: float = 0.001) -> list[bytes]:
    out = []
    for k, chunk in enumerate(chunks):
        out += [bytes(m.get_msgbuf()) for m in framer.feed(chunk, k * dt)]
    return out


def chunked(data: bytes, rng: random.Random, most: int) -> list[bytes]:
    cuts, i = [], 0
    while i < len(data):
        step = rng.randint(1, most)
        cuts.append(data[i : i + step])
        i += step
    return cuts


def test_a_stream_one_byte_at_a_time_or_in_random_chunks_decodes_the_same():
    frames = stream()
    data = b"".join(frames)
    assert decoded(Framer(), [data]) == frames
    assert decoded(Framer(), [data[i : i + 1] for i in range(len(data))]) == frames
    for seed in range(5):
        assert decoded(Framer(), chunked(data, random.Random(seed), 300)) == frames


def test_datagram_loss_loses_the_lost_datagrams_frames_only():
    frames, rng = stream(), random.Random(3)
    datagrams, i = [], 0
    while i < len(frames):
        k = rng.randint(1, 4)
        datagrams.append(frames[i : i + k])
        i += k
    kept = [d for d in datagrams if rng.random() > 0.2]
    assert len(kept) < len(datagrams)
    framer = Framer(datagrams=True)
    assert decoded(framer, [b"".join(d) for d in kept]) == [f for d in kept for f in d]
    assert framer.dropped == {}


def damaged(frame: bytes, how: str, rng: random.Random) -> bytes:
    if how == "flip":
        b = bytearray(frame)
        b[rng.randrange(1, len(b))] ^= 1 << rng.randrange(8)
        return bytes(b)
    if how == "cut":
        return frame[: rng.randrange(1, len(frame))]
    if how == "hole":
        i = rng.randrange(1, len(frame) - 1)
        return frame[:i] + frame[i + rng.randint(1, 3) :]
    if how == "false_start":  # a plausible header with a long length before the frame
        return FALSE_START + frame
    if how == "garbage":
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 40))) + frame
    raise ValueError(how)


@pytest.mark.parametrize("how", ["flip", "cut", "hole", "false_start", "garbage"])
def test_damage_to_one_frame_costs_that_frame_only(how):
    """Resync within one frame: every good frame after the damage is decoded, where pymavlink's own
    parser loses some of them (shown beside it, so the test measures what the framer adds)."""
    frames, rng = stream(400, seed=7), random.Random(how)
    ours_lost = theirs_lost = 0
    for trial in range(60):
        i = rng.randrange(5, len(frames) - 20)
        bad = damaged(frames[i], how, rng)
        data = b"".join(frames[:i]) + bad + b"".join(frames[i + 1 :])
        want = frames[:i] + ([frames[i]] if how in ("false_start", "garbage") else []) + frames[i + 1 :]
        got = decoded(Framer(), chunked(data, rng, 64))
        ours_lost += len(want) - len(got)
        assert got == want, (how, trial, i)
        plain = [bytes(m.get_msgbuf()) for m in make_codec(0, 0).parse_buffer(data) or []]
        theirs_lost += len(want) - len([m for m in plain if m in want])
    print(how, "lost: framer", ours_lost, "pymavlink", theirs_lost)
    assert ours_lost == 0
    if how != "flip":
        assert theirs_lost > 0  # pymavlink's parser swallows the frames inside a failed frame


def test_a_false_start_at_a_streams_end_gives_way_after_stale_s():
    frames = stream(3)
    framer = Framer(stale_s=0.25)
    assert decoded(framer, [frames[0]]) == [frames[0]]
    # A start byte claiming 240 bytes, then a whole frame, then nothing more arrives for a while.
    assert framer.feed(FALSE_START + frames[1], 1.0) == []
    assert framer.feed(b"", 1.1) == []  # not yet stale
    (late,) = framer.feed(b"", 1.3)
    assert bytes(late.get_msgbuf()) == frames[1] and framer.dropped["truncated"] == 1
    assert decoded(framer, [frames[2]]) == [frames[2]]


def test_a_late_tail_still_completes_its_frame_in_a_stream():
    # A reader descheduled between two reads of a TCP flood (CI, stop 39) must not lose the frame.
    frames = stream(3)
    framer = Framer(stale_s=0.25)
    assert framer.feed(frames[0] + frames[1][:7], 1.0) and framer.dropped["truncated"] == 0
    got = framer.feed(frames[1][7:] + frames[2], 2.0)
    assert [bytes(m.get_msgbuf()) for m in got] == frames[1:] and framer.dropped["truncated"] == 0


def test_a_frame_cut_at_a_datagrams_end_never_joins_the_next_datagram():
    frames = stream(4)
    framer = Framer(datagrams=True)
    assert decoded(framer, [frames[0] + frames[1][:9], frames[1][9:] + frames[2]]) == [frames[0], frames[2]]
    assert framer.dropped["truncated"] == 1


def test_a_datagram_of_start_bytes_is_bounded_by_the_backtrack_budget():
    framer = Framer(datagrams=True, max_candidates=64)
    assert framer.feed(bytes([0xFD]) * 65_000) == []
    assert framer.dropped["backtrack_budget"] == 1 and framer.dropped["bad_frame"] == 65
    (good,) = framer.feed(stream(1)[0])
    assert good.get_type() == "HEARTBEAT"


def test_an_unknown_message_is_not_taken_on_trust():
    frames = stream(3)
    unknown = bytearray(frames[0])
    unknown[7:10] = (60000).to_bytes(3, "little")  # not in the dialect: its CRC cannot be checked
    framer = Framer()
    assert decoded(framer, [bytes(unknown) + frames[1]]) == [frames[1]]
    assert framer.dropped["unknown_msgid"] == 1


@pytest.mark.parametrize("most", [1, 17, 700])
def test_over_tcp_on_127_0_0_1_in_any_chunking_the_endpoint_decodes_the_stream(most):
    """The real ``tcpin`` endpoint, written to in pieces of 1 to ``most`` bytes with a frame damaged
    on the way: every good frame comes out, in order."""
    frames, rng = stream(120, seed=most), random.Random(most)
    frames_sent = list(frames)
    frames_sent[40] = damaged(frames[40], "cut", rng)
    data = b"".join(frames_sent)
    port = free_port()
    ep = open_endpoint(f"tcpin:127.0.0.1:{port}")
    client = socket.create_connection(("127.0.0.1", port))
    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    got: list[bytes] = []
    try:
        for piece in chunked(data, rng, most):
            client.sendall(piece)
            got += [bytes(m.get_msgbuf()) for m, _ in ep.poll()]
        deadline = time.monotonic() + 2.0
        while len(got) < len(frames) - 1 and time.monotonic() < deadline:
            got += [bytes(m.get_msgbuf()) for m, _ in ep.poll()]
    finally:
        client.close()
        ep.close()
    assert got == frames[:40] + frames[41:]
