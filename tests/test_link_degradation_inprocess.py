"""SAFETY-CASES C11: the ground station's link through a relay on 127.0.0.1 that loses 30 % of the
datagrams each way and delays each by 0-150 ms (so some arrive out of order): the GCS failsafe
declares a loss only after a real silence of its timeout, the loss is reported in SYS_STATUS, and
nothing fails."""

from __future__ import annotations

import dataclasses
import itertools
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from autopilot.gcs_failsafe import GcsFailsafeParams
from ukwial.lab.lossy_relay import LossyRelay

from .test_mavlink_inprocess import Session

LOSS, JITTER_S, TIMEOUT_S = 0.3, 0.15, 3.0


def test_c11_a_lossy_link_gives_no_false_gcs_loss_and_its_loss_is_reported(tmp_path, monkeypatch):
    config = dataclasses.replace(
        AutopilotConfig(), gcs_failsafe=GcsFailsafeParams(enable=1, timeout_s=TIMEOUT_S)
    )
    monkeypatch.setattr("tests.test_mavlink_inprocess.AutopilotConfig", lambda: config)
    s = Session(tmp_path)
    relay = LossyRelay(s.port, loss=LOSS, jitter_s=JITTER_S, seed=11)
    relay.start()
    s.gcs.port = relay.port  # the ground station now talks through the relay
    declared: list[float] = []
    drop_rates: list[int] = []
    try:
        app = s.loop.app
        t0 = next_hb = next_value = time.monotonic()
        while time.monotonic() - t0 < 40.0:
            now = time.monotonic()
            if now >= next_hb:
                s.gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
                next_hb += 1.0
            if now >= next_value:  # a 10 Hz stream beside the heartbeat, as a GCS's own traffic
                s.gcs.send(mavlink.MAVLink_named_value_float_message(0, b"GCS", 1.0))
                next_value += 0.1
            was_lost = app.gcs.lost
            for m in s.run(0.02):
                if m.get_type() == "SYS_STATUS" and time.monotonic() - t0 > 12.0:
                    drop_rates.append(m.drop_rate_comm)
            if app.gcs.lost and not was_lost:
                declared.append(time.monotonic())
        beats = relay.delivered_heartbeats
        gaps = [(b - a, b) for a, b in itertools.pairwise(beats)]
        long_gaps = [g for g in gaps if g[0] > TIMEOUT_S + 0.3]
        print(
            f"{len(beats)} heartbeats delivered, longest gap {max(g for g, _ in gaps):.2f} s, "
            f"losses declared {len(declared)}, real gaps over the timeout {len(long_gaps)}, "
            f"drop_rate_comm {sorted(set(drop_rates))}, link quality {app.router.quality}"
        )
        # Every loss declared came after a real silence of the timeout (the heartbeat before it)...
        for t in declared:
            before = [b for b in beats if b < t]
            assert before and t - before[-1] >= TIMEOUT_S - 0.05, (t - before[-1]) if before else None
        # ...and every real silence well past it was declared.
        for _, end in long_gaps:
            assert any(end - 1.0 - TIMEOUT_S < t < end for t in declared)
        # SYS_STATUS reports about the 30 % lost of the ground station's packets (its last windows).
        assert drop_rates and all(1500 <= r <= 4500 for r in drop_rates), sorted(set(drop_rates))
        assert app.faults == {} and not s.loop.app.core.armed
    finally:
        relay.close()
        s.close()
