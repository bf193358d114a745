"""Companion mode over vcan0 and real MAVLink sockets, every part its own process: ``ukwial sitl`` ->
vcan0 -> ``ukwial autopilot`` (standing in for ArduSub as the FC, its own avoidance and sonar off) <-
MAVLink over 127.0.0.1, through a MAVProxy router as on a companion computer <- ``ukwial companion``
<- the SITL's Ping360-protocol sonar over UDP."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from sitl.metrics import track_figures
from ukwial.stack import ROOT, free_port

P1 = ROOT / "sitl" / "scenarios" / "p1.toml"
D_B = 25.0
START_NORTH_M = 40.0  # where the vehicle starts in the SITL's frame; its dead reckoning starts at 0
# Three items: the encounter on leg 1, and the hand-back before its end, so every item is reached.
TRACK = [[250.0, 0.0], [265.0, 0.0], [265.0, 15.0]]


def _scenario(tmp_path: Path) -> Path:
    """P1 joined 40 s in (both 40 m on along their courses: the same encounter, 40 s less to wait)."""
    text = P1.read_text().replace("points = [[400.0, 0.0]]", f"points = {TRACK}")
    text = text.replace("[vehicle]\nnorth_m = 0.0", f"[vehicle]\nnorth_m = {START_NORTH_M}")
    text = text.replace("east_m = 141.42\ncourse_deg", "east_m = 101.42\ncourse_deg")
    path = tmp_path / "p1-mission.toml"
    # P1's 480 s kept: the mission ends by 300-360 s of simulated time, later the more the machine
    # starves the processes (each wall-clock hold costs simulated time), and the test ends with it.
    path.write_text(text)
    scenario = tomllib.loads(path.read_text())
    assert scenario["track"]["points"] == TRACK and scenario["vehicle"]["north_m"] == START_NORTH_M
    assert scenario["contacts"][0]["east_m"] == 101.42
    return path


def _distance(s) -> float:
    own, c = s["own"], s["contacts"][0]
    return math.hypot(c["north_m"] - own["north_m"], c["east_m"] - own["east_m"])


# Three processes on user-mode Linux's one CPU and a 3-item mission: 440 s at x0.9; this machine at
# its slowest (half its CPU stolen by the host) ran it at x0.2.
@pytest.mark.timeout(1800)
def test_companion_flies_the_fc_in_guided_for_p1_and_the_mission_resumes_at_its_item(stack_factory, tmp_path):
    stack = stack_factory(lockstep=True, scenario=_scenario(tmp_path))
    link = f"udpin:127.0.0.1:{free_port()}"
    gcs_link = f"udpin:127.0.0.1:{stack.mav_port}"
    # The FC forwards between the ground station's link and the companion's, as ArduSub routes.
    stack.autopilot_args = ["--mavlink", link, "--forward", link, "--forward", gcs_link]
    stack.config = tmp_path / "fc.toml"
    stack.config.write_text(
        '[avoidance]\nenabled = false\n[sonar]\nenabled = false\n[mavlink]\ntrusted = ["1:196"]\n'
    )
    companion = tmp_path / "companion.toml"
    companion.write_text(f"[avoidance]\nsafe_distance_m = {D_B}\n")
    gcs = stack.start()
    # MAVProxy routes between the FC and the companion (MAVProxy's own heartbeats, stream requests
    # and modules off: a router only), as a companion computer's router sits between them.
    routed = f"udpin:127.0.0.1:{free_port()}"
    with open(tmp_path / "mavproxy.log", "w") as log:
        router = subprocess.Popen(
            [
                sys.executable,
                str(Path(sys.executable).parent / "mavproxy.py"),
                f"--master={link.replace('udpin', 'udpout')}",
                f"--out={routed}",
                "--daemon",
                "--non-interactive",
                "--nowait",
                "--nodtr",
                "--streamrate=-1",
                "--heartbeat-rate=0",
                "--default-modules=link",
                f"--state-basedir={tmp_path}",
            ],
            cwd=tmp_path,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    try:
        stack.start_companion(companion, routed.replace("udpin", "udpout"))
        _fly(stack, gcs)
    finally:
        router.terminate()
        try:
            router.wait(timeout=20)
        except subprocess.TimeoutExpired:
            router.kill()
            router.wait()
    print((tmp_path / "mavproxy.log").read_text()[-1500:])


def _fly(stack, gcs) -> None:
    stack.wait_sim_time(3.0, 60)
    for _ in range(20):
        if gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED:
            break
        stack.wait_sim_time(stack.sim_time() + 0.5, 30)
    assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO).result == mavlink.MAV_RESULT_ACCEPTED
    stack.wait_for("MISSION_ITEM_REACHED", 600, lambda m: m.seq == len(TRACK))
    gcs.drain()
    truth = stack.truth()

    def of(src: tuple[int, int], kind: str):
        return [
            m
            for m in gcs.seen
            if m.get_type() == kind
            and m.get_header().srcSystem == src[0]
            and m.get_header().srcComponent == src[1]
        ]

    modes = [int(m.custom_mode) for m in of((1, 1), "HEARTBEAT")]
    changes = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    texts = [m.text for m in of((1, 196), "STATUSTEXT")]
    print("FC modes:", [Mode(m).name for m in changes], "companion:", texts)
    cpa = min(_distance(s) for s in truth)
    print(f"CPA {cpa:.1f} m (D_b {D_B})")
    # The ground station sees the companion (through the FC's routing), its takeover and hand-back.
    hb = of((1, 196), "HEARTBEAT")
    assert hb and hb[0].type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    flown = changes[changes.index(Mode.AUTO) :]  # from the ground station's AUTO on (MANUAL before)
    assert flown[:3] == [Mode.AUTO, Mode.GUIDED, Mode.AUTO], changes
    assert "Avoidance: taking over in GUIDED" in texts
    assert "Avoidance: back on track, AUTO at item 1" in texts
    assert of((1, 196), "AIS_VESSEL") and of((1, 196), "COLLISION")
    # Every item reached, the first one after the hand-back: the mission resumed at the item active.
    assert [m.seq for m in of((1, 1), "MISSION_ITEM_REACHED")] == [1, 2, 3]
    assert cpa >= D_B
    # It left the track to pass and came back to it: every turn point, the first one after the
    # hand-back, passed within 2.5 m (the onboard encounter test's tolerance at its track's end). In
    # one process: 0.36, 0.60 and 1.75 m, over vcan0 0.34, 0.47 and 1.33 m; legs this short overshoot
    # their 90 deg corner by up to 3.6 m, so there is no cross-track bound between them.
    assert max(abs(s["own"]["east_m"]) for s in truth) > D_B / 4
    # The mission is in the FC's frame, which its dead reckoning starts at 0; the truth starts 40 m on.
    closest = track_figures(truth, [(n + START_NORTH_M, e) for n, e in TRACK]).closest_m
    print("turn points passed within", [round(c, 2) for c in closest], "m")
    assert all(c <= 2.5 for c in closest)
    # Sweep in to setpoint out, measured by the companion and logged as it stops.
    stack.stop()
    (line,) = [ln for ln in (stack.workdir / "companion.log").read_text().splitlines() if "stopped" in ln]
    print(line)
    count = int(line.split("sweep end to setpoint: ")[1].split(",")[0])
    assert count >= 5 and "nan" not in line
