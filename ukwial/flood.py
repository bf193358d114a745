"""A MAVLink load generator for ``ukwial bench mavlink``: sends PARAM_REQUEST_READ at a fixed rate to
``udpin:127.0.0.1:PORT`` and counts the PARAM_VALUE answers (one per request handled). Loopback only.

    python -m ukwial.flood PORT RATE_HZ SECONDS [KEY_HEX]

With KEY_HEX, every request is signed (MAVLink 2 signing), as a signing ground station.
"""

from __future__ import annotations

import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers import strict_json
from ukwial.gcs import GroundStation


def flood(port: int, rate_hz: float, seconds: float, key: bytes | None = None) -> dict[str, float]:
    gcs = GroundStation(port, signing_key=key)
    try:
        gcs.connect(30.0)
        gcs.seen.clear()
        sent = answered = 0
        period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        start = time.monotonic()
        next_send = start
        while (now := time.monotonic()) < start + seconds:
            # Send in bursts of what is due, so the offered rate holds even with a coarse sleep.
            while rate_hz > 0 and next_send <= now:
                gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", sent % 23))
                sent += 1
                next_send += period
            answered += sum(1 for m in gcs.drain() if m.get_type() == "PARAM_VALUE")
            gcs.seen.clear()
            time.sleep(0.001)
        time.sleep(0.3)
        answered += sum(1 for m in gcs.drain() if m.get_type() == "PARAM_VALUE")
        wall = time.monotonic() - start
        return {"offered_hz": rate_hz, "sent_hz": sent / seconds, "answered_hz": answered / wall}
    finally:
        gcs.close()


if __name__ == "__main__":
    key = bytes.fromhex(sys.argv[4]) if len(sys.argv) > 4 else None
    print(strict_json.dumps(flood(int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), key)))
