"""What one sweep of a sector-scanning sonar could have seen, for the tracker's misses and gates.

A sweep covers the sector centre +- half_sector about the bow, out to the profile's range, from the
own-ship pose at the sweep's end. Two questions are asked of it:

- ``covers(x)``: whether a track's mean lies inside (short of the edge by ``margin_rad``, since the
  vehicle turns while it sweeps). Only a sweep that covers a track counts its miss; a contact left
  abeam after a turn coasts.
- ``probability(x, cov)``: the probability that the track's position lies inside, from its bearing
  and range spreads (linearised). A detection's likelihood of coming from a track carries this
  factor: a track coasting abeam with a grown covariance otherwise gates a false echo inside the
  sector, takes it as an update and drags its estimate of the real contact tens of metres away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _phi(z: float) -> float:
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


@dataclass(frozen=True)
class SectorCoverage:
    north_m: float
    east_m: float
    heading_rad: float
    centre_rad: float  # of the sector, off the bow
    half_sector_rad: float
    range_m: float
    margin_rad: float = math.radians(3.0)

    def _polar(self, x: np.ndarray) -> tuple[float, float, float, float]:
        dn, de = float(x[0]) - self.north_m, float(x[1]) - self.east_m
        r2 = max(dn * dn + de * de, 1e-9)
        b = math.remainder(math.atan2(de, dn) - self.heading_rad - self.centre_rad, 2 * math.pi)
        return math.sqrt(r2), b, dn, de

    def covers(self, x: np.ndarray) -> bool:
        r, b, _, _ = self._polar(x)
        return r <= self.range_m and abs(b) <= self.half_sector_rad - self.margin_rad

    def probability(self, x: np.ndarray, cov: np.ndarray) -> float:
        r, b, dn, de = self._polar(x)
        H = np.array([[dn / r, de / r], [-de / (r * r), dn / (r * r)]])
        S = H @ cov[:2, :2] @ H.T
        sr, sb = math.sqrt(max(S[0, 0], 1e-12)), math.sqrt(max(S[1, 1], 1e-12))
        # A spread of a radian or more in bearing is no longer Gaussian on the circle; the sector is
        # then a fair draw of it.
        if sb > 1.0:
            p_bearing = min(1.0, self.half_sector_rad / math.pi)
        else:
            half = self.half_sector_rad
            p_bearing = _phi((half - b) / sb) - _phi((-half - b) / sb)
        p_range = _phi((self.range_m - r) / sr)
        return max(0.0, min(1.0, p_bearing * p_range))
