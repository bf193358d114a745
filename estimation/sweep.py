"""One sonar sweep through the tracker: the pipeline the app and the lab's encounter runner both call.

A sweep's detections each carry the own-ship pose of their ping; at the sweep's end, what it could have
seen (its :class:`SectorCoverage`) and the own ship's motion go with them into one tracker step. Between
sweeps, the confirmed tracks are predicted to each control cycle for avoidance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from estimation.contacts import ContactEstimate, estimate
from estimation.coverage import SectorCoverage
from estimation.models import Detection
from estimation.navigation import OwnShip
from estimation.params import TrackerParams
from estimation.track import Track
from estimation.tracker import Tracker


class Pose(Protocol):
    """Where a ping was taken from: the own ship's position and heading."""

    @property
    def north_m(self) -> float: ...

    @property
    def east_m(self) -> float: ...

    @property
    def heading_rad(self) -> float: ...


@dataclass(frozen=True)
class PingPose:
    """A pose given by its numbers (a bench's own ship, not a navigation solution)."""

    north_m: float
    east_m: float
    heading_rad: float = 0.0


@dataclass(frozen=True)
class MeasurementNoise:
    """One-sigma errors of a sonar's detections, and of the heading they are taken on."""

    range_sigma_m: float
    bearing_sigma_rad: float
    heading_sigma_rad: float = 0.0


def detection(
    pose: Pose,
    noise: MeasurementNoise,
    *,
    stamp_s: float,
    range_m: float,
    bearing_rad: float,
    strength: float,
) -> Detection:
    """A return at (range, bearing off the bow), stamped with the pose it was pinged from."""
    return Detection(
        stamp_s=stamp_s,
        range_m=range_m,
        bearing_rad=bearing_rad,
        strength=strength,
        own_north_m=pose.north_m,
        own_east_m=pose.east_m,
        own_heading_rad=pose.heading_rad,
        range_sigma_m=noise.range_sigma_m,
        bearing_sigma_rad=noise.bearing_sigma_rad,
        heading_sigma_rad=noise.heading_sigma_rad,
    )


def own_motion(own: OwnShip) -> np.ndarray:
    """(n, e, vn, ve): the own ship as the tracker and the contact estimates see it."""
    return np.array([own.north_m, own.east_m, own.v_north_mps, own.v_east_mps])


@dataclass(frozen=True)
class Sector:
    """Where a sweep looked: its centre off the bow, half-width and range."""

    centre_rad: float
    half_sector_rad: float
    range_m: float

    def coverage(self, own: OwnShip) -> SectorCoverage:
        """What the sweep could have seen, from the pose at its end."""
        return SectorCoverage(
            own.north_m, own.east_m, own.heading_rad, self.centre_rad, self.half_sector_rad, self.range_m
        )


def end_sweep(
    tracker: Tracker, own: OwnShip, detections: list[Detection], sector: Sector, safe_distance_m: float
) -> list[Track]:
    """The tracker's step for a sweep ending at ``own``'s time: its confirmed tracks."""
    return tracker.step(own.stamp_s, detections, sector.coverage(own), own_motion(own), safe_distance_m)


def unconfirmed(tracker: Tracker | TrackerView, own: OwnShip) -> list[tuple[float, float]]:
    """The (bearing, distance) of each tentative track no sweep has missed since its last detection."""
    out = []
    for t in tracker.tracks:
        if not t.confirmed and t.misses == 0:
            dn, de = float(t.x[0]) - own.north_m, float(t.x[1]) - own.east_m
            out.append((math.atan2(de, dn), math.hypot(dn, de)))
    return out


def contacts_at(tracker: Tracker | TrackerView, own: OwnShip) -> list[ContactEstimate]:
    """Every confirmed track, predicted to ``own``'s time and seen from it."""
    me, q = own_motion(own), tracker.params.accel_noise_mps2
    return [estimate(t, me, own.stamp_s, q) for t in tracker.tracks if t.confirmed]


@dataclass(frozen=True)
class TrackView:
    """What the control loop reads of a track between sweeps, without its filter: small to send
    from a tracker in another process."""

    track_id: int
    x: np.ndarray
    cov: np.ndarray
    stamp_s: float
    confirmed: bool
    misses: int
    recent_quality: float

    def quality(self) -> float:
        return self.recent_quality


@dataclass(frozen=True)
class TrackerView:
    """A tracker's state as the loop reads it (``contacts_at``, ``unconfirmed``)."""

    params: TrackerParams
    tracks: list[TrackView]
    deleted: int = 0


def view_of(tracker: Tracker) -> TrackerView:
    return TrackerView(
        tracker.params,
        [
            TrackView(t.track_id, t.x.copy(), t.cov.copy(), t.stamp_s, t.confirmed, t.misses, t.quality())
            for t in tracker.tracks
        ],
        tracker.deleted,
    )
