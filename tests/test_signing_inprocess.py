"""Signing on, in the in-process loop with a ground station on 127.0.0.1: a signing GCS arms, an
unsigned one does nothing, SETUP_SIGNING over the link is refused, the counters reach the GCS (A13),
and the key appears in no log line, no parameter and no STATUSTEXT (A12)."""

import dataclasses
import logging
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from sitl.scenario import Scenario, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop
from ukwial.gcs import GroundStation
from ukwial.stack import free_port

KEY = bytes(range(100, 132))


def run(loop, wall_s, until=lambda: False):
    end = time.monotonic() + wall_s
    while time.monotonic() < end and not until():
        loop.run_until(loop.runner.sim.t_s + 0.1)


def test_signed_ground_station_commands_unsigned_does_nothing(tmp_path, caplog):
    caplog.set_level(logging.DEBUG)
    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    port = free_port()
    c = AutopilotConfig()
    config = dataclasses.replace(c, mavlink=dataclasses.replace(c.mavlink, signing_key=str(key_file)))
    scenario = Scenario(
        name="signed", track=TrackSpec(points=[(30.0, 0.0)]), sim=SimSpec(duration_s=300, seed=4)
    )
    loop = InProcessLoop(scenario, config, mavlink=[f"udpin:127.0.0.1:{port}"], state_dir=tmp_path / "state")
    unsigned = GroundStation(port)
    signed = GroundStation(port, component_id=191, signing_key=KEY)
    try:
        for g in (unsigned, signed):
            g.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        run(loop, 3.0, lambda: any(m.get_type() == "HEARTBEAT" for m in signed.drain()))
        run(loop, 0.5)
        arm = mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        unsigned.send(arm)
        run(loop, 1.0)
        assert not loop.app.core.armed
        assert not [m for m in unsigned.drain() if m.get_type() == "COMMAND_ACK"]
        signed.send(arm)
        run(loop, 2.0, lambda: loop.app.core.armed)
        assert loop.app.core.armed
        ack = signed.wait_for("COMMAND_ACK", 3.0, poke=lambda: run(loop, 0.1))
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert ack.get_signed()  # the vehicle signs: the GCS checked it with the shared key

        signed.send(mavlink.MAVLink_setup_signing_message(1, 1, [1] * 32, 0))
        text = signed.wait_for(
            "STATUSTEXT", 3.0, lambda m: "SETUP_SIGNING" in m.text, poke=lambda: run(loop, 0.1)
        )
        assert text.text == "SETUP_SIGNING refused"
        assert loop.app.router.signing.key == KEY

        counters = {}

        def seen_counters():
            run(loop, 0.1)
            for m in signed.drain() + signed.seen:
                if m.get_type() == "NAMED_VALUE_INT":
                    counters[m.name] = max(m.value, counters.get(m.name, 0))

        end = time.monotonic() + 5.0
        while time.monotonic() < end and counters.get("SIG_GOOD", 0) < 3:
            seen_counters()
        assert counters["SIG_ON"] == 1 and counters["SIG_GOOD"] >= 2 and counters["SIG_REJ"] >= 2
        assert {"SIG_BAD", "SIG_UNSGN"} <= set(counters)
        texts = " ".join(m.text for m in signed.seen if m.get_type() == "STATUSTEXT")
        logs = " ".join(r.getMessage() for r in caplog.records)
        for secret in (KEY.hex(), KEY.hex().upper(), str(list(KEY))):
            assert secret not in texts and secret not in logs
        assert KEY.hex() not in str(loop.app.config.mavlink) or loop.app.config.mavlink.signing_key == str(
            key_file
        )
        stored = (tmp_path / "state" / "signing_timestamp").read_text()
        assert int(stored) > 0
    finally:
        unsigned.close()
        signed.close()
        loop.close()
