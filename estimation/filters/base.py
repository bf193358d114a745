"""What the tracker asks of a contact's filter, whatever its kind (one Gaussian, sigma points, modes)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from estimation.models import Detection
from estimation.params import TrackerParams


@dataclass(frozen=True)
class Update:
    """What one detection's update tells the tracker, beyond the new state."""

    nis: float  # the prior innovation's normalised square
    log_likelihood: float  # ln p(z | track before the update), for the track score


@dataclass(frozen=True)
class Modes:
    """The filter as the association sees it: one row per mode (a single-model filter has one)."""

    weights: np.ndarray  # predicted mode probabilities, (K,)
    states: np.ndarray  # the state each mode starts this scan's prediction from, (K, 4)
    covariances: np.ndarray  # (K, 4, 4)
    accel_noises: np.ndarray  # each mode's white acceleration, m/s^2 per sqrt(Hz), (K,)


class Filter(Protocol):
    """One contact's state estimate, north/east position and velocity, in the tracker's hands.

    The tracker calls ``begin_scan`` once per sweep, then ``predict`` to each detection's ping time
    and ``update`` on it (or ``miss`` after the last prediction of a sweep without one), and
    ``check`` after each update."""

    @property
    def x(self) -> np.ndarray: ...

    @property
    def cov(self) -> np.ndarray: ...

    def begin_scan(self) -> None: ...

    def predict(self, dt: float) -> None:
        """Propagate ``dt`` seconds (positive) ahead; the covariance leaves symmetric and checked."""

    def update(self, det: Detection) -> Update: ...

    def check(self) -> None:
        """Symmetrise the covariance, or raise ``CovarianceError`` if it is no longer one."""

    def miss(self) -> None: ...

    def modes(self) -> Modes:
        """Without changing anything: see :class:`Modes`."""

    def reset(self, x: np.ndarray, P: np.ndarray) -> None: ...


class FilterFactory(Protocol):
    """A registry entry: a filter born from a track's first state."""

    def __call__(self, x0: np.ndarray, P0: np.ndarray, params: TrackerParams) -> Filter: ...
