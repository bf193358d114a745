"""``ukwial compare DIR DIR ...``: campaigns side by side (a seed block and a held-out one), by class."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from drivers import strict_json


def _by_class(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for kind in sorted({r["kind"] for r in rows}):
        sub = [r for r in rows if r["kind"] == kind and "error" not in r]
        feasible = [r for r in sub if r["oracle"]["feasible"]]
        beyond = [r for r in sub if not r["oracle"]["feasible"]]
        excess = [
            r["time_loss_s"] - r["oracle"]["min_time_loss_s"]
            for r in feasible
            if r["time_loss_s"] is not None and r["oracle"]["min_time_loss_s"] is not None
        ]
        out[kind] = {
            "runs": len(sub),
            "collisions": sum(r["collision"] for r in sub),
            "feasible": len(feasible),
            "feasible_kept": sum(r["cpa_over_d_b"] >= 1.0 for r in feasible),
            "beyond": len(beyond),
            "beyond_at_0_9": sum(
                r["cpa_m"] >= 0.9 * r["oracle"]["largest_cpa_m"]
                for r in beyond
                if r["oracle"]["largest_cpa_m"]
            ),
            "excess_p50": round(float(np.median(excess)), 1) if excess else None,
            "excess_p90": round(float(np.percentile(excess, 90)), 1) if excess else None,
        }
    return out


def compare(dirs: list[Path]) -> str:
    """The markdown table: per class and campaign, collisions, the feasible runs kept, the runs beyond
    the sensor at 0.9 of the oracle's largest CPA, and the time lost over the oracle's least."""
    loaded = [strict_json.loads((d / "campaign.json").read_text()) for d in dirs]
    tables = [_by_class(c["runs"]) for c in loaded]
    names = [
        f"{d.name} (seeds {c['runs'][0]['seed']}-{c['runs'][-1]['seed']})"
        for d, c in zip(dirs, loaded, strict=True)
    ]
    lines = [
        "| class | campaign | runs | collisions | feasible: kept | beyond: at 0.9 of largest | "
        "time loss over the oracle's p50 / p90 |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind in sorted({k for t in tables for k in t}):
        for name, t in zip(names, tables, strict=True):
            k = t.get(kind)
            if k is None:
                continue
            lines.append(
                f"| {kind} | {name} | {k['runs']} | {k['collisions']} | "
                f"{k['feasible_kept']} of {k['feasible']} | {k['beyond_at_0_9']} of {k['beyond']} | "
                f"{k['excess_p50']} / {k['excess_p90']} s |"
            )
    for name, c in zip(names, loaded, strict=True):
        o = c["summary"]["oracle"]
        f = o["fraction_feasible_kept"]
        lines.append(
            f"| all | {name} | {c['summary']['runs']} | {c['summary']['collisions']} | "
            f"{o['feasible_kept']} of {o['feasible_runs']} ({'-' if f is None else f'{100 * f:.1f} %'}) | "
            f"{o['beyond_at_0_9_of_largest']} of {o['beyond_runs']} | - |"
        )
    return "\n".join(lines) + "\n"
