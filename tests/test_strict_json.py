"""Every JSON the project writes is strict: what does not exist is null, and a table says n/a."""

import json
import math

import numpy as np
import pytest

from drivers import strict_json
from ukwial import demo


def test_non_finite_values_at_any_depth_become_null():
    obj = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": (np.float64("nan"), 2), "e": "NaN"}
    text = strict_json.dumps(obj)
    assert strict_json.loads(text) == {"a": None, "b": [1.0, None, {"c": None}], "d": [None, 2], "e": "NaN"}


def test_the_strict_reader_refuses_what_python_writes_by_default():
    with pytest.raises(ValueError, match="NaN"):
        strict_json.loads(json.dumps({"x": math.nan}))
    with pytest.raises(ValueError, match="Infinity"):
        strict_json.loads(json.dumps([math.inf]))


def test_a_missing_value_prints_as_n_a():
    assert strict_json.fmt(None, ".3f", " m") == "n/a"
    assert strict_json.fmt(math.nan, ".3f", " m") == "n/a"
    assert strict_json.fmt(1.23456, ".3f", " m") == "1.235 m"


def test_the_demo_table_says_n_a_for_a_one_leg_tracks_cross_track(capsys):
    s = {"scenario": "p1", "sim_time_s": 1.0, "realtime_factor": 2.0, "waypoints": []}
    s |= {"cross_track_rms_m": None, "cross_track_max_m": None, "contacts": []}
    demo._print_table(s)
    out = capsys.readouterr().out
    assert "cross-track RMS after leg 1  n/a" in out and "nan" not in out


def test_every_json_writer_goes_through_the_strict_encoder():
    """Python's json.dumps writes NaN by default: only strict_json (and the tlog's strict writer) call it."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for package in ("autopilot", "estimation", "drivers", "sitl", "ukwial"):
        for path in (root / package).rglob("*.py"):
            text = path.read_text()
            if path.name == "strict_json.py":
                continue
            calls = text.count("json.dumps(") - text.count("strict_json.dumps(")
            calls -= text.count("allow_nan=False")  # a writer that refuses NaN itself
            assert calls == 0, f"{path.relative_to(root)} writes JSON without strict_json"


def test_a_campaigns_files_read_with_a_strict_parser(tmp_path):
    from ukwial.lab.campaign import run_campaign

    run_campaign(tmp_path, runs=2, seed0=0, workers=1)
    saved = strict_json.loads((tmp_path / "campaign.json").read_text())
    assert [r["seed"] for r in saved["runs"]] == [0, 1]
