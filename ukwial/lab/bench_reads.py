"""``ukwial bench reads``: what a flood on the DVL's TCP link costs the control thread per poll.

A loopback peer sends one over-long line (2 MB and 8 MB) and then a good report; the client is polled
until the report arrives, and each poll's wall time is taken. The client's byte budget per poll
(``DvlClient.max_poll_bytes``) is measured beside the same client without one, in one run.
"""

from __future__ import annotations

import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from drivers import strict_json
from drivers.dvl import DvlClient, DvlVelocity, velocity_report

REPORT = velocity_report(
    DvlVelocity(1.0, 0.5, 0.0, 0.0, 0.002, True, 10.0), transmit_s=1.0001, sigma_mps=0.001
)


def flood_polls(line_bytes: int, max_poll_bytes: int) -> dict[str, Any]:
    """Poll times (ms) while ``line_bytes`` of one line and then a report arrive over loopback."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    client = DvlClient("127.0.0.1", server.getsockname()[1], max_poll_bytes=max_poll_bytes)
    try:
        client.poll(time.monotonic())
        conn, _ = server.accept()
        sender = threading.Thread(target=conn.sendall, args=(b"z" * line_bytes + b"\n" + REPORT,))
        sender.start()
        times, got = [], []
        deadline = time.monotonic() + 60
        while not got and time.monotonic() < deadline:
            t0 = time.perf_counter()
            got = client.poll(time.monotonic())
            times.append((time.perf_counter() - t0) * 1e3)
        sender.join(10)
        conn.close()
        ms = np.array(times)
        return {
            "line_mb": line_bytes / (1 << 20),
            "budget_kb": None if max_poll_bytes >= sys.maxsize else max_poll_bytes // 1024,
            "polls": len(times),
            "report_read": bool(got),
            "line_too_long": client.rejected["line_too_long"],
            "max_ms": round(float(ms.max()), 3),
            "p99_ms": round(float(np.percentile(ms, 99)), 3),
        }
    finally:
        client.close()
        server.close()


def run_reads_bench(out: Path, reps: int = 3) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    rows = [
        flood_polls(size << 20, budget)
        for _ in range(reps)
        for size in (2, 8)
        for budget in (DvlClient.max_poll_bytes, sys.maxsize)
    ]
    (out / "reads.json").write_text(strict_json.dumps({"dvl_flood": rows}, indent=2) + "\n")
    for r in rows:
        budget = "none" if r["budget_kb"] is None else f"{r['budget_kb']} KB"
        print(
            f"DVL line of {r['line_mb']:.0f} MB, budget {budget}: worst poll {r['max_ms']} ms, "
            f"p99 {r['p99_ms']} ms over {r['polls']} polls; report read: {r['report_read']}, "
            f"dropped lines {r['line_too_long']}"
        )
    return {"dvl_flood": rows}
