"""The MAVLink endpoint over vcan0 with three independent ground stations: pymavlink (this test),
MAVProxy (its own process, driven through stdin), and MAVSDK-Python (its C++ MAVLink library)."""

from __future__ import annotations

import asyncio
import json
import math
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import Origin, save, track_items
from autopilot.modes import Mode
from autopilot.params import PARAMS
from sitl.scenario import Scenario
from ukwial.gcs import download_mission, param_get, param_set, upload_mission
from ukwial.stack import ROOT

SHORT = ROOT / "sitl" / "scenarios" / "short.toml"
ORIGIN = Origin(54.52, 18.60)  # deploy/vehicle.toml
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED


def mission_messages(points):
    return [i.to_message(1, 1) for i in track_items(points, ORIGIN)]


def same_item(a, b) -> bool:
    return all(getattr(a, f) == getattr(b, f) for f in ("seq", "frame", "command", "x", "y", "autocontinue"))


def test_pymavlink_mission_parameters_and_restart(stack_factory):
    stack = stack_factory(lockstep=True, scenario=SHORT)
    stack.track_from_scenario = False  # the track arrives as a mission
    gcs = stack.start()
    hb = gcs.connect()
    assert hb.type == mavlink.MAV_TYPE_SUBMARINE and mavutil.mode_string_v10(hb) == "MANUAL"

    gcs.send(mavlink.MAVLink_param_request_list_message(1, 1))
    gcs.wait_for("PARAM_VALUE", 30, lambda m: m.param_index == len(PARAMS) - 1)
    assert {m.param_id for m in gcs.seen if m.get_type() == "PARAM_VALUE"} == {p.name for p in PARAMS}
    assert param_set(gcs, "WPNAV_SPEED", 0.7) == 0.699999988079071  # float32 on the wire

    points = list(Scenario.load(SHORT).track.points)
    sent = mission_messages(points)
    assert len(sent) == 5  # home (item 0, as in ArduPilot) and four turn points
    assert upload_mission(gcs, sent) == mavlink.MAV_MISSION_ACCEPTED
    back = download_mission(gcs)
    assert len(back) == len(sent) and all(same_item(a, b) for a, b in zip(back, sent, strict=True))

    stack.wait_sim_time(3.0, 60)
    assert gcs.arm().result == ACCEPTED
    assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO).result == ACCEPTED
    hb = gcs.wait_for("HEARTBEAT", 10, lambda m: m.custom_mode == Mode.AUTO)
    assert mavutil.mode_string_v10(hb) == "AUTO"
    stack.wait_for("MISSION_ITEM_REACHED", 400, lambda m: m.seq == 4)
    reached = [m.seq for m in gcs.seen if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [1, 2, 3, 4]
    # The parameter changed behaviour: the cruise speed on the straight part of the first leg.
    u = [s["own"]["u_mps"] for s in stack.truth() if 8.0 <= s["own"]["north_m"] <= 18.0]
    print(f"cruise speed with WPNAV_SPEED=0.7: {statistics.median(u):.3f} m/s")
    assert abs(statistics.median(u) - 0.7) < 0.03

    # Restart the autopilot on the same state directory: parameters and mission survive.
    stack.autopilot.terminate()
    stack.autopilot.wait(timeout=20)
    stack.start_autopilot()
    gcs.connect()
    assert param_get(gcs, "WPNAV_SPEED") == 0.699999988079071
    again = download_mission(gcs)
    assert len(again) == len(sent) and all(same_item(a, b) for a, b in zip(again, sent, strict=True))


def test_mavproxy_ground_station(stack_factory, tmp_path):
    stack = stack_factory(lockstep=True, scenario=SHORT)
    stack.track_from_scenario = False
    stack.start()
    stack.gcs.wait_motors_healthy()  # the ESC nodes found: arming will not be asked to wait
    stack.gcs.close()  # MAVProxy is the only ground station on the link from here on
    stack.gcs = None
    wp = tmp_path / "mission.txt"
    save(wp, track_items([(20.0, 0.0), (35.0, 10.0)], ORIGIN))
    mavproxy = Path(sys.executable).parent / "mavproxy.py"
    proc = subprocess.Popen(
        [
            sys.executable,
            str(mavproxy),
            f"--master=udpout:127.0.0.1:{stack.mav_port}",
            "--source-system=250",
            "--nodtr",
            "--streamrate=-1",
            "--default-modules=wp,param,mode,arm,cmdlong,link,misc,log",
        ],
        cwd=tmp_path,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )

    def say(command: str, wait_s: float) -> None:
        assert proc.stdin is not None
        proc.stdin.write(command + "\n")
        proc.stdin.flush()
        time.sleep(wait_s)

    try:
        time.sleep(15.0)  # start-up and the first heartbeats (Python imports are slow under UML)
        say(f"wp load {wp}", 6)
        say("wp list", 6)
        say("status GLOBAL_POSITION_INT", 1)
        say("status ATTITUDE", 1)
        say("arm throttle", 3)
        say("mode AUTO", 3)
        say("status HEARTBEAT", 1)
        # 60 s simulated; lockstep under UML has run at x0.4 beside MAVProxy, so the wall bound is
        # only for a stalled simulation (it failed at 120 s, turn point 2 reached 4 s before it).
        stack.wait_sim_time(stack.sim_time() + 60.0, 600)
    finally:
        proc.terminate()
        try:
            out = proc.communicate(timeout=20)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate()[0]
    print(out[-4000:])
    assert "Detected vehicle 1:1" in out
    assert "Sent all 3 waypoints" in out and "TYPE_MISSION: ACCEPTED" in out
    assert "54.5201797" in out  # the first turn point, read back by `wp list`
    assert "GLOBAL_POSITION_INT {" in out and "ATTITUDE {" in out
    # At the origin, before it moves: within about 1 m of 54.52 N (a digit prefix "5452" failed on a
    # dead-reckoned 545199999, 1 cm south of it).
    lat = re.search(r"GLOBAL_POSITION_INT \{[^}]*lat : (-?\d+)", out)
    assert lat is not None and abs(int(lat.group(1)) * 1e-7 - ORIGIN.lat_deg) < 1e-5
    assert "COMPONENT_ARM_DISARM: ACCEPTED" in out and "ARMED" in out
    assert "DO_SET_MODE: ACCEPTED" in out and "Mode AUTO" in out and "custom_mode : 3" in out
    assert "Reached turn point 2" in out


def test_mavsdk_ground_station(stack_factory):
    stack = stack_factory(lockstep=True, scenario=SHORT)
    stack.track_from_scenario = False
    stack.start()
    stack.gcs.wait_motors_healthy()  # the ESC nodes found: arming will not be asked to wait
    stack.gcs.close()
    stack.gcs = None
    result = asyncio.run(asyncio.wait_for(_mavsdk_session(stack.mav_port), 240))
    print(json.dumps(result, indent=1))
    assert result["vehicle_type_submarine"]
    assert abs(result["position"][0] - 54.52) < 1e-3 and abs(result["position"][1] - 18.60) < 1e-3
    assert 0.0 <= result["heading_deg"] < 360.0
    assert result["armed_before"] is False and result["armed_after"] is True
    assert result["custom_mode_before"] == Mode.MANUAL and result["custom_mode_after"] == Mode.AUTO
    assert result["uploaded"] == result["downloaded"]
    assert result["mission_start_ack"] == ACCEPTED
    assert result["reached"] == [1, 2]


async def _mavsdk_session(port: int) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mavlink_direct import MavlinkMessage
    from mavsdk.plugins.mission_raw import MissionItem as RawItem

    async def first(gen):
        async for x in gen:
            return x
        return None

    out: dict = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=60.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, raw, action, direct = (
            TelemetryAsync(system),
            MissionRawAsync(system),
            ActionAsync(system),
            MavlinkDirectAsync(system),
        )
        out["vehicle_type_submarine"] = (
            "SUB" in str(await system.vehicle_type()).upper() or int(await system.vehicle_type()) == 5
        )
        pos = await first(tel.subscribe_position())
        out["position"] = [pos.latitude_deg, pos.longitude_deg]
        out["heading_deg"] = (await first(tel.subscribe_heading())).heading_deg
        out["armed_before"] = await first(tel.subscribe_armed())
        # MAVSDK 4.1 has no table for ArduSub's modes ("Cannot translate flight mode ... MAV_TYPE: 12"):
        # its FlightMode is UNKNOWN for a submarine, so the mode is read from HEARTBEAT.custom_mode.
        hb = await first(direct.subscribe_message("HEARTBEAT"))
        out["custom_mode_before"] = json.loads(hb.fields_json)["custom_mode"]
        items = []
        for it in track_items([(20.0, 0.0), (35.0, 10.0)], ORIGIN):
            items.append(
                RawItem(
                    it.seq,
                    it.frame,
                    it.command,
                    int(it.seq == 1),
                    it.autocontinue,
                    it.param1,
                    it.param2,
                    it.param3,
                    math.nan,
                    it.x,
                    it.y,
                    it.z,
                    0,
                )
            )
        await raw.upload_mission(items)
        out["uploaded"] = [[i.seq, i.x, i.y] for i in items]
        out["downloaded"] = [[i.seq, i.x, i.y] for i in await raw.download_mission()]
        await asyncio.sleep(2.0)
        await action.arm()
        # start_mission() would set the mode through the same missing table; MISSION_START is the
        # MAVLink command for it, sent through MAVSDK's own command sender.
        fields = {
            "target_system": 1,
            "target_component": 1,
            "command": mavlink.MAV_CMD_MISSION_START,
            "confirmation": 0,
            **{f"param{i}": 0 for i in range(1, 8)},
        }
        ack = await direct.send_command(MavlinkMessage("COMMAND_LONG", 0, 0, 1, 1, json.dumps(fields)))
        out["mission_start_ack"] = json.loads(ack.fields_json)["result"]
        out["armed_after"] = await first(tel.subscribe_armed())
        async for m in direct.subscribe_message("HEARTBEAT"):
            mode = json.loads(m.fields_json)["custom_mode"]
            if mode == Mode.AUTO:
                break
        out["custom_mode_after"] = mode
        reached = []
        async for m in direct.subscribe_message("MISSION_ITEM_REACHED"):
            reached.append(json.loads(m.fields_json)["seq"])
            if reached[-1] == 2:
                break
        out["reached"] = reached
    return out
