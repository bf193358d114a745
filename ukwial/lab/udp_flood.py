"""A UDP flood for ``ukwial bench flood``: random datagrams of SIZE bytes at RATE bytes a second to
127.0.0.1:PORT for SECONDS, from BIND_PORT (0: any). Loopback only. Prints what it sent, as JSON.

    python -m ukwial.lab.udp_flood PORT RATE_BPS SECONDS SIZE [BIND_PORT [HEADER]]

HEADER ``ping`` makes each datagram look like a Ping protocol message ("BR", its length, an id of
Ping360's ``device_data``) with random bytes for the rest and a wrong checksum.
"""

from __future__ import annotations

import os
import socket
import struct
import sys
import time

from drivers import strict_json


def datagram(size: int, header: str) -> bytes:
    body = os.urandom(size)
    if header == "ping" and size >= 10:
        # start, payload length, message id 2300 (device_data), src/dst ids, then payload and checksum
        body = b"BR" + struct.pack("<HHBB", size - 10, 2300, 0, 0) + body[8:]
    return body


def flood(port: int, rate_bps: float, seconds: float, size: int, bind_port: int, header: str) -> dict:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", bind_port))
    pool = [datagram(size, header) for _ in range(64)]
    sent_bytes = errors = 0
    start = time.monotonic()
    try:
        while (now := time.monotonic()) < start + seconds:
            due = rate_bps * (now - start) - sent_bytes
            while due >= size:
                try:
                    sock.sendto(pool[(sent_bytes // size) % len(pool)], ("127.0.0.1", port))
                except OSError:
                    errors += 1  # a full buffer: the receiver is behind, which is the point
                sent_bytes += size
                due -= size
            time.sleep(0.0005)
    finally:
        sock.close()
    wall = time.monotonic() - start
    return {"offered_mbps": rate_bps / 1e6, "sent_mbps": sent_bytes / wall / 1e6, "send_errors": errors}


if __name__ == "__main__":
    a = sys.argv
    print(
        strict_json.dumps(
            flood(
                int(a[1]),
                float(a[2]),
                float(a[3]),
                int(a[4]),
                int(a[5]) if len(a) > 5 else 0,
                a[6] if len(a) > 6 else "",
            )
        )
    )
