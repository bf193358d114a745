"""The safe distance in its forms, each made in this one place.

- configured: ``AvoidanceParams.safe_distance_m``, D_b itself, what a pass is judged against;
- inflated: D_b plus ``sigma_k`` standard deviations of the tracker's CPA estimate, capped at
  ``max_inflation`` D_b (``threats_from``: what the vehicle and the benches hand to a method);
- steered: the inflated circle plus ``margin_m`` (``steered``: what the constrained planner steers
  by, for the turn still under way when the boundary is reached);
- scored: a predicted CPA within ``SCORE_TOLERANCE_M`` of a circle counts as keeping it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace

from autopilot.avoidance.geometry import Encounter
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Threat
from estimation.contacts import ContactEstimate

# The rollouts step at 1 s: a CPA predicted this close to a circle is as good as on it.
SCORE_TOLERANCE_M = 0.5


def inflated_m(params: AvoidanceParams, sigma_cpa_m: float) -> float:
    """D_b inflated by the CPA's uncertainty, the inflation capped so a coasting track cannot forbid
    every course."""
    d_b = params.safe_distance_m
    return d_b + min(params.sigma_k * sigma_cpa_m, params.max_inflation * d_b)


def threats_from(contacts: Iterable[ContactEstimate], params: AvoidanceParams) -> list[Threat]:
    """The tracker's confirmed contacts as a method weighs them, each with its inflated circle."""
    return [
        Threat(
            Encounter(e.distance_m, e.bearing_rad, e.speed_mps, e.course_rad),
            inflated_m(params, e.sigma["cpa_m"]),
            e.track_id,
        )
        for e in contacts
    ]


def steered(threats: Iterable[Threat], params: AvoidanceParams) -> list[Threat]:
    """The circles the constrained planner steers by: the inflated ones plus the margin."""
    return [replace(t, d_b_m=t.d_b_m + params.margin_m) for t in threats]


def inflated_of_steered(threat: Threat, params: AvoidanceParams) -> float:
    """The inflated circle of a steered threat."""
    return threat.d_b_m - params.margin_m
