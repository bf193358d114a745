"""Every avoidance method by the name ``[avoidance] method`` and ``AVD_METHOD`` give it."""

from __future__ import annotations

from collections.abc import Callable

from autopilot.avoidance.constrained.follower import Constrained
from autopilot.avoidance.fixed import Fixed30, NoManoeuvre
from autopilot.avoidance.method import Method
from autopilot.avoidance.paper import Paper, PaperLead
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Limits

METHODS: dict[str, Callable[[AvoidanceParams, Limits], Method]] = {
    "constrained": Constrained,
    "paper": Paper,
    "paper_lead": PaperLead,
    "fixed30": Fixed30,
    "none": NoManoeuvre,
}
