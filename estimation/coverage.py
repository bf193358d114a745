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
from scipy.special import ndtr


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
        return r <= self.range_m and (self.full_circle or abs(b) <= self.half_sector_rad - self.margin_rad)

    @property
    def full_circle(self) -> bool:
        return self.half_sector_rad >= math.pi

    def probability(self, x: np.ndarray, cov: np.ndarray) -> float:
        return float(self.probabilities(np.asarray(x)[None, :2], np.asarray(cov)[None, :2, :2])[0])

    def probabilities(self, pos: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """``probability`` for many tracks at once: positions (T, 2), position covariances (T, 2, 2)."""
        dn, de = pos[:, 0] - self.north_m, pos[:, 1] - self.east_m
        r2 = np.maximum(dn * dn + de * de, 1e-9)
        r = np.sqrt(r2)
        b = np.remainder(np.arctan2(de, dn) - self.heading_rad - self.centre_rad + np.pi, 2 * np.pi) - np.pi
        H = np.stack([np.stack([dn / r, de / r], -1), np.stack([-de / r2, dn / r2], -1)], -2)  # (T, 2, 2)
        S = H @ cov @ np.swapaxes(H, -1, -2)
        sr, sb = np.sqrt(np.maximum(S[:, 0, 0], 1e-12)), np.sqrt(np.maximum(S[:, 1, 1], 1e-12))
        half = self.half_sector_rad
        # A spread of a radian or more in bearing is no longer Gaussian on the circle; the sector is
        # then a fair draw of it.
        p_bearing = np.where(
            sb > 1.0, min(1.0, half / math.pi), ndtr((half - b) / sb) - ndtr((-half - b) / sb)
        )
        if self.full_circle:
            p_bearing = np.ones_like(p_bearing)
        return np.clip(p_bearing * ndtr((self.range_m - r) / sr), 0.0, 1.0)
