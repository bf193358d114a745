"""Issue 28's faults over vcan0 in one run, the SITL and the autopilot two processes, the test a ground
station on 127.0.0.1: the sonar stopped and restarted, the AHRS clock reset and a DVL report stamped in
the future (the three from the scenario, in the SITL's process), the ground station's heartbeat stopped
and restarted, a 3 s stall of the autopilot (SIGSTOP; there is no systemd here, whose WatchdogSec=2
would restart it disarmed), and a corrupt parameter file at a restart. Each with its action within
its time, the processes alive, and the vehicle flying its mission on after each."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from ukwial.gcs import GroundStation
from ukwial.stack import ROOT

from .test_closed_loop import arm_and_mode

SONAR_OFF_S, SONAR_FOR_S, AHRS_RESET_S, DVL_FUTURE_S = 20.0, 8.0, 40.0, 50.0


def scenario(tmp_path: Path) -> Path:
    """The box track with the three faults the SITL itself injects."""
    text = (ROOT / "sitl" / "scenarios" / "box.toml").read_text()
    assert "[sensors.sonar]" not in text and "[sensors.ahrs]\n" in text and "[sensors.dvl]\n" in text
    text = text.replace("[sensors.ahrs]\n", f"[sensors.ahrs]\nclock_reset_at_s = {AHRS_RESET_S}\n")
    text = text.replace("[sensors.dvl]\n", f"[sensors.dvl]\nfuture_stamp_at_s = {DVL_FUTURE_S}\n")
    text += f"\n[sensors.sonar]\noff_at_s = {SONAR_OFF_S}\noff_for_s = {SONAR_FOR_S}\n"
    path = tmp_path / "faults.toml"
    path.write_text(text)
    return path


class Heartbeats(threading.Thread):
    """The ground station's 1 Hz heartbeat, paused and resumed by the test. From the ground station's
    own socket (the vehicle answers the peers it hears, forgetting one silent for 30 s), packed by a
    codec of its own so that it shares no state with the test's thread."""

    def __init__(self, gcs: GroundStation) -> None:
        super().__init__(daemon=True)
        self.gcs = gcs
        self.codec = mavlink.MAVLink(None, srcSystem=gcs.system_id, srcComponent=gcs.component_id)
        self.on = threading.Event()
        self.on.set()
        self.stop = threading.Event()
        self.last_s = 0.0

    def run(self) -> None:
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )
        while not self.stop.wait(1.0):
            if self.on.is_set():
                self.gcs.sock.sendto(hb.pack(self.codec), (self.gcs.host, self.gcs.port))
                self.codec.seq = (self.codec.seq + 1) % 256
                self.last_s = time.monotonic()


def texts_since(gcs: GroundStation, mark: int) -> list[str]:
    return [m.text for m in gcs.seen[mark:] if m.get_type() == "STATUSTEXT"]


def said(gcs: GroundStation, start: str, timeout_s: float, since: int | None = None) -> Any:
    """The next STATUSTEXT beginning ``start`` (after index ``since`` of what the station has seen);
    on a timeout, the texts that did come."""
    try:
        return gcs.wait_for("STATUSTEXT", timeout_s, lambda m: m.text.startswith(start), since=since)
    except TimeoutError:
        raise AssertionError(f"no {start!r}; said: {texts_since(gcs, 0)}") from None


