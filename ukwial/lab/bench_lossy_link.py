"""``ukwial bench lossylink``: SAFETY-CASES C11, the ground station's link degraded for ``--seconds``.

The vehicle in process (its simulation paced to the wall clock, as the GCS failsafe's timeout is),
a ground station on 127.0.0.1 sending its heartbeat at 1 Hz and a 4 Hz stream beside it, through
:class:`ukwial.lab.lossy_relay.LossyRelay`: 30 % of the datagrams lost each way, 0-150 ms of delay,
the downlink held to 57 600 baud. FS_GCS_TIMEOUT 5 s (ArduSub's), warn only. Reports each loss the
vehicle declared against the silences the relay's output really had (a declaration with no silence
of the timeout before it is a false one), the drop rate SYS_STATUS reported against the relay's
count, and faults. Writes ``DIR/lossylink.json``.
"""

from __future__ import annotations

import dataclasses
import itertools
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from autopilot.gcs_failsafe import GcsFailsafeParams
from drivers import strict_json
from sitl.scenario import Scenario, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop
from ukwial.gcs import GroundStation
from ukwial.lab.lossy_relay import LossyRelay
from ukwial.stack import free_port

TIMEOUT_S = 5.0


def run_lossy_link(
    out: Path, *, seconds: float = 600.0, loss: float = 0.3, jitter_s: float = 0.15, baud: float = 57600.0
) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    config = dataclasses.replace(
        AutopilotConfig(), gcs_failsafe=GcsFailsafeParams(enable=1, timeout_s=TIMEOUT_S)
    )
    port = free_port()
    track = TrackSpec(points=[(400.0, 0.0), (400.0, 400.0), (0.0, 400.0), (0.0, 0.0)])
    scenario = Scenario(name="lossy", track=track, sim=SimSpec(duration_s=seconds + 120.0, seed=3))
    with tempfile.TemporaryDirectory() as tmp:
        loop = InProcessLoop(scenario, config, mavlink=[f"udpin:127.0.0.1:{port}"], state_dir=Path(tmp))
        relay = LossyRelay(port, loss=loss, jitter_s=jitter_s, seed=5, downlink_bps=baud)
        relay.start()
        gcs = GroundStation(relay.port)
        declared: list[float] = []
        drop_rates: list[int] = []
        try:
            app = loop.app
            t0 = next_hb = next_value = time.monotonic()
            while (now := time.monotonic()) - t0 < seconds:
                if now >= next_hb:
                    gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
                    next_hb += 1.0
                if now >= next_value:
                    gcs.send(mavlink.MAVLink_named_value_float_message(0, b"GCS", 1.0))
                    next_value += 0.25
                was_lost = app.gcs.lost
                loop.run_until(min(loop.runner.sim.t_s + 0.02, now - t0))
                drop_rates += [m.drop_rate_comm for m in gcs.drain() if m.get_type() == "SYS_STATUS"]
                if app.gcs.lost and not was_lost:
                    declared.append(time.monotonic())
                time.sleep(0.002)
            faults = dict(app.faults)
        finally:
            gcs.close()
            relay.close()
            loop.close()
    beats = relay.delivered_heartbeats

    def silence_before(t: float) -> float:
        before = [b for b in beats if b < t]
        return t - before[-1] if before else float("inf")

    false = [t for t in declared if silence_before(t) < TIMEOUT_S - 0.05]
    gaps = [b - a for a, b in itertools.pairwise(beats)]
    long_gaps = [g for g in gaps if g > TIMEOUT_S + 0.3]
    c = relay.counts
    reported = drop_rates[10:]  # after the first windows
    result = {
        "seconds": seconds,
        "loss": loss,
        "jitter_s": jitter_s,
        "downlink_baud": baud,
        "heartbeats_delivered": len(beats),
        "longest_silence_s": round(max(gaps, default=0.0), 2),
        "silences_over_timeout": len(long_gaps),
        "losses_declared": len(declared),
        "false_losses": len(false),
        "uplink_loss_true": round(c["up_lost"] / max(c["up"], 1), 4),
        "drop_rate_comm_reported": {
            "min": min(reported, default=None),
            "median": statistics.median(reported) if reported else None,
            "max": max(reported, default=None),
            "n": len(reported),
        },
        "relay_counts": c,
        "faults": faults,
    }
    (out / "lossylink.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    print(
        f"C11, {seconds:.0f} s at {100 * loss:.0f} % loss, {1000 * jitter_s:.0f} ms jitter, "
        f"{baud:.0f} baud down: "
        f"{len(declared)} losses declared, {len(false)} false, {len(long_gaps)} real silences over "
        f"{TIMEOUT_S:.0f} s (longest {result['longest_silence_s']} s); drop_rate_comm median "
        f"{result['drop_rate_comm_reported']['median']} (true uplink loss {result['uplink_loss_true']}); "
        f"faults {faults}"
    )
    return result
