"""Multi-contact tracking from range-bearing detections: the roles, composed in :meth:`Tracker.step`.

As in Stone Soup: predict (each track's filter from ``estimation.filters``, nearly-constant velocity,
earth-fixed north/east), associate (``estimation.associate``: chi-square gate, global nearest
neighbour), update (the filter's, then its covariance checked symmetric and positive definite),
confirm (``estimation.confirm``: track score or M of N, and the threat rule), delete
(``estimation.delete``: misses or covariance growth) and initiate (a tentative track per detection
no established track took).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2

from estimation.associate import associate
from estimation.confirm import CONFIRMATIONS, scored_hit, scored_miss, threatens
from estimation.coverage import SectorCoverage
from estimation.delete import lost
from estimation.filters import FILTERS
from estimation.models import CovarianceError, Detection, initial_state
from estimation.params import TrackerParams
from estimation.track import Track


@dataclass
class Tracker:
    params: TrackerParams = field(default_factory=TrackerParams)
    tracks: list[Track] = field(default_factory=list)
    next_id: int = 1
    deleted: int = 0
    covariance_resets: int = 0

    gate: float = field(init=False)

    def __post_init__(self) -> None:
        self.gate = float(chi2.ppf(self.params.gate_probability, 2))

    def predict(self, track: Track, t_s: float) -> None:
        dt = t_s - track.stamp_s
        if dt <= 0:
            return
        track.filter.predict(dt)
        track.stamp_s = t_s

    def associate(
        self, detections: list[Detection], coverage: SectorCoverage | None = None, t_s: float | None = None
    ) -> dict[int, int]:
        """Track index -> detection index: :func:`estimation.associate.associate` on this tracker's tracks."""
        return associate(self.tracks, detections, self.params, self.gate, coverage, t_s)

    def update(self, track: Track, det: Detection) -> None:
        u = track.filter.update(det)
        track.last_nis = u.nis
        track.score = scored_hit(track.score, self.params, u.log_likelihood)
        try:
            track.filter.check()
        except CovarianceError:
            # Keep the track but restart its uncertainty from this detection.
            self.covariance_resets += 1
            track.set_state(*initial_state(det, self.params.initial_speed_sigma_mps))

    def initiate(self, det: Detection) -> Track:
        x0, P0 = initial_state(det, self.params.initial_speed_sigma_mps)
        track = Track(
            self.next_id,
            FILTERS[self.params.filter](x0, P0, self.params),
            det.stamp_s,
            hits=[True],
            last_hit_s=det.stamp_s,
        )
        self.next_id += 1
        return track

    def step(
        self,
        t_s: float,
        detections: list[Detection],
        coverage: SectorCoverage | None = None,
        own: np.ndarray | None = None,
        threat_distance_m: float | None = None,
    ) -> list[Track]:
        """One scan (a sonar sweep) ending at ``t_s``. Detections keep their own ping times: the
        association predicts each track to each detection's time, each update happens at its
        detection's time, and then every track is predicted to ``t_s``. ``coverage`` says whether the
        sweep could have seen a track: one outside the sonar's sector or range (a contact abeam after a
        turn, or seen only by the last full circle) coasts without counting misses, a confirmed one
        until its covariance grows too large, a tentative one for ``tentative_coast_s``. With ``own`` (the own
        ship's n, e, vn, ve at ``t_s``) and ``threat_distance_m`` (the safe distance), a tentative
        track whose predicted CPA comes inside that distance confirms on weaker evidence
        (:func:`estimation.confirm.threatens`)."""
        p = self.params
        confirmation = CONFIRMATIONS[p.confirmation]
        for t in self.tracks:
            t.filter.begin_scan()
        pairs = self.associate(detections, coverage, t_s)
        # A detection that gives a one-detection track its second point also starts a track of its
        # own: with a single point the velocity is unknown, so a false echo's fresh track can take a
        # contact's detection, and without this the contact would lose that detection to it.
        used = {j for i, j in pairs.items() if sum(self.tracks[i].hits) > 1}
        for i, t in enumerate(self.tracks):
            if i in pairs:
                d = detections[pairs[i]]
                self.predict(t, d.stamp_s)
                self.update(t, d)
                t.hits.append(True)
                t.misses = 0
                t.last_hit_s = d.stamp_s
            t.coasting = i not in pairs and coverage is not None and not coverage.covers(t.x)
            if i not in pairs:
                t.last_nis = None
                if not t.coasting:
                    t.hits.append(False)
                    t.misses += 1
                    t.score = scored_miss(t.score, p)
            self.predict(t, t_s)
            if i not in pairs:
                t.filter.miss()  # after the scan's mixing, which used the probabilities before it
            if not t.confirmed:
                t.confirmed = confirmation.confirmed(t, p)
            if not t.confirmed and own is not None and threat_distance_m is not None:
                t.confirmed = threatens(t, own, threat_distance_m, p)
        keep = []
        for t in self.tracks:
            if lost(t, p, confirmation):
                self.deleted += 1
            else:
                keep.append(t)
        self.tracks = keep + [self.initiate(d) for j, d in enumerate(detections) if j not in used]
        return [t for t in self.tracks if t.confirmed]
