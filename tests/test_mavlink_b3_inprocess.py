"""SAFETY-CASES B3: ArduPilot #32120's frames (a length field that disagrees with the bytes, zero-length
payloads) at full rate on 127.0.0.1 against the in-process vehicle: each poll's read stays bounded,
control keeps its rate, and the good frames behind a bad length field are still read."""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.test_mavlink_inprocess import Session


def frame(msg_id: int, declared_len: int, payload: bytes, seq: int = 0) -> bytes:
    """A MAVLink 2 frame whose header claims ``declared_len`` bytes and carries ``payload``, with the
    CRC computed over what is sent (as #32120's sender did)."""
    header = struct.pack("<BBBBBBBHB", 0xFD, declared_len, 0, 0, seq, 255, 190, msg_id, 0)
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(struct.pack("B", mavlink.mavlink_map[msg_id].crc_extra))
    return header + payload + struct.pack("<H", crc.crc)


PATTERNS = (
    frame(1, 139, bytes(range(11))),  # SYS_STATUS claiming 139 bytes, 11 sent
    frame(32, 0, b""),  # LOCAL_POSITION_NED, zero length
    frame(126, 0, b""),  # SERIAL_CONTROL, zero length
)


def test_b3_patterns_at_full_rate_leave_reads_bounded_and_control_running(tmp_path):
    s = Session(tmp_path)
    try:
        s.connect()
        app = s.loop.app
        ep = app.router.endpoints[0]
        tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        cycles0, t0 = app.cycles, s.loop.runner.sim.t_s
        burst = b"".join(PATTERNS) * 40  # about 1.5 KB a datagram
        answered_behind = 0
        for k in range(150):
            for _ in range(100):
                s.gcs.send_bytes(burst)  # as fast as the socket takes them: 150 KB per 20 ms
            # The bad length field first, a good request behind it in the same datagram.
            ask = mavlink.MAVLink_param_request_read_message(1, 1, b"AVD_DB", -1).pack(tx)
            tx.seq = (tx.seq + 1) % 256
            s.gcs.send_bytes(PATTERNS[0] + ask)
            got = s.run(0.02)
            answered_behind += sum(m.get_type() == "PARAM_VALUE" and m.param_id == "AVD_DB" for m in got)
            if k % 50 == 0:
                s.gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        got = s.run(0.5)
        answered_behind += sum(m.get_type() == "PARAM_VALUE" and m.param_id == "AVD_DB" for m in got)
        sim_s = s.loop.runner.sim.t_s - t0
        print(
            f"cycles {app.cycles - cycles0} in {sim_s:.2f} s simulated, largest poll "
            f"{ep.largest_poll_bytes} B, answered behind a bad length {answered_behind} of 150, "
            f"dropped {dict(ep.dropped)}"
        )
        assert ep.largest_poll_bytes <= ep.max_poll_bytes + len(burst)
        assert app.cycles - cycles0 >= 0.95 * sim_s * 50  # one per AHRS sample at 50 Hz
        assert ep.dropped["bad_frame"] > 0 and ep.dropped["kernel_overflow"] > 0
        # Every request that reached us was read past the bad length field before it (the kernel
        # drops some datagrams of the flood, so not all 150 arrive).
        assert answered_behind >= 50
        assert not app.core.armed and app.faults == {}
        assert app.router.dropped["not_forwarded"] == 0  # nothing forwards here; nothing executed
    finally:
        s.close()
