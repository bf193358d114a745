"""``ukwial encounter``: a user's scenario TOML through the fast runner, in campaign rows."""

import pytest

from drivers import strict_json
from drivers.errors import ConfigError
from ukwial.cli import main

SCENARIO = """
name = "abeam-starboard"
safe_distance_m = 25.0
[vehicle]
speed_mps = 1.0
[track]
points = [[300.0, 0.0]]
[sim]
duration_s = 700.0
[[contacts]]
id = 1
north_m = 150.0
east_m = 150.0
course_deg = 270.0
speed_mps = 1.0
"""


def test_a_scenario_runs_and_writes_the_campaigns_rows_with_the_oracle(tmp_path):
    path = tmp_path / "abeam.toml"
    path.write_text(SCENARIO)
    assert main(["encounter", "--scenario", str(path), "--feed", "truth", "--out", str(tmp_path / "o")]) == 0
    saved = strict_json.loads((tmp_path / "o" / "encounter.json").read_text())
    (row,) = saved["runs"]
    assert row["feed"] == "truth" and row["d_b_m"] == 25.0 and row["own_mps"] == 1.0
    assert row["oracle"]["feasible"] and row["oracle"]["threats"] == [1]
    assert row["start_bearing_deg"]["1"] == pytest.approx(45.0)
    assert row["verdict"] == "kept" and row["cpa_m"] >= 25.0
    assert "# Encounter abeam-starboard" in (tmp_path / "o" / "encounter.md").read_text()
    # --db overrides the scenario's; none at all is a clear error, not a default.
    path.write_text(SCENARIO.replace("safe_distance_m = 25.0\n", ""))
    with pytest.raises(ConfigError, match="safe distance"):
        from ukwial.lab.encounter_cmd import run_scenario

        run_scenario(path, tmp_path / "p", feed="truth")
    assert (
        main(
            [
                "encounter",
                "--scenario",
                str(path),
                "--feed",
                "truth",
                "--db",
                "30",
                "--out",
                str(tmp_path / "q"),
            ]
        )
        == 0
    )
    assert strict_json.loads((tmp_path / "q" / "encounter.json").read_text())["runs"][0]["d_b_m"] == 30.0
