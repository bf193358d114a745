"""MAVLink 2 signing end to end over vcan0 and UDP on 127.0.0.1: `ukwial autopilot --signing-key`
beside `ukwial sitl`. A ground station without the key uploads, arms and sets AUTO: nothing happens;
nor for a wrong key, MAVLink 1, an id outside the dialect, or a replay; a forged packet with a
far-future timestamp does not lock the signing GCS out. With the key (pymavlink
signing), the same steps upload the mission, arm and fly it."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import Origin, track_items
from autopilot.modes import Mode
from sitl.scenario import Scenario
from ukwial.gcs import GroundStation, upload_mission
from ukwial.stack import ROOT, Stack

SHORT = ROOT / "sitl" / "scenarios" / "short.toml"
KEY = bytes(range(200, 232))


def test_signed_ground_station_flies_unsigned_does_nothing(vcan0, tmp_path):
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(KEY.hex() + "\n")
    config = tmp_path / "vehicle.toml"
    text = (ROOT / "deploy" / "vehicle.toml").read_text()
    config.write_text(text.replace('signing_key = ""', f'signing_key = "{key_file}"', 1))
    stack = Stack(vcan0, tmp_path / "stack", True, SHORT, config=config, track_from_scenario=False)
    points = list(Scenario.load(SHORT).track.points)
    items = [i.to_message(1, 1) for i in track_items(points, Origin(54.52, 18.60))]
    signed = None
    try:
        unsigned = stack.start()  # it hears the vehicle (telemetry is signed, not secret)
        stack.wait_sim_time(3.0, 60)
        with pytest.raises(TimeoutError):
            upload_mission(unsigned, items, timeout_s=5.0)
        unsigned.send(
            mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
        )
        unsigned.send(
            mavlink.MAVLink_command_long_message(
                1,
                1,
                mavlink.MAV_CMD_DO_SET_MODE,
                0,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                Mode.AUTO,
                0,
                0,
                0,
                0,
                0,
            )
        )
        time.sleep(3.0)
        unsigned.drain()
        assert not [m for m in unsigned.seen if m.get_type() in ("COMMAND_ACK", "MISSION_REQUEST_INT")]
        hb = unsigned.wait_for("HEARTBEAT", 5.0, since=len(unsigned.seen))
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == Mode.MANUAL
        assert hb.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED

        # On the wire too: a wrong key (A3), MAVLink 1 (A4), an id outside the dialect (A8).
        wrong = GroundStation(stack.mav_port, component_id=192, signing_key=bytes(32))
        wrong.send(
            mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
        )
        v1 = mavlink.MAVLink(None, srcSystem=255, srcComponent=193)
        arm1 = mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        unsigned.send_bytes(arm1.pack(v1, force_mavlink1=True))
        unknown = bytearray(arm1.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=193)))
        unknown[7:10] = (60000).to_bytes(3, "little")
        unsigned.send_bytes(bytes(unknown))
        time.sleep(2.0)
        wrong.drain()
        assert not [m for m in wrong.seen if m.get_type() == "COMMAND_ACK"]
        wrong.close()

        signed = GroundStation(stack.mav_port, component_id=191, signing_key=KEY)
        signed.connect()
        # A forged packet on the signing GCS's own stream, stamped 2^48 - 1 (A6): it must not lock
        # the GCS out, as it does stock pymavlink (tests/test_mavlink_signing.py).
        forger = GroundStation(stack.mav_port, component_id=191, signing_key=bytes(range(32)))
        forger.mav.signing.timestamp = 2**48 - 1
        forger.send(
            mavlink.MAVLink_command_long_message(
                1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
            )
        )
        forger.close()
        # A replay (A2): the same signed bytes twice are answered once.
        speed = mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 0.8, -1, 0, 0, 0, 0
        )
        packet = speed.pack(signed.mav)
        signed.send_bytes(packet)
        signed.wait_for("COMMAND_ACK", 5.0, lambda m: m.command == mavlink.MAV_CMD_DO_CHANGE_SPEED)
        signed.send_bytes(packet)
        time.sleep(2.0)
        signed.drain()
        acks = [
            m
            for m in signed.seen
            if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_CHANGE_SPEED
        ]
        assert len(acks) == 1
        assert upload_mission(signed, items) == mavlink.MAV_MISSION_ACCEPTED
        assert signed.arm().result == mavlink.MAV_RESULT_ACCEPTED
        ack = signed.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.AUTO
        )
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.get_signed()
        stack.wait_for("STATUSTEXT", 400, lambda m: "Track complete" in m.text, gcs=signed)
        reached = sorted({m.seq for m in signed.seen if m.get_type() == "MISSION_ITEM_REACHED"})
        assert reached == list(range(1, len(items)))
        counters = {m.name: m.value for m in signed.seen if m.get_type() == "NAMED_VALUE_INT"}
        print(f"signing counters seen by the GCS: {counters}")
        assert counters["SIG_ON"] == 1 and counters["SIG_REJ"] >= 6 and counters["SIG_BAD"] >= 1
    finally:
        if signed is not None:
            signed.close()
        stack.stop()
        print(stack.logs())
