"""Contact filters behind one protocol (:class:`Filter`), picked by name from :data:`FILTERS`."""

from estimation.filters.base import Filter, FilterFactory, Modes, Update
from estimation.filters.registry import FILTERS

__all__ = ["FILTERS", "Filter", "FilterFactory", "Modes", "Update"]
