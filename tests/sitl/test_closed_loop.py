"""Two processes over vcan0: AUTO along the box track, command rate, ESC timeout, GUIDED setpoints."""

from __future__ import annotations

import math
import os
import subprocess
import time
from pathlib import Path

import can
import dronecan
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from autopilot.setpoint import velocity_setpoint
from drivers.canbus import DroneCANPort, data_type_id
from sitl.metrics import step_response, track_figures, unwrap_deg
from sitl.scenario import Scenario
from ukwial.stack import ROOT

RAW = data_type_id(dronecan.uavcan.equipment.esc.RawCommand)
STATUS = data_type_id(dronecan.uavcan.equipment.esc.Status)
AHRS = data_type_id(dronecan.uavcan.equipment.ahrs.Solution)
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED


def arm_and_mode(gcs, mode: Mode, within_s: float = 30.0) -> None:
    """Arm, then the mode, asked again while it is TEMPORARILY_REJECTED (navigation not yet healthy:
    the first DVL fix can take longer than the test's settling time on a loaded machine), as a
    ground station's operator would."""
    assert gcs.arm().result == ACCEPTED
    deadline = time.monotonic() + within_s
    while True:
        ack = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
        if ack.result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert ack.result == ACCEPTED


def listen(seconds: float) -> list:
    """Everything DroneCAN on vcan0 for ``seconds`` of wall time, from a third node."""
    port = DroneCANPort(can.Bus(interface="socketcan", channel="vcan0"), node_id=99)
    out = []
    try:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            out += port.poll(timeout_s=0.05)
    finally:
        port.close()
    return out


SHORT = ROOT / "sitl" / "scenarios" / "short.toml"


def test_auto_track_over_vcan0_lockstep(stack_factory):
    stack = stack_factory(lockstep=True, scenario=SHORT)
    gcs = stack.start()
    assert gcs.connect().type == mavlink.MAV_TYPE_SUBMARINE
    stack.wait_sim_time(3.0, 60)  # navigation converges on the first DVL reports
    arm_and_mode(gcs, Mode.AUTO)
    stack.wait_for("STATUSTEXT", 400, lambda m: "Track complete" in m.text)
    scenario = Scenario.load(stack.scenario)
    points = list(scenario.track.points)
    reached = [m.text for m in gcs.seen if m.get_type() == "STATUSTEXT" and "Reached turn point" in m.text]
    assert reached == [f"Reached turn point {i}" for i in range(1, 5)]
    figs = track_figures(stack.truth(), points)
    print(
        f"closest approach per turn point: {[round(c, 2) for c in figs.closest_m]} m; "
        f"cross-track RMS after leg 1 {figs.cross_track_rms_m:.3f} m (max {figs.cross_track_max_m:.2f} m)"
    )
    assert all(c <= 3.0 for c in figs.closest_m)
    assert figs.cross_track_rms_m < 1.0


