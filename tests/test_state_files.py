"""Durable state (issue 28): a damaged parameter or mission file is set aside and the vehicle starts on
the defaults with MAVLink up, saying so; a broken config file is a clear error naming it; and state
writes killed at any instant leave each file old or new, never torn."""

from __future__ import annotations

import os
import random
import signal
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import params as parameters
from autopilot.config import AutopilotConfig
from autopilot.state_files import stored_mission, stored_params
from drivers import storage
from drivers.errors import ConfigError

from .test_mavlink_inprocess import Session

DAMAGE = {
    "not UTF-8": b"\xff\xfe[params]\nAVD_DB = 30.0\n",
    "not TOML": b"[params\nAVD_DB = 30.0\n",
    "empty": b"",
    "out of range": b"[params]\nAVD_DB = 1.0\n",
    "not a table": b"params = 3\n",
    "torn": b"[params]\nAVD_DB = ",  # cut mid-line
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_a_damaged_parameter_file_is_set_aside_and_the_defaults_used(tmp_path, kind):
    path = tmp_path / "params.toml"
    path.write_bytes(DAMAGE[kind])
    config, said = stored_params(AutopilotConfig(), tmp_path)
    assert config == AutopilotConfig() and said == ["params.toml damaged: set aside, defaults in use"]
    assert not path.exists() and (tmp_path / "params.toml.corrupt").read_bytes() == DAMAGE[kind]


def test_a_good_parameter_file_is_applied_and_a_second_damage_kept_beside_the_first(tmp_path):
    (tmp_path / "params.toml").write_text("[params]\nAVD_DB = 30.0\n")
    config, said = stored_params(AutopilotConfig(), tmp_path)
    assert config.avoidance.safe_distance_m == 30.0 and said == []
    for _ in range(2):
        (tmp_path / "params.toml").write_bytes(b"\xff")
        stored_params(AutopilotConfig(), tmp_path)
    assert (tmp_path / "params.toml.corrupt").exists() and (tmp_path / "params.toml.corrupt.1").exists()


def test_a_damaged_mission_file_is_set_aside(tmp_path):
    path = tmp_path / "mission.waypoints"
    for data in (b"", b"QGC WPL 110\n0\t0\t0\tgarbage\n", b"\xff\xfe"):
        path.write_bytes(data)
        items, said = stored_mission(path)
        assert items == [] and said == ["mission.waypoints damaged: set aside, no mission"]
        assert not path.exists()
    assert stored_mission(path) == ([], [])  # none stored: nothing to say


def test_a_broken_config_file_is_a_clear_error_naming_it(tmp_path):
    path = tmp_path / "vehicle.toml"
    path.write_bytes(b"[avoidance]\nsafe_distance_m = \xff\n")
    with pytest.raises(ConfigError, match=r"vehicle\.toml: not UTF-8"):
        AutopilotConfig.load(path)


def test_with_damaged_state_the_vehicle_starts_disarmed_on_defaults_and_the_station_is_told(tmp_path):
    (tmp_path / "params.toml").write_bytes(DAMAGE["not UTF-8"])
    (tmp_path / "mission.waypoints").write_bytes(b"QGC WPL 110\n0\t1\n")
    s = Session(tmp_path)
    try:
        s.connect()  # MAVLink is up: the ground station's first heartbeat is answered
        texts = []
        end = time.monotonic() + 3.0
        while len(texts) < 2 and time.monotonic() < end:
            texts += [(m.severity, m.text) for m in s.run(0.1) if m.get_type() == "STATUSTEXT"]
        texts += [(m.severity, m.text) for m in s.gcs.seen if m.get_type() == "STATUSTEXT"]
        assert (mavlink.MAV_SEVERITY_CRITICAL, "params.toml damaged: set aside, defaults in use") in texts
        assert (mavlink.MAV_SEVERITY_CRITICAL, "mission.waypoints damaged: set aside, no mission") in texts
        app = s.loop.app
        assert not app.core.armed and app.config.avoidance.safe_distance_m == 25.0  # not the file's 30
        assert (tmp_path / "params.toml.corrupt").exists() and (
            tmp_path / "mission.waypoints.corrupt"
        ).exists()
        ack = s.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 0)  # and it answers commands
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        s.close()


def test_durable_write_syncs_the_file_before_the_rename_and_the_directory_after(tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (calls.append("replace"), real_replace(a, b))[1])
    storage.durable_write(tmp_path / "x.toml", "a = 1\n")
    assert calls == ["fsync", "replace", "fsync"]


def test_a_thousand_kills_mid_write_leave_every_file_old_or_new(tmp_path):
    """1 000 writers killed (SIGKILL) at random instants of a durable write of params.toml: each time
    the file reads whole as the old or the new parameters. A killed process leaves the kernel's page
    cache behind, so this checks the write-and-rename protocol; the order of its syncs, which a power
    cut needs besides, is the test above."""
    path = tmp_path / "params.toml"
    texts = [
        f"[params]\nAVD_DB = {25.0 + k}\nAVD_SPEED = {0.5 + 0.01 * k}\n" + "# pad\n" * (k * 37 % 400)
        for k in range(8)
    ]
    storage.durable_write(path, texts[0])
    rng = random.Random(4)
    seen = set()
    for cut in range(1000):
        pid = os.fork()
        if pid == 0:  # the writer: one durable write after another until it is killed
            k = cut
            while True:
                k += 1
                storage.durable_write(path, texts[k % len(texts)])
        time.sleep(rng.uniform(0.0, 0.004))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        text = path.read_text()
        assert text in texts, f"torn at cut {cut}: {text!r}"
        assert parameters.load_overrides(path)["AVD_DB"] >= 25.0
        seen.add(text)
    assert len(seen) > 1  # the writes did happen between the kills
