"""Packets lost on the way to us, from the gaps in each sender's sequence numbers.

The MAVLink C library counts the same (``packet_rx_drop_count``); ground stations show it from
SYS_STATUS ``drop_rate_comm``. Counted over windows of ``window_s``, so the figure follows the link as
it is now; a gap of half the sequence space or more is a reordered or repeated packet or a restarted
sender, not loss.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class LinkQuality:
    window_s: float = 10.0
    max_sources: int = 64  # senders followed at most: an address flood cannot grow the table
    drop_rate: float = 0.0  # of the last whole window
    lost_total: int = 0
    received_total: int = 0
    _last_seq: dict[tuple[int, int], int] = field(default_factory=dict)
    _window_start_s: float | None = None
    _lost: int = 0
    _received: int = 0

    def heard(self, source: tuple[int, int], seq: int, now_s: float) -> None:
        self._roll(now_s)
        self._received += 1
        self.received_total += 1
        last = self._last_seq.get(source)
        if last is None:
            if len(self._last_seq) < self.max_sources:
                self._last_seq[source] = seq
            return
        gap = (seq - last - 1) % 256
        if gap < 128:  # ahead: the packets in between were lost; behind: late or repeated
            self._lost += gap
            self.lost_total += gap
            self._last_seq[source] = seq

    def _roll(self, now_s: float) -> None:
        if self._window_start_s is None:
            self._window_start_s = now_s
        elif now_s - self._window_start_s >= self.window_s:
            heard = self._lost + self._received
            self.drop_rate = self._lost / heard if heard else 0.0
            self._lost = self._received = 0
            self._window_start_s = now_s

    def drop_rate_comm(self) -> int:
        """SYS_STATUS's unit: hundredths of a percent."""
        return min(10_000, round(self.drop_rate * 10_000))