def test_command_rate_and_esc_timeout_when_the_autopilot_dies(stack_factory):
    stack = stack_factory(lockstep=False)
    gcs = stack.start()
    stack.wait_sim_time(3.0, 60)
    arm_and_mode(gcs, Mode.AUTO)
    time.sleep(2.0)
    frames = listen(3.0)
    raw = [f for f in frames if f.data_type_id == RAW]
    ahrs = [f for f in frames if f.data_type_id == AHRS]
    span = frames[-1].stamp_s - frames[0].stamp_s
    rate = len(raw) / span
    print(f"RawCommand {rate:.1f} Hz, AHRS {len(ahrs) / span:.1f} Hz over {span:.2f} s of wall time")
    assert rate >= 20.0
    assert len(raw) >= 0.9 * len(ahrs)  # one command per AHRS sample
    running = {f.payload.esc_index: f.payload.rpm for f in frames if f.data_type_id == STATUS}
    assert any(abs(running[i]) > 100 for i in range(4)), running

    stack.autopilot.kill()  # SIGKILL: no goodbye, the commands just stop
    stack.autopilot.wait()
    killed_sim_s = stack.sim_time()
    killed_at = time.time()  # CAN frame stamps are wall-clock (kernel receive time)
    after = listen(2.5)
    status = [(f.stamp_s, f.payload.esc_index, f.payload.rpm) for f in after if f.data_type_id == STATUS]
    assert not any(f.data_type_id == RAW for f in after)
    # ESC timeout 0.5 s, then the rotor spins down (thrust lag 0.15 s): within 1.5 s of the kill every
    # thruster is below 1 N and its ESC reports under 5 % of full rpm.
    late = [(i, rpm) for t, i, rpm in status if t - killed_at > 1.5]
    assert late and all(abs(rpm) < 0.05 * 3500 for _, rpm in late), late
    stack.wait_sim_time(killed_sim_s + 2.0, 30)
    thrust = [s["thrust_n"] for s in stack.truth() if s["t_s"] >= killed_sim_s + 1.5]
    assert thrust and all(abs(f) < 1.0 for sample in thrust for f in sample), thrust[:3]
    before = [s["thrust_n"] for s in stack.truth() if killed_sim_s - 1.0 <= s["t_s"] <= killed_sim_s - 0.5]
    assert any(abs(f) > 20.0 for sample in before for f in sample)  # they were working before


def _stream(stack, gcs, setpoint, sim_s: float) -> None:
    """``setpoint`` every 0.25 s of simulated time for ``sim_s`` of it, as a companion would send it."""
    end = stack.sim_time() + sim_s
    deadline = time.monotonic() + 20 * sim_s  # a stalled simulation, not a slow one
    while (now := stack.sim_time()) < end:
        assert time.monotonic() < deadline, f"simulation stalled at {now:.1f} s"
        gcs.send(setpoint)
        stack.wait_sim_time(min(end, now + 0.25), 60)


def test_guided_heading_step_then_yaw_rate_then_timeout_hold(stack_factory):
    # Lockstep: on the realtime clock a starved guest delayed the plant behind the commands by
    # 0.3-0.5 s, and the yaw-rate loop (4 rad/s) oscillated; that delay was the SITL's, not the
    # vehicle's. The realtime properties (command rate, ESC timeout) are the test above's.
    stack = stack_factory(lockstep=True)
    gcs = stack.start()
    stack.wait_sim_time(3.0, 60)
    arm_and_mode(gcs, Mode.GUIDED)

    # 1. A 30 deg heading step at 0.5 m/s.
    t_step = stack.sim_time()
    start_heading = math.degrees(stack.truth()[-1]["own"]["heading_rad"])
    target = start_heading + 30.0
    _stream(stack, gcs, velocity_setpoint(surge_mps=0.5, heading_rad=math.radians(target)), 20.0)
    truth = [s for s in stack.truth() if s["t_s"] >= t_step - 1.0]
    r = step_response(
        [s["t_s"] for s in truth],
        unwrap_deg([s["own"]["heading_rad"] for s in truth]),
        start=start_heading,
        target=target,
        t_step=t_step,
    )
    print(
        f"30 deg heading step: overshoot {100 * r.overshoot_fraction:.1f} %, settled (5 %) in "
        f"{r.settling_time_s:.1f} s, final error {100 * r.final_error_fraction:.2f} %"
    )
    assert r.overshoot_fraction <= 0.10
    assert r.settling_time_s < 15.0
    assert r.final_error_fraction < 0.05

    # 2. A yaw-rate setpoint of 5 deg/s.
    t0 = stack.sim_time()
    _stream(stack, gcs, velocity_setpoint(surge_mps=0.5, yaw_rate_radps=math.radians(5.0)), 15.0)
    t_last = stack.sim_time()

    # 3. Setpoints stop: after ArduSub's 3 s velocity timeout the vehicle holds position and heading.
    stack.wait_for("STATUSTEXT", 10, lambda m: "timeout" in m.text)
    stack.wait_sim_time(t_last + 14.0, 120)
    truth = stack.truth()
    rate = [math.degrees(s["own"]["r_radps"]) for s in truth if t0 + 8 <= s["t_s"] <= t_last]
    mean_rate = sum(rate) / len(rate)
    print(f"yaw-rate setpoint 5.0 deg/s: followed at {mean_rate:.2f} deg/s")
    assert mean_rate == pytest.approx(5.0, abs=0.3)
    late = [s["own"] for s in truth if s["t_s"] >= t_last + 12.0]
    assert late
    worst_u = max(abs(o["u_mps"]) for o in late)
    worst_r = max(abs(math.degrees(o["r_radps"])) for o in late)
    headings = unwrap_deg([o["heading_rad"] for o in late])
    spread = max(headings) - min(headings)
    print(
        f"holding, 12 s after the last setpoint: |u| <= {worst_u:.3f} m/s, heading within {spread:.2f} deg "
        f"(|r| <= {worst_r:.2f} deg/s)"
    )
    # Held: the heading itself, not the instantaneous yaw rate, whose peak on this realtime clock
    # follows the machine's load (0.99 deg/s in one CI run, 0.25-0.33 deg/s in quiet ones, where the
    # heading stays within 0.1-0.15 deg). The spread follows the load too: 0.67 deg in a fresh-clone
    # run whose unit suite took 5 min 51 s against 3 min 13 s quiet; the 5 deg/s it was turning at
    # would take it 10 deg in this window.
    assert worst_u < 0.1 and spread < 1.0, (worst_u, spread, worst_r)


