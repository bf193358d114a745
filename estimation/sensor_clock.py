"""A sensor's clock, judged from its own stamps: the rule that keeps a rebooted or jumping sensor clock
from freezing or fooling the navigation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Verdict = Literal["ok", "backwards", "ahead", "resynced"]


@dataclass
class SensorClock:
    """Judges each stamp against the last one taken. A stamp before it (the clock went back: a node
    rebooted) or more than ``max_step_s`` after it (a jump ahead) is rejected. A run of rejected stamps
    that is steady among itself (each within ``max_step_s`` after the one before) for ``resync_s`` of
    its own time is the sensor's new clock: it is taken, and ``offset_s`` moves so that the navigation's
    time (stamp + offset) goes on from where it was rather than back or far ahead.

    Prevents: after an AHRS reboot every sample is older than the last one taken, so before this rule
    the navigation dropped them all and held a frozen heading while the thrusters ran; and one stamp
    far in the future made every later one look old."""

    max_step_s: float = 1.0
    resync_s: float = 1.0
    offset_s: float = 0.0
    last_s: float | None = None  # the last stamp taken, on the sensor's clock
    resyncs: int = 0
    _run: tuple[float, float] | None = None  # first and last stamp of a steady run of rejected ones

    def judge(self, stamp_s: float) -> Verdict:
        last = self.last_s
        if last is None or 0.0 <= stamp_s - last <= self.max_step_s:
            self.last_s, self._run = stamp_s, None
            return "ok"
        verdict: Verdict = "backwards" if stamp_s < last else "ahead"
        run = self._run
        if run is not None and 0.0 <= stamp_s - run[1] <= self.max_step_s:
            if stamp_s - run[0] >= self.resync_s:
                # The navigation's time goes on as if the run had begun at the last stamp taken.
                self.offset_s += last - run[0]
                self.last_s, self._run = stamp_s, None
                self.resyncs += 1
                return "resynced"
            self._run = (run[0], stamp_s)
        else:
            self._run = (stamp_s, stamp_s)
        return verdict

    def time_s(self, stamp_s: float) -> float:
        """A stamp of this sensor on the navigation's time line."""
        return stamp_s + self.offset_s
