"""The .tlog writer: pymavlink reads what it writes, and it rotates by size."""

import struct

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.tlog import TlogWriter


def packet(i: int) -> bytes:
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mavlink.MAVLink_statustext_message(6, f"event {i}".encode()).pack(codec)


def test_pymavlink_reads_the_log(tmp_path):
    w = TlogWriter(tmp_path / "a.tlog")
    for i in range(5):
        w.write(packet(i), stamp_s=1000.0 + i)
    w.close()
    log = mavutil.mavlink_connection(str(tmp_path / "a.tlog"), dialect="ardupilotmega")
    texts = []
    while (m := log.recv_match(type="STATUSTEXT")) is not None:
        texts.append((m.text, round(m._timestamp)))
    log.close()
    assert texts == [(f"event {i}", 1000 + i) for i in range(5)]


def test_rotation_keeps_the_newest_files(tmp_path):
    size = len(packet(0)) + 8
    w = TlogWriter(tmp_path / "b.tlog", max_bytes=3 * size, keep=3)
    for i in range(10):
        w.write(packet(i), stamp_s=float(i))
    w.close()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["b.1.tlog", "b.2.tlog", "b.tlog"]
    current = (tmp_path / "b.tlog").read_bytes()
    assert struct.unpack(">Q", current[:8])[0] == 9_000_000  # the last packet, alone in the new file
    assert all((tmp_path / n).stat().st_size <= 3 * size for n in names)
