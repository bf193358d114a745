"""``ukwial bench linkflood`` (SAFETY-CASES B1) runs its rows, and a flood of random bytes at 1 MB/s on
the MAVLink port decodes to nothing, is answered with nothing and changes nothing. Its rates and
deadline figures are the benchmark's to report, not asserted here."""

from __future__ import annotations

from ukwial.lab.bench_link_flood import ROWS, _case


def test_random_bytes_at_1_mb_s_on_the_mavlink_port_execute_nothing():
    rows = _case(False, 2.0)
    assert [r["flood"] for r in rows] == [name for name, _ in ROWS]
    for r in rows:
        assert r["flood_frames_decoded"] == 0 and r["replies"] == {}, r
        assert r["mode_kept"] and r["faults"] == {}, r
        assert r["cycles"] > 0 and r["heartbeat_hz"] > 0
    flooded = [r for r in rows if r["flood"] != "quiet"]
    assert all(r["sent_mbps"] > 0.5 for r in flooded)
    assert all(r["dropped"].get("bad_data", 0) > 0 for r in flooded)  # the bytes were read and refused


def test_random_bytes_at_115200_baud_on_a_serial_link_execute_nothing(tmp_path):
    from ukwial.lab.bench_serial_flood import serial_rows

    key = tmp_path / "key"
    key.write_text(bytes(range(40, 72)).hex())
    rows = serial_rows(True, 2.0, key)
    assert [r["flood"] for r in rows] == ["quiet", "random at 115200"]
    for r in rows:
        assert r["flood_frames_decoded"] == 0 and r["mode_kept"] and r["faults"] == {}, r
        assert r["heartbeat_hz"] > 0  # the vehicle's heartbeat came through the pseudo-terminal
    assert rows[1]["sent_kbps"] > 5 and rows[1]["dropped"].get("bad_data", 0) > 0
