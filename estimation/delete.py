"""Deletion: when a track has lost its contact, or was never one."""

from __future__ import annotations

import math

from estimation.confirm import Confirmation
from estimation.params import TrackerParams
from estimation.track import Track


def lost(track: Track, p: TrackerParams, confirmation: Confirmation) -> bool:
    """Too many misses in a row, a position sigma grown past its limit, or a tentative track dropped.

    Covariance growth says a track has lost its contact; a single detection has no velocity yet and
    grows by the full speed prior, so it dies on its misses alone. A coasting track (confirmed, out
    of the sonar's view) keeps the wider limit, so avoidance keeps it, with its uncertainty."""
    sigma = math.sqrt(max(track.cov[0, 0] + track.cov[1, 1], 0.0))
    limit = p.max_coast_sigma_m if track.coasting else p.max_position_sigma_m
    grown = sum(track.hits) > 1 and sigma > limit
    dropped = not track.confirmed and confirmation.dropped(track, p)
    return track.misses >= p.delete_misses or grown or dropped
