"""``ukwial bench linkflood``'s serial rows: SAFETY-CASES B1 on a serial link at 115 200 baud.

The vehicle's MAVLink endpoint on one side of a pseudo-terminal (``serial:/dev/pts/N:115200``, as a
radio's serial port); on the other, a writer pacing random bytes at 115 200 baud (11 520 bytes a
second) and a reader parsing what the vehicle sends with our framer (counting its HEARTBEATs). A
pseudo-terminal has no baud rate of its own: the writer's pace is the link's. Rows quiet and
flooded, signing off and on, beside each other.
"""

from __future__ import annotations

import contextlib
import os
import pty
import threading
import time
import tty
from pathlib import Path
from typing import Any

import numpy as np

from drivers.mavlink_framing import Framer
from ukwial.lab.bench_flood import cycle_figures, flying

BAUD = 115_200


class _Pty(threading.Thread):
    """Writes random bytes to the master side at ``rate`` bytes a second (0: none); reads and counts
    the vehicle's HEARTBEATs."""

    def __init__(self, master: int, rate: float, seed: int) -> None:
        super().__init__(daemon=True)
        self.master, self.rate = master, rate
        self.rng = np.random.default_rng(seed)
        self.stop = threading.Event()
        self.heartbeats, self.sent = 0, 0
        self.framer = Framer()

    def run(self) -> None:
        t0 = time.monotonic()
        while not self.stop.wait(0.01):
            due = int(self.rate * (time.monotonic() - t0)) - self.sent
            if due > 0:
                noise = self.rng.integers(0, 256, due, dtype=np.uint8).tobytes()
                with contextlib.suppress(BlockingIOError):  # the vehicle is behind: the pty is full
                    self.sent += os.write(self.master, noise)
            try:
                data = os.read(self.master, 65536)
            except BlockingIOError:
                continue
            for m in self.framer.feed(data, time.monotonic()):
                self.heartbeats += m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1


def serial_rows(signing: bool, seconds: float, key_file: Path) -> list[dict[str, Any]]:
    master, slave = pty.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    overrides: dict[str, Any] = {"mavlink": [f"serial:{os.ttyname(slave)}:{BAUD}"]}
    if signing:
        overrides["signing_key"] = str(key_file)
    rows = []
    try:
        with flying(f"serial-{int(signing)}", **overrides) as (app, stamps):
            ep = app.router.endpoints[0]
            mode, armed = app.core.mode, app.core.armed
            for name, rate in (("quiet", 0.0), ("random at 115200", BAUD / 10)):
                link = _Pty(master, rate, seed=7)
                with contextlib.suppress(BlockingIOError):  # what came before the row is not in it
                    while os.read(master, 65536):
                        pass
                received0 = ep.received
                stamps.clear()
                t0 = time.monotonic()
                link.start()
                while time.monotonic() - t0 < seconds:
                    app.spin_once(0.02)
                link.stop.set()
                link.join()
                elapsed = time.monotonic() - t0
                figures = cycle_figures(stamps, t0)
                rows.append(
                    {
                        "signing": signing,
                        "link": f"serial {BAUD}",
                        "flood": name,
                        "sent_kbps": round(link.sent / elapsed / 1e3, 2),
                        "heartbeat_hz": round(link.heartbeats / elapsed, 3),
                        **figures,
                        "late_fraction": round(figures["late_cycles"] / max(figures["cycles"], 1), 5),
                        "flood_frames_decoded": ep.received - received0,
                        "mode_kept": app.core.mode == mode and app.core.armed == armed,
                        "faults": dict(app.faults),
                        "dropped": dict(ep.dropped),
                    }
                )
                r = rows[-1]
                print(
                    f"signing {'on ' if signing else 'off'} serial {name:>16}: {r['sent_kbps']} kB/s, "
                    f"heartbeat {r['heartbeat_hz']} Hz, control {r['control_hz']} Hz, late "
                    f"{r['late_cycles']}/{r['cycles']}, decoded {r['flood_frames_decoded']}, "
                    f"kept {r['mode_kept']}"
                )
    finally:
        os.close(master)
        os.close(slave)
    return rows
