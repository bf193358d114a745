"""``ukwial bench linkflood``: SAFETY-CASES B1, random bytes on the MAVLink port at full link rate.

The vehicle flies armed in AUTO on the wall clock (as ``ukwial bench flood``) with a ground station on
``udpin:127.0.0.1:PORT`` sending its heartbeat at 1 Hz; a separate process sends random datagrams to
the same port at 1 MB/s (B1's UDP rate), as 1 KB and as 64-byte datagrams, each beside a quiet row,
signing off and on. Per row: our HEARTBEAT rate at the ground station (B1: 1 Hz +- 10 %), the control
rate, each AHRS sample's work from its MAVLink input to the end of its cycle and how often it passed
the 20 ms period (B1: deadline misses < 0.1 %), the p99 interval between cycles and the cycles more
than 1.5 periods after the one before (these include the SITL thread's own jitter), frames decoded
from the flood and replies sent to it (B1: no command executed), the mode and arming kept. Writes
``DIR/linkflood.json``.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers import strict_json
from ukwial.gcs import GroundStation
from ukwial.lab.bench_flood import cycle_figures, flood_process, flying
from ukwial.lab.bench_serial_flood import serial_rows
from ukwial.stack import free_port

RATE_BPS = 1e6
ROWS = (("quiet", 0), ("1 KB random", 1024), ("64 B random", 64))
KEY = bytes(range(40, 72))


def _time_the_work(app: Any) -> list[float]:
    """Each AHRS sample's work, from its MAVLink input to the end of its control cycle (the
    deadline B1 means: the flood's bytes are read in that path)."""
    work: list[float] = []
    handle, cycle = app._handle_mavlink, app._cycle
    start = [0.0]

    def timed_handle() -> None:
        start[0] = time.perf_counter()
        handle()

    def timed_cycle() -> int:
        ran = cycle()
        work.append(time.perf_counter() - start[0])
        return ran

    app._handle_mavlink, app._cycle = timed_handle, timed_cycle
    return work


def _case(signing: bool, seconds: float) -> list[dict[str, Any]]:
    port = free_port()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        key_file = Path(tmp) / "key"
        key_file.write_text(KEY.hex())
        overrides: dict[str, Any] = {"mavlink": [f"udpin:127.0.0.1:{port}"]}
        if signing:
            overrides["signing_key"] = str(key_file)
        with flying(f"link-{int(signing)}", **overrides) as (app, stamps):
            gcs = GroundStation(port, signing_key=KEY if signing else None)
            replies: Counter[str] = Counter()
            send = app.router.send

            def counted(msg: Any, to: Any = None) -> None:
                if to is not None:  # a reply: to whoever sent a message we decoded
                    replies[msg.get_type()] += 1
                send(msg, to)

            app.router.send = counted  # type: ignore[method-assign]
            work = _time_the_work(app)
            ep = app.router.endpoints[0]
            mode, armed = app.core.mode, app.core.armed
            try:
                for name, size in ROWS:
                    replies.clear()
                    work.clear()
                    gcs.drain()  # what came before the row is not counted in it
                    received0, beats_sent, beats = ep.received, 0, 0
                    proc = flood_process(port, RATE_BPS, seconds, size)
                    stamps.clear()
                    t0 = next_hb = time.monotonic()
                    while proc.poll() is None:
                        app.spin_once(0.02)
                        if time.monotonic() >= next_hb:
                            gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
                            beats_sent += 1
                            next_hb += 1.0
                        beats += sum(m.get_type() == "HEARTBEAT" for m in gcs.drain())
                    elapsed = time.monotonic() - t0
                    sent = json.loads(proc.communicate()[0] or "{}")
                    figures = cycle_figures(stamps, t0)
                    figures |= {
                        "work_p99_ms": round(float(np.percentile(work, 99)) * 1e3, 2),
                        "work_over_period": int(np.sum(np.array(work) > app.budget.period_s)),
                    }
                    rows.append(
                        {
                            "signing": signing,
                            "link": "udp",
                            "flood": name,
                            "sent_mbps": round(sent["sent_mbps"], 2) if size else 0.0,
                            "heartbeat_hz": round(beats / elapsed, 3),
                            **figures,
                            "late_fraction": round(figures["late_cycles"] / max(figures["cycles"], 1), 5),
                            "miss_fraction": round(figures["work_over_period"] / max(len(work), 1), 5),
                            "flood_frames_decoded": ep.received - received0 - beats_sent,
                            "replies": dict(replies),
                            "dropped": dict(ep.dropped),
                            "mode_kept": app.core.mode == mode and app.core.armed == armed,
                            "faults": dict(app.faults),
                        }
                    )
                    r = rows[-1]
                    print(
                        f"signing {'on ' if signing else 'off'} {name:>12}: {r['sent_mbps']:.2f} MB/s, "
                        f"heartbeat {r['heartbeat_hz']} Hz, control {r['control_hz']} Hz, p99 "
                        f"{r['cycle_interval_p99_ms']} ms, late {r['late_cycles']}/{r['cycles']}, work p99 "
                        f"{r['work_p99_ms']} ms, over 20 ms {r['work_over_period']}, "
                        f"decoded {r['flood_frames_decoded']}, replies {r['replies']}, kept {r['mode_kept']}"
                    )
            finally:
                gcs.close()
    return rows


def run_link_flood_bench(out: Path, *, seconds: float = 60.0) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    rows = _case(False, seconds) + _case(True, seconds)
    with tempfile.TemporaryDirectory() as tmp:
        key_file = Path(tmp) / "key"
        key_file.write_text(KEY.hex())
        rows += serial_rows(False, seconds, key_file) + serial_rows(True, seconds, key_file)
    flooded = [r for r in rows if r["flood"] != "quiet"]
    result = {
        "rows": rows,
        "rate_offered_mbps": RATE_BPS / 1e6,
        "seconds_per_row": seconds,
        "heartbeat_hz_range_flooded": [
            min(r["heartbeat_hz"] for r in flooded),
            max(r["heartbeat_hz"] for r in flooded),
        ],
        "late_fraction_max_flooded": max(r["late_fraction"] for r in flooded),
        # The work per sample is timed on the UDP rows (the serial rows give the intervals only).
        "miss_fraction_max_flooded": max(r["miss_fraction"] for r in flooded if r["link"] == "udp"),
        "miss_fraction_max_quiet": max(
            r["miss_fraction"] for r in rows if r["flood"] == "quiet" and r["link"] == "udp"
        ),
        "flood_frames_decoded": sum(r["flood_frames_decoded"] for r in flooded),
        "replies_to_flood": sum(sum(r.get("replies", {}).values()) for r in flooded),
    }
    (out / "linkflood.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    print(
        f"B1: heartbeat {result['heartbeat_hz_range_flooded']} Hz, work over 20 ms at most "
        f"{100 * result['miss_fraction_max_flooded']:.3f} % "
        f"(quiet {100 * result['miss_fraction_max_quiet']:.3f} %), "
        f"late cycles at most {100 * result['late_fraction_max_flooded']:.3f} %, "
        f"{result['flood_frames_decoded']} flood frames "
        f"decoded, {result['replies_to_flood']} replies"
    )
    return result
