"""Angles as the estimates, the guidance and the avoidance all use them (radians, clockwise from north)."""

from __future__ import annotations

import math


def wrap(a: float) -> float:
    """``a`` on (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))
