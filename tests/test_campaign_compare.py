"""``ukwial compare``: campaigns side by side by class, against the oracle."""

from drivers import strict_json
from ukwial.lab.campaign import summarise
from ukwial.lab.campaign_compare import compare


def _row(seed, kind, cpa, d_b, feasible, largest, loss=10.0, least=4.0):
    return {
        "seed": seed,
        "kind": kind,
        "cpa_m": cpa,
        "d_b_m": d_b,
        "cpa_over_d_b": cpa / d_b,
        "collision": cpa < 2.0,
        "time_loss_s": loss,
        "arrived": True,
        "verdict": "kept" if cpa >= d_b else ("feasible and missed" if feasible else "beyond the sensor"),
        "margin_m": cpa - d_b,
        "start_bearing_deg": {"1": 90.0},
        "confirmed_s": {"1": 50.0},
        "oracle": {
            "feasible": feasible,
            "start_s": 40.0,
            "largest_cpa_m": largest,
            "min_time_loss_s": least if feasible else None,
            "confirm_s": {"1": 40.0},
            "latest_start_s": {"1": 60.0 if feasible else None},
            "threats": [1],
        },
    }


def test_two_blocks_side_by_side_by_class(tmp_path):
    blocks = {
        "a": [_row(0, "abeam", 30.0, 25.0, True, 40.0), _row(1, "astern", 1.0, 25.0, False, 10.0)],
        "b": [
            _row(9, "abeam", 20.0, 25.0, True, 40.0, loss=30.0),
            _row(10, "astern", 9.5, 25.0, False, 10.0),
        ],
    }
    for name, rows in blocks.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "campaign.json").write_text(
            strict_json.dumps({"summary": summarise(rows), "runs": rows})
        )
    text = compare([tmp_path / "a", tmp_path / "b"])
    assert "| abeam | a (seeds 0-1) | 1 | 0 | 1 of 1 | 0 of 0 | 6.0 / 6.0 s |" in text
    assert "| abeam | b (seeds 9-10) | 1 | 0 | 0 of 1 | 0 of 0 | 26.0 / 26.0 s |" in text
    assert "| astern | a (seeds 0-1) | 1 | 1 | 0 of 0 | 0 of 1 |" in text  # 1 m of a largest 10 m
    assert "| astern | b (seeds 9-10) | 1 | 0 | 0 of 0 | 1 of 1 |" in text  # 9.5 of 10 m
    assert "| all | a (seeds 0-1) | 2 | 1 | 1 of 1 (100.0 %) | 0 of 1 | - |" in text


def test_a_bearing_rounded_to_360_falls_in_the_first_bin():
    from ukwial.lab.campaign_oracle import confirmed_in_time

    row = _row(0, "head_on", 30.0, 25.0, True, 40.0)
    row["start_bearing_deg"] = {"1": 360.0}
    assert list(confirmed_in_time([row])) == ["000-030"]


def test_an_onboard_and_a_companion_campaign_feed_beside_feed(tmp_path):
    onboard = [_row(0, "abeam", 30.0, 25.0, True, 40.0, loss=10.0), _row(1, "abeam", 24.0, 25.0, True, 40.0)]
    companion = [
        _row(0, "abeam", 21.0, 25.0, True, 40.0, loss=12.0),
        _row(1, "abeam", 24.0, 25.0, True, 40.0),
    ]
    link = {"setpoint_rate_hz": 10.0, "latency_s": 0.1, "loss": 0.0}
    for name, rows, extra in (("on", onboard, {}), ("co", companion, {"feed": "companion", "link": link})):
        (tmp_path / name).mkdir()
        summary = {**summarise(rows), **extra}
        (tmp_path / name / "campaign.json").write_text(strict_json.dumps({"summary": summary, "runs": rows}))
    text = compare([tmp_path / "on", tmp_path / "co"])
    assert (
        "| on (seeds 0-1) | on board | 2 | 100.00 % | +0.00 | 10.0 / 10.0 / 10.0 s | +0.0 % / +0.0 % | 0 |"
        in text
    )
    # Seed 0 fell to 21 m of 25 (0.84 D_b): one verdict differs, and 50 points of runs at 0.9 D_b.
    assert (
        "| co (seeds 0-1) | companion, 10 Hz, 100 ms, loss 0 | 2 | 50.00 % | -50.00 | "
        "11.0 / 11.8 / 12.0 s | +10.0 % / +18.0 % | 1 |"
    ) in text