def _cpu_s(pid: int) -> float:
    """User plus system CPU seconds of a process, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_vcan0_down_and_up_mid_mission_is_said_waited_out_and_flown_on(stack_factory):
    """``ip link set vcan0 down`` under both processes, 3 s, then up (issue 28's CAN-down case)."""
    stack = stack_factory(lockstep=False)
    gcs = stack.start()
    stack.wait_sim_time(3.0, 60)
    arm_and_mode(gcs, Mode.AUTO)
    time.sleep(2.0)
    pid = stack.autopilot.pid
    gcs.drain()
    cpu0 = _cpu_s(pid)
    subprocess.run(["ip", "link", "set", "vcan0", "down"], check=True)
    down_at = time.monotonic()
    try:
        gcs.wait_for("STATUSTEXT", 5, lambda m: "CAN bus down" in m.text)
        said_s = time.monotonic() - down_at
        time.sleep(max(0.0, 3.0 - (time.monotonic() - down_at)))
        cpu = (_cpu_s(pid) - cpu0) / (time.monotonic() - down_at)
    finally:
        # Up whatever happened: every test after this one shares the guest's vcan0.
        subprocess.run(["ip", "link", "set", "vcan0", "up"], check=True)
    up_sim_s = stack.sim_time()
    gcs.wait_for("STATUSTEXT", 10, lambda m: "CAN bus back" in m.text)
    stack.wait_sim_time(up_sim_s + 5.0, 60)
    texts = [m.text for m in gcs.seen if m.get_type() == "STATUSTEXT"]
    print(f"said {said_s:.2f} s after the link went down; autopilot CPU {100 * cpu:.0f} % while down;", texts)
    assert said_s <= 1.0
    assert cpu < 0.5  # waiting out its timeouts, not spinning (a spin is a whole core)
    assert stack.autopilot.poll() is None and stack.sitl.poll() is None
    thrust = [max(abs(f) for f in s["thrust_n"]) for s in stack.truth() if s["t_s"] >= up_sim_s + 3.0]
    assert thrust and max(thrust) > 20.0  # the mission flies on
    gcs.drain()
    beats = [m for m in gcs.seen if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
    assert beats and beats[-1].custom_mode == Mode.AUTO
