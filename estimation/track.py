"""One contact's track: its filter and the bookkeeping the tracker's roles read and write."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimation.filters import Filter


@dataclass
class Track:
    track_id: int
    filter: Filter
    stamp_s: float
    hits: list[bool] = field(default_factory=list)  # per scan since birth, newest last
    confirmed: bool = False
    misses: int = 0
    last_nis: float | None = None
    score: float = 0.0  # log-likelihood ratio, contact against false echoes (0 at birth)
    coasting: bool = False  # outside what the last sweep could see
    last_hit_s: float | None = None  # the last detection's time (None: the birth's, stamp_s)

    @property
    def x(self) -> np.ndarray:
        return self.filter.x

    @property
    def cov(self) -> np.ndarray:
        return self.filter.cov

    def set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        self.filter.reset(x, P)

    def quality(self) -> float:
        recent = self.hits[-10:]
        return sum(recent) / len(recent) if recent else 0.0
