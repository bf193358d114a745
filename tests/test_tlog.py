"""The vehicle logs: pymavlink reads the .tlog, the contact log is strict JSON lines; both rotate by size."""

import json
import struct

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.tlog import JsonLinesWriter, TlogWriter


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


def test_json_lines_log_reads_back_and_drops_what_is_not_strict_json(tmp_path):
    w = JsonLinesWriter(tmp_path / "contacts.jsonl")
    assert w.write({"t_s": 1.0, "contacts": [{"track_id": 3, "sigma": {"speed_mps": 0.02}}]})
    assert not w.write({"t_s": 2.0, "contacts": [{"speed_mps": float("nan")}]})
    assert w.write({"t_s": 3.0, "contacts": []})
    w.close()
    lines = (tmp_path / "contacts.jsonl").read_text().splitlines()
    assert [json.loads(line)["t_s"] for line in lines] == [1.0, 3.0]
    assert json.loads(lines[0])["contacts"][0]["sigma"]["speed_mps"] == 0.02
    assert w.dropped == 1


def test_json_lines_log_rotates_by_size(tmp_path):
    w = JsonLinesWriter(tmp_path / "c.jsonl", max_bytes=40, keep=2)
    for i in range(6):
        w.write({"t_s": float(i), "pad": "x" * 10})
    w.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.1.jsonl", "c.jsonl"]
    assert json.loads((tmp_path / "c.jsonl").read_text().splitlines()[-1])["t_s"] == 5.0
