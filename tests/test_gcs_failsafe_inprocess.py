"""The ground-station failsafe over MAVLink on 127.0.0.1, the SITL in-process (SAFETY-CASES C1-C4):
no arming before the ground station's first heartbeat, another system's heartbeat does not count, the
loss is announced and acted on (hold position) after FS_GCS_TIMEOUT, and its return restores no mode."""

from __future__ import annotations

import time
from dataclasses import replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from autopilot.gcs_failsafe import GcsFailsafeParams
from autopilot.modes import Mode

from .test_mavlink_inprocess import Session

ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
TIMEOUT_S = 2.0


def heartbeat(session: Session, system_id: int = 255) -> None:
    session.gcs.send_bytes(
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(
            mavlink.MAVLink(None, srcSystem=system_id, srcComponent=190)
        )
    )


def test_gcs_loss_holds_position_and_its_return_restores_no_mode(tmp_path, monkeypatch):
    config = replace(AutopilotConfig(), gcs_failsafe=GcsFailsafeParams(enable=3, timeout_s=TIMEOUT_S))
    monkeypatch.setattr("tests.test_mavlink_inprocess.AutopilotConfig", lambda: config)
    s = Session(tmp_path, points=[(300.0, 0.0)])
    try:
        s.run(2.0)
        # C3: no ground station heard yet, so no autonomy; C4: another system's heartbeat is not one.
        heartbeat(s, 213)
        ack = s.command(ARM, 1)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        text = s.until("STATUSTEXT", lambda m: "ground station" in m.text).text
        assert text == "Arm: no ground station heartbeat yet"
        s.connect()
        assert s.command(ARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        mode = mavlink.MAV_CMD_DO_SET_MODE
        assert s.command(mode, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.AUTO).result == 0
        # C1: the heartbeat stops. Declared after the timeout (wall clock), with the action taken.
        heartbeat(s)
        t0 = time.monotonic()
        lost = s.until("STATUSTEXT", lambda m: m.text.startswith("GCS failsafe: no"), sim_s=0, wall_s=5.0)
        waited = time.monotonic() - t0
        assert lost.text == "GCS failsafe: no heartbeat 2 s, holding position"
        assert lost.severity == mavlink.MAV_SEVERITY_WARNING
        assert TIMEOUT_S - 0.05 <= waited <= TIMEOUT_S + 1.0, waited  # never early; acted on within 1 s
        hb = s.until("HEARTBEAT", lambda m: m.custom_mode == Mode.POSHOLD, sim_s=0, wall_s=3.0)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        # C2: the heartbeat is back: cleared at once, and the vehicle stays in POSHOLD.
        heartbeat(s)
        assert s.until("STATUSTEXT", lambda m: m.text == "GCS failsafe cleared", sim_s=0, wall_s=2.0)
        s.run_wall(1.5)
        assert s.until("HEARTBEAT", sim_s=0, wall_s=2.0).custom_mode == Mode.POSHOLD
    finally:
        s.close()
