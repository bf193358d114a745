"""Confirmation: when a tentative track is taken for a contact, and when it is dropped as clutter.

By track score (Blackman and Popoli, *Design and Analysis of Modern Tracking Systems*, 6.2): the
log-likelihood ratio of "contact" against "false echoes" adds, per sweep that could have seen the
track, ln(P_d / beta_FA) + ln N(y; 0, S) for a hit (beta_FA the false-echo density in range-bearing
space) and ln(1 - P_d) for a miss; the track confirms when the score passes ln((1 - beta) / alpha),
Wald's sequential test with a false-confirmation probability alpha. A contact whose returns fit a
straight run confirms on its third or fourth detection whatever the pattern of misses between them,
where 4-of-5 waits, sometimes for ever, on a pattern such as 1101011.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from estimation.contacts import estimate
from estimation.params import TrackerParams
from estimation.track import Track


class Confirmation(Protocol):
    def confirmed(self, track: Track, p: TrackerParams) -> bool: ...

    def dropped(self, track: Track, p: TrackerParams) -> bool:
        """A tentative track's end: the evidence says false echoes."""


class ByScore:
    """Wald's sequential test on the track score."""

    def confirmed(self, track: Track, p: TrackerParams) -> bool:
        return track.score >= p.confirm_score

    def dropped(self, track: Track, p: TrackerParams) -> bool:
        # One detection has no run to score: it dies on its misses, so clutter dies in two sweeps.
        if sum(track.hits) > 1:
            return track.score <= p.drop_score
        return track.misses >= p.tentative_misses


class MOfN:
    """M detections in the last N sweeps; two misses in a row end a tentative track."""

    def confirmed(self, track: Track, p: TrackerParams) -> bool:
        return sum(track.hits[-p.confirm_n :]) >= p.confirm_m

    def dropped(self, track: Track, p: TrackerParams) -> bool:
        return track.misses >= p.tentative_misses


CONFIRMATIONS: dict[str, Confirmation] = {"score": ByScore(), "m_of_n": MOfN()}


def scored_hit(score: float, p: TrackerParams, log_likelihood: float) -> float:
    """The track score after a detection of likelihood ``exp(log_likelihood)``."""
    return score + math.log(p.design_p_detect / p.clutter_density_per_m_rad) + log_likelihood


def scored_miss(score: float, p: TrackerParams) -> float:
    """The track score after a sweep that could have seen the track and did not."""
    return score + math.log(1 - p.design_p_detect)


def threatens(track: Track, own: np.ndarray, distance_m: float, p: TrackerParams) -> bool:
    """Confirms, on weaker evidence, a tentative track that would pass inside ``distance_m`` if real.

    Prevents a late confirmation of the one contact that matters: missing it costs a pass inside D_b,
    while confirming clutter costs only a needless manoeuvre. It needs ``threat_min_hits`` detections
    (a measured velocity, not the prior's) and Wald's threshold at ``threat_false_track_probability``.
    """
    if sum(track.hits) < p.threat_min_hits or track.score < p.threat_confirm_score:
        return False
    e = estimate(track, own)
    return e.tcpa_s > 0 and e.cpa_m - p.threat_sigma_k * e.sigma["cpa_m"] < distance_m
