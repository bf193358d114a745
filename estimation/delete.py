"""Deletion: when a track has lost its contact, or was never one."""

from __future__ import annotations

import math

from estimation.confirm import Confirmation
from estimation.params import TrackerParams
from estimation.track import Track


def unseen_too_long(track: Track, p: TrackerParams) -> bool:
    """A tentative track undetected for ``tentative_coast_s``. Prevents false echoes outside every
    later sweep (seen once by a full circle, or at a sector's edge before it turned) from living for
    ever: a tentative track counts misses only in sweeps that could see it."""
    last = track.stamp_s if track.last_hit_s is None else track.last_hit_s
    return not track.confirmed and track.stamp_s - last > p.tentative_coast_s


def lost(track: Track, p: TrackerParams, confirmation: Confirmation) -> bool:
    """Too many misses in a row, a position sigma grown past its limit, a tentative track dropped or
    unseen too long.

    Covariance growth says a track has lost its contact; a single detection has no velocity yet and
    grows by the full speed prior, so it dies on its misses alone. A coasting track (confirmed, out
    of the sonar's view) keeps the wider limit, so avoidance keeps it, with its uncertainty."""
    sigma = math.sqrt(max(track.cov[0, 0] + track.cov[1, 1], 0.0))
    limit = p.max_coast_sigma_m if track.coasting else p.max_position_sigma_m
    grown = sum(track.hits) > 1 and sigma > limit
    dropped = not track.confirmed and confirmation.dropped(track, p)
    return track.misses >= p.delete_misses or grown or dropped or unseen_too_long(track, p)
