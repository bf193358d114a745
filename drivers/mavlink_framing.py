"""One peer's bytes into MAVLink messages, resynchronising at the next start byte after a bad frame.

pymavlink's parser, handed a frame that fails its checks (CRC, unknown incompat flags, a length that
does not fit), consumes the frame's whole declared length: a start byte in garbage, or a frame cut
short, swallows the good frames that follow (pymavlink #881; rust-mavlink #225 fixed its own parser by
backtracking). The framer cuts candidate frames itself and backtracks: a candidate that fails is
abandoned at its start byte only, and the search goes on from the byte after it. Each candidate is
decoded (header, CRC, fields) by pymavlink's own ``MAVLink.decode``. A candidate whose incompat flags
MAVLink 2 does not define, or whose message id our dialect lacks, is abandoned before decoding.

For a stream (TCP, serial) a frame may arrive in pieces; a partial frame that has waited ``stale_s``
with nothing decoded, and that the next bytes still do not complete, is taken for a false start and
backtracked too, so a bad length field cannot hold the stream's frames back, while a late tail (a
reader descheduled between two reads) still completes its frame. A datagram carries whole frames:
what is left at its end is searched and then forgotten, never joined to the next datagram.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

V1, V2 = mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2
START = re.compile(bytes([ord("["), V1, V2, ord("]")]))
SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
KNOWN_IDS = frozenset(mavlink.mavlink_map)


def make_codec(system_id: int, component_id: int) -> mavlink.MAVLink:
    codec = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    codec.robust_parsing = True  # bad bytes become BAD_DATA messages instead of exceptions
    return codec


def _frame_length(buf: bytearray, i: int) -> tuple[int, str | None]:
    """The length of the candidate frame starting at ``buf[i]`` (0: its header is not all here yet)
    and why it cannot be a frame of ours, if it cannot."""
    have = len(buf) - i
    if buf[i] == V2:
        if have < 10:
            return 0, None
        flags = buf[i + 2]
        if flags & ~SIGNED:
            return 0, "bad_frame"  # an incompatibility flag MAVLink 2 does not define
        if int.from_bytes(buf[i + 7 : i + 10], "little") not in KNOWN_IDS:
            return 0, "unknown_msgid"
        return buf[i + 1] + 12 + (SIGNATURE_LEN if flags & SIGNED else 0), None
    if have < 6:
        return 0, None
    if buf[i + 5] not in KNOWN_IDS:
        return 0, "unknown_msgid"
    return buf[i + 1] + 8, None


@dataclass
class Framer:
    """Messages from one peer's bytes; what is not a message is counted in ``dropped`` by reason:
    ``bad_data`` (bytes before a start byte), ``bad_frame`` (a candidate failing its checks),
    ``unknown_msgid``, ``truncated`` (a frame cut off at a datagram's end or stale in a stream),
    ``decode_error`` (pymavlink raised other than its MAVError), ``backtrack_budget`` (a feed's
    candidates used up: the rest of its bytes dropped)."""

    datagrams: bool = False
    stale_s: float = 0.25
    max_candidates: int = 256  # failed candidates per feed, so hostile bytes cost bounded time
    dropped: Counter[str] = field(default_factory=Counter)
    _codec: mavlink.MAVLink = field(default_factory=lambda: make_codec(0, 0))
    _buf: bytearray = field(default_factory=bytearray)
    _waiting_since: float | None = None

    def feed(self, data: bytes, now_s: float = 0.0) -> list[mavlink.MAVLink_message]:
        """The messages ``data`` completes, in order."""
        out: list[mavlink.MAVLink_message] = []
        buf = self._buf
        stale = bool(buf) and self._waiting_since is not None and now_s - self._waiting_since > self.stale_s
        buf += data
        rest = self._scan(out, skip_first=False)
        skip_first = stale and rest == 0 and bool(buf)  # the waiting frame is still not whole
        if skip_first:
            self.dropped["truncated"] += 1
            rest = self._scan(out, skip_first=True)
        del buf[:rest]
        if buf and self.datagrams:
            self.dropped["truncated"] += 1  # its last frame ran past the datagram's end
            buf.clear()
        if not buf:
            self._waiting_since = None
        elif self._waiting_since is None or out or skip_first:
            self._waiting_since = now_s
        return out

    def _scan(self, out: list[mavlink.MAVLink_message], skip_first: bool) -> int:
        """Decode what ``self._buf`` holds; returns where the kept partial frame starts."""
        buf, failures, i = self._buf, 0, 1 if skip_first else 0
        while i < len(buf):
            if buf[i] not in (V1, V2):
                found = START.search(buf, i)
                self.dropped["bad_data"] += 1
                if found is None:
                    return len(buf)
                i = found.start()
            length, refused = _frame_length(buf, i)
            if refused is None and (length == 0 or i + length > len(buf)):
                if not self.datagrams:
                    return i  # wait for the rest of it
                self.dropped["truncated"] += 1  # in a datagram: a false start, or a cut frame
                refused = "truncated_candidate"
            if refused is None:
                refused = self._decode(bytes(buf[i : i + length]), out)
                if refused is None:
                    i += length
                    continue
            if refused != "truncated_candidate":
                self.dropped[refused] += 1
            failures += 1
            if failures > self.max_candidates:
                self.dropped["backtrack_budget"] += 1
                return len(buf)
            i += 1  # backtrack: the next frame may start inside this one
        return len(buf)

    def _decode(self, frame: bytes, out: list[mavlink.MAVLink_message]) -> str | None:
        try:
            out.append(self._codec.decode(bytearray(frame)))
        except mavlink.MAVError:
            return "bad_frame"
        except Exception:  # pymavlink raises assorted errors on hostile input
            return "decode_error"
        return None