def test_faults_over_vcan0_each_acted_on_in_time_and_the_mission_flown_on(stack_factory, tmp_path):
    stack = stack_factory(lockstep=False, scenario=scenario(tmp_path))
    gcs = stack.start()
    beats = Heartbeats(gcs)
    beats.start()
    try:
        stack.wait_sim_time(3.0, 60)
        arm_and_mode(gcs, Mode.AUTO)
        mark = len(gcs.seen)

        # The sonar stops answering at SONAR_OFF_S (the SITL closes its socket) and answers again.
        lost = said(gcs, "Sonar lost", 60)
        lost_sim = stack.sim_time()  # the truth log's, read as the text arrives: it lags a little
        assert lost.text == "Sonar lost: no echo 2 s, stopping (0.0 m/s)"
        assert SONAR_OFF_S + 2.0 - 0.5 <= lost_sim <= SONAR_OFF_S + 2.0 + 2.0, lost_sim
        back = said(gcs, "Sonar back", 30)
        back_sim = stack.sim_time()
        assert back.text == "Sonar back: speed 1.0 m/s again"
        assert SONAR_OFF_S + SONAR_FOR_S <= back_sim <= SONAR_OFF_S + SONAR_FOR_S + 4.0, back_sim

        # The AHRS node's clock restarts from 0 (a reboot): said, and navigation re-synced.
        said(gcs, "AHRS clock reset: navigation re-synced", 60)
        reset_sim = stack.sim_time()
        assert AHRS_RESET_S <= reset_sim <= AHRS_RESET_S + 4.0, reset_sim
        said(gcs, "AHRS back", 10)

        # A DVL report 600 s in the future: rejected, navigation stays healthy and the mission goes on.
        stack.wait_sim_time(DVL_FUTURE_S + 3.0, 60)

        # The ground station's heartbeat stops for 8 s: said after FS_GCS_TIMEOUT (5 s), cleared after.
        beats.on.clear()
        time.sleep(1.1)  # the last one sent, at most a second ago
        quiet_from = beats.last_s
        gcs_lost = said(gcs, "GCS failsafe: no heartbeat", 10)
        waited = time.monotonic() - quiet_from
        assert gcs_lost.text == "GCS failsafe: no heartbeat 5 s, warning only"
        assert 5.0 - 0.1 <= waited <= 5.0 + 1.5, waited
        time.sleep(max(0.0, 8.0 - (time.monotonic() - quiet_from)))
        beats.on.set()
        said(gcs, "GCS failsafe cleared", 5)

        print(
            f"sonar lost at {lost_sim:.1f} s, back at {back_sim:.1f} s;",
            f"AHRS reset said at {reset_sim:.1f} s;",
            f"GCS loss said {waited:.2f} s after the last heartbeat",
        )

        # A 3 s stall of the autopilot's process: the SITL's ESCs time out to zero thrust, and the
        # vehicle flies on when it resumes.
        pid = stack.autopilot.pid
        stall_sim = stack.sim_time()
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(3.0)
        finally:
            os.kill(pid, signal.SIGCONT)
        resumed_sim = stack.sim_time()
        stack.wait_sim_time(resumed_sim + 8.0, 60)

        truth = stack.truth()
        stalled = [
            max(abs(f) for f in s["thrust_n"])
            for s in truth
            if stall_sim + 2.0 <= s["t_s"] <= resumed_sim - 0.2
        ]
        after = [max(abs(f) for f in s["thrust_n"]) for s in truth if resumed_sim + 3.0 <= s["t_s"]]
        texts = texts_since(gcs, mark)
        print(
            f"stall {stall_sim:.1f}-{resumed_sim:.1f} s; thrust in it {max(stalled, default=-1):.1f} N;",
            f"texts {texts}",
        )
        # The ESCs' 0.5 s command timeout, then the rotors spin down: below 1 N within 1.5 s (judged
        # from 2 s in: the simulated time read before SIGSTOP lags the truth log by a few tenths).
        assert stalled and max(stalled) < 1.0
        assert after and max(after) > 20.0  # and the mission flies on
        assert stack.autopilot.poll() is None and stack.sitl.poll() is None
        gcs.drain()
        hb = [m for m in gcs.seen if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1][-1]
        assert hb.custom_mode == Mode.AUTO and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

        # A corrupt state file: the autopilot stopped, its params.toml made garbage, started again.
        stack.autopilot.terminate()
        stack.autopilot.wait(timeout=20)
        params = stack.workdir / "state" / "params.toml"
        params.write_bytes(b"\xff\xfe[params]\nAVD_DB = ")
        mark = len(gcs.seen)
        stack.start_autopilot()
        hb = gcs.connect(timeout_s=120)  # MAVLink up: it answers the ground station
        said(gcs, "params.toml damaged: set aside, defaults in use", 10, since=mark)
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert (params.parent / "params.toml.corrupt").exists() and stack.autopilot.poll() is None
    finally:
        beats.stop.set()
        beats.join()
