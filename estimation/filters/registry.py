"""Every contact filter the tracker can run, by the name ``TrackerParams.filter`` gives."""

from __future__ import annotations

from estimation.filters.base import FilterFactory
from estimation.filters.ekf import Ekf
from estimation.filters.imm import Imm
from estimation.filters.ukf import Ukf

FILTERS: dict[str, FilterFactory] = {
    "ekf": Ekf,
    "ukf": Ukf,
    "imm": Imm,
}
