"""``ukwial encounter``: one scenario through the fast runner, written as campaign rows with the
oracle's figures, so that a user can check their own geometry in seconds and a campaign row can be
replayed (its seed's scenario, written as TOML, with ``--seeds 1``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from drivers import strict_json
from drivers.errors import ConfigError
from estimation.params import TrackerParams
from sitl.scenario import Scenario
from ukwial.lab.campaign import TICK_HZ, run_row, summarise, table
from ukwial.lab.encounter import SyntheticSonar, nominal_arrival
from ukwial.lab.space import Draw


def run_scenario(
    path: Path,
    out: Path,
    *,
    seeds: int = 1,
    seed0: int = 0,
    feed: str = "tracked",
    d_b: float | None = None,
    sonar: SyntheticSonar | None = None,
    tracker: TrackerParams | None = None,
) -> dict[str, Any]:
    """Runs the scenario at ``path`` once per seed (the sonar's noise, misses and false echoes),
    own speed the scenario's ``[vehicle] speed_mps`` as the cruise, D_b ``d_b`` or the scenario's."""
    sc = Scenario.load(path)
    sc.validate()
    safe = d_b if d_b is not None else sc.safe_distance_m
    if not safe or safe <= 0:
        raise ConfigError(f"{path}: no safe distance: give safe_distance_m in the scenario or --db")
    own = sc.vehicle.speed_mps
    if not 0.1 <= own <= 1.5:
        raise ConfigError(f"{path}: [vehicle] speed_mps {own} is the cruise here: 0.1-1.5 m/s")
    if not sc.track.points:
        raise ConfigError(f"{path}: the scenario has no track")
    tracker = tracker or TrackerParams()
    sonar = sonar or SyntheticSonar(schedule="survey")
    nominal = nominal_arrival(sc, tick_hz=TICK_HZ, cruise_mps=own)
    rows = []
    for seed in range(seed0, seed0 + seeds):
        d = Draw(sc.name, replace(sc, sim=replace(sc.sim, seed=seed)), safe, own, sonar)
        rows.append(run_row(d, seed, tracker, nominal, feed))
    summary = summarise(rows)
    summary["scenario"] = str(path)
    out.mkdir(parents=True, exist_ok=True)
    (out / "encounter.json").write_text(
        strict_json.dumps({"summary": summary, "runs": rows}, indent=2) + "\n"
    )
    text = table(summary).replace("# Safety campaign", f"# Encounter {sc.name}", 1)
    (out / "encounter.md").write_text(text)
    for r in rows:
        o = r["oracle"]
        verdict = "feasible" if o["feasible"] else "beyond the sensor"
        print(
            f"seed {r['seed']}: CPA {r['cpa_m']:.1f} m (D_b {safe:.1f}), {r['verdict']} "
            f"({r['margin_m']:+.1f} m); oracle: {verdict}, largest CPA {o['largest_cpa_m']} m, "
            f"least time loss {o['min_time_loss_s']} s; time loss {r['time_loss_s']} s"
        )
    return summary
