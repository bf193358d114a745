"""SAFETY-CASES F4: the wall clock stepped +-1 h (an NTP correction) under the armed vehicle, signing on,
a ground station on 127.0.0.1: no failsafe fires, control and the heartbeat carry on, and the signing
timestamps we send never go back."""

from __future__ import annotations

import dataclasses
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from autopilot.gcs_failsafe import GcsFailsafeParams
from autopilot.modes import Mode
from sitl.scenario import Scenario, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop
from ukwial.gcs import GroundStation
from ukwial.stack import free_port

KEY = bytes(range(7, 39))
STEPS = ((2.0, 3600.0), (4.5, 0.0), (7.0, -3600.0))  # (wall second of the run, clock offset from then)


def test_wall_clock_steps_cause_no_failsafe_and_signing_never_goes_back(tmp_path, monkeypatch):
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    c = AutopilotConfig()
    config = dataclasses.replace(
        c,
        mavlink=dataclasses.replace(c.mavlink, signing_key=str(key_file)),
        gcs_failsafe=GcsFailsafeParams(enable=3, timeout_s=2.0),
    )
    port = free_port()
    scenario = Scenario(
        name="f4", track=TrackSpec(points=[(400.0, 0.0)]), sim=SimSpec(duration_s=900, seed=4)
    )
    loop = InProcessLoop(scenario, config, mavlink=[f"udpin:127.0.0.1:{port}"], state_dir=tmp_path / "state")
    gcs = GroundStation(port, signing_key=KEY)
    real_time = time.time
    offset = [0.0]
    try:
        next_hb = [0.0]  # one schedule across the steps, so a step falls between heartbeats

        def run(wall_s: float, hb_every_s: float = 0.5) -> None:
            end = time.monotonic() + wall_s
            while time.monotonic() < end:
                if time.monotonic() >= next_hb[0]:
                    gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
                    next_hb[0] = time.monotonic() + hb_every_s
                loop.run_until(loop.runner.sim.t_s + 0.05)
                gcs.drain()

        run(2.5)
        for cmd, p1, p2 in (
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0),
            (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.AUTO),
        ):
            gcs.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, p1, p2, 0, 0, 0, 0, 0))
            run(0.5)
        app = loop.app
        assert app.core.armed and app.core.mode == Mode.AUTO
        monkeypatch.setattr(time, "time", lambda: real_time() + offset[0])
        seen0, cycles0, t0 = len(gcs.seen), app.cycles, time.monotonic()
        next_hb[0] = t0 + 0.25
        for at_s, step in STEPS:
            run(at_s - (time.monotonic() - t0))
            offset[0] = step
        run(9.5 - (time.monotonic() - t0))
        seen = gcs.seen[seen0:]
        texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
        beats = [m for m in seen if m.get_type() == "HEARTBEAT"]
        stamps = [int.from_bytes(bytes(m.get_msgbuf())[-12:-6], "little") for m in seen if m.get_signed()]
        print(f"{len(beats)} heartbeats, {app.cycles - cycles0} cycles, texts {texts}")
        assert not [t for t in texts if "failsafe" in t.lower() or "lost" in t.lower()], texts
        assert app.core.armed and app.core.mode == Mode.AUTO and app.faults == {}
        assert 8 <= len(beats) <= 11  # 1 Hz on the monotonic clock, across the steps
        assert len(stamps) > 100 and stamps == sorted(stamps)
        assert app.cycles - cycles0 > 100
    finally:
        gcs.close()
        loop.close()
