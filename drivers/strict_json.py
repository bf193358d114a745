"""JSON as strict parsers read it: a value that does not exist (NaN, an infinite loss) is ``null``.

Python's ``json`` writes ``NaN`` and ``Infinity`` by default, which jq, JavaScript and every strict
parser refuse; every file and line the project writes goes through ``dumps``.
"""

from __future__ import annotations

import json
import math
from typing import Any


def finite(obj: Any) -> Any:
    """``obj`` with every non-finite float, at any depth, made None."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def dumps(obj: Any, **kw: Any) -> str:
    return json.dumps(finite(obj), allow_nan=False, **kw)


def loads(text: str) -> Any:
    """Parse as a strict parser does: ``NaN`` and ``Infinity`` are errors."""

    def refuse(name: str) -> None:
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def fmt(value: float | None, spec: str = "", unit: str = "") -> str:
    """A value for a printed table: "n/a" where it does not exist."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:{spec}}{unit}"
