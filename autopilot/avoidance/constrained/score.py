"""How candidate plans are ordered: one documented ordering over named keys."""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass

from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.rollout import Outcome
from autopilot.avoidance.threats import SCORE_TOLERANCE_M, inflated_of_steered
from autopilot.avoidance.types import Prediction, Threat


@dataclass(frozen=True, order=True)
class Score:
    """A plan's predicted result; lower is better, compared key by key in field order: safety first
    (the shortfall below D_b itself), then whether the manoeuvre ever ends (running alongside a
    contact as fast as we are keeps every circle and never passes it), then the shortfall below the
    circles inflated by the estimates' uncertainty, then the time loss."""

    shortfall_m: float
    endless: bool
    inflated_shortfall_m: float
    time_loss_s: float

    @property
    def keeps_every_circle(self) -> bool:
        return (self.shortfall_m, self.endless, self.inflated_shortfall_m) == (0.0, False, 0.0)

    def up_to(self, key: str) -> tuple[float | bool, ...]:
        """The keys in order up to and including ``key``: what a comparison on them weighs."""
        names = [f for f in self.__dataclass_fields__]
        return astuple(self)[: names.index(key) + 1]


def score(outcome: Outcome, threats: list[Threat], params: AvoidanceParams) -> Score:
    """The score of a rollout against the steered ``threats``."""
    loss, cpas = outcome.time_loss_s, outcome.cpa_m
    tol = SCORE_TOLERANCE_M
    # No threats left (the last one deleted mid-manoeuvre) is no shortfall, not an empty max().
    nominal = max([0.0, *(params.safe_distance_m - tol - cpas[t.track_id] for t in threats)])
    deficit = max([0.0, *(inflated_of_steered(t, params) - tol - cpas[t.track_id] for t in threats)])
    endless = not loss <= params.endless_loss_s  # inf and nan included
    return Score(round(nominal, 1), endless, round(deficit, 1), min(loss, 1e6))


@dataclass(frozen=True)
class Plan:
    """A manoeuvre to make: the side its edge is followed on (+1 clockwise), its speed, and what it
    is predicted to give."""

    side: int
    speed_mps: float
    prediction: Prediction


@dataclass(frozen=True)
class Candidate:
    """A plan as the planner weighs it, with the rule that proposed it."""

    score: Score
    plan: Plan
    rule: str

    @property
    def bound_s(self) -> float:
        """The loss a later candidate must come in under to beat this one on time alone: a plan that
        keeps every circle is only beaten on time loss, so the rollouts of others stop there."""
        return self.score.time_loss_s if self.score.keeps_every_circle else math.inf
