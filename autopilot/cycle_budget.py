"""The control cycle's budget: each cycle's compute against its deadline, the period of the loop.

Prevents a control loop that has fallen behind from flying on unnoticed: on a board a few times
slower than this machine, a cycle that carries a sonar sweep or a plan can outlast its 20 ms, and the
setpoints then act late. The budget counts every cycle over the deadline and, when more than
``sustained_fraction`` of the last ``window`` cycles overran, says so once (a STATUSTEXT), and once
again when the loop is back under half that fraction.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field


@dataclass
class CycleBudget:
    period_s: float = 0.02  # the 50 Hz loop's deadline
    window: int = 250  # cycles judged together: 5 s at 50 Hz
    sustained_fraction: float = 0.1
    cycles: int = 0
    overruns: int = 0
    longest_s: float = 0.0
    late: bool = False  # in sustained overrun now
    _recent: deque[bool] = field(default_factory=deque)

    def record(self, duration_s: float) -> str | None:
        """One cycle's compute; the announcement when the loop falls behind or catches up, else None."""
        over = duration_s > self.period_s
        self.cycles += 1
        self.overruns += over
        self.longest_s = max(self.longest_s, duration_s)
        self._recent.append(over)
        if len(self._recent) > self.window:
            self._recent.popleft()
        if len(self._recent) < self.window:
            return None
        fraction = sum(self._recent) / self.window
        ms = round(self.period_s * 1000)
        if not self.late and fraction > self.sustained_fraction:
            self.late = True
            return f"Control loop late: {100 * fraction:.0f}% of cycles over {ms} ms"
        if self.late and fraction < self.sustained_fraction / 2:
            self.late = False
            return f"Control loop on time: {100 * fraction:.0f}% over {ms} ms"
        return None
