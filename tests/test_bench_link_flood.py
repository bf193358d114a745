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
