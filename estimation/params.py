"""The tracker's parameters: its filter (by name, from ``estimation.filters.FILTERS``), gate,
confirmation and deletion."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class TrackerParams:
    accel_noise_mps2: float = 0.02  # nearly-constant velocity: white acceleration, m/s^2 per sqrt(Hz)
    # Per axis: the RMS speed of this prior (sigma sqrt 2 = 1.41 m/s) is about the fastest contact
    # expected (1.5 m/s). A wider one (1.5 per axis was the default) spreads a one-detection track's
    # gate over false echoes and scores a contact's early detections low, so it confirms later.
    initial_speed_sigma_mps: float = 1.0
    max_speed_mps: float = 2.0  # of any contact worth tracking underwater (the two-point speed gate)
    # A name in estimation.filters.FILTERS; the default follows a contact that changes course within
    # a sweep or two instead of leaving the gate of a filter sure of its old velocity.
    filter: str = "imm"
    # 0.2 m/s^2 per sqrt(Hz) gives 0.57 m/s of velocity sigma per axis over an 8 s sweep: a 45 deg
    # turn at 0.7 m/s. Mode changes per scan: straight to manoeuvring, and back. The onset trades
    # turns followed against the width of every track (CPA sigma, so D_b's inflation and time lost):
    # docs/decisions.md has the campaigns that chose it.
    manoeuvre_accel_noise_mps2: float = 0.2
    manoeuvre_onset_probability: float = 0.01
    manoeuvre_end_probability: float = 0.25
    gate_probability: float = 0.999
    confirmation: str = "score"  # a name in estimation.confirm.CONFIRMATIONS
    # Track score: the detection probability and false-echo density the test assumes (a sonar with
    # about two false echoes per sweep of 125 m x 120 deg), and Wald's error probabilities.
    design_p_detect: float = 0.85
    clutter_density_per_m_rad: float = 0.008
    # alpha: a tentative track of false echoes confirming. A false contact costs a needless
    # manoeuvre, a late real one a pass inside D_b: 1e-2 against 1e-3 confirms about one sweep
    # sooner and doubles the false contacts per hour (ukwial bench tracking, ukwial campaign).
    false_track_probability: float = 1e-2
    missed_track_probability: float = 0.01  # beta: a real contact's tentative track dropped
    # A tentative track that, if real, would pass inside the safe distance confirms on weaker evidence:
    # at least threat_min_hits detections (so that its velocity is measured, not the prior's) and a
    # score that passes Wald's threshold at this false-confirmation probability. Missing a real
    # contact there costs a pass inside D_b; confirming clutter, a needless manoeuvre.
    threat_false_track_probability: float = 0.2
    threat_min_hits: int = 3
    threat_sigma_k: float = 2.0  # "inside": predicted CPA minus k sigma below the safe distance
    confirm_m: int = 4  # m_of_n: 3 of 5 lets clutter at one or two false echoes per scan form tracks
    confirm_n: int = 5
    delete_misses: int = 6  # P(6 misses in a row) at P_d = 0.8 is 6e-5; 4 lost tracks in the benchmark
    tentative_misses: int = 2
    # A tentative track outside the sweeps coasts (it counts no misses) this long after its last
    # detection: two of the survey schedule's revisits of any bearing (64.8 s, autopilot.sonar_schedule),
    # so that a contact seen once by the full circle outlives one missed look.
    tentative_coast_s: float = 140.0
    max_position_sigma_m: float = 30.0
    # A confirmed contact outside the sonar's sector (abeam after a turn) is still there: it coasts
    # this far before it is forgotten, so avoidance keeps it, with its uncertainty, meanwhile.
    max_coast_sigma_m: float = 90.0

    def validate(self) -> None:
        from estimation.confirm import CONFIRMATIONS
        from estimation.filters import FILTERS

        if not 0 < self.gate_probability < 1 or self.confirm_m > self.confirm_n:
            raise ValueError("gate probability in (0, 1) and confirm_m <= confirm_n")
        if self.filter not in FILTERS:
            raise ValueError(f"filter must be one of {', '.join(sorted(FILTERS))}")
        if not self.manoeuvre_accel_noise_mps2 > self.accel_noise_mps2:
            raise ValueError("manoeuvre_accel_noise_mps2 must be above accel_noise_mps2")
        if not (0 < self.manoeuvre_onset_probability < 1 and 0 < self.manoeuvre_end_probability < 1):
            raise ValueError("manoeuvre onset and end probabilities in (0, 1)")
        if self.max_coast_sigma_m < self.max_position_sigma_m:
            raise ValueError("max_coast_sigma_m must not be below max_position_sigma_m")
        if self.confirmation not in CONFIRMATIONS:
            raise ValueError(f"confirmation must be one of {', '.join(sorted(CONFIRMATIONS))}")
        if not (0 < self.design_p_detect < 1 and self.clutter_density_per_m_rad > 0):
            raise ValueError("design_p_detect in (0, 1) and clutter_density_per_m_rad positive")
        if not (0 < self.false_track_probability < 0.5 and 0 < self.missed_track_probability < 0.5):
            raise ValueError("false and missed track probabilities in (0, 0.5)")
        if not self.false_track_probability <= self.threat_false_track_probability < 0.5:
            raise ValueError("threat_false_track_probability in [false_track_probability, 0.5)")
        if self.threat_min_hits < 2 or self.threat_sigma_k < 0:
            raise ValueError("threat_min_hits at least 2 (a velocity), threat_sigma_k not negative")

    @property
    def confirm_score(self) -> float:
        return math.log((1 - self.missed_track_probability) / self.false_track_probability)

    @property
    def threat_confirm_score(self) -> float:
        return math.log((1 - self.missed_track_probability) / self.threat_false_track_probability)

    @property
    def drop_score(self) -> float:
        return math.log(self.missed_track_probability / (1 - self.false_track_probability))
