"""The SITL harness's waits: budgets of simulated time, read from the truth log, that a slow machine
stretches in wall time but cannot fail, and that still fail on a stalled simulation."""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ukwial.gcs import GroundStation
from ukwial.stack import Stack


def _stack(tmp_path) -> Stack:
    stack = Stack("virtual:none", tmp_path / "stack", True, tmp_path / "none.toml")
    stack.gcs = GroundStation(port=9)  # never sent to: these waits only read
    return stack


def _advance(stack: Stack, until_s: float, step_s: float, wall_per_step_s: float) -> None:
    with open(stack.truth_path, "a") as f:
        t = 0.0
        while t < until_s:
            f.write(json.dumps({"t_s": t}) + "\n")
            f.flush()
            t += step_s
            time.sleep(wall_per_step_s)


def _heartbeat_to(gcs: GroundStation) -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, 12, 0, 0, 0, 3)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(hb.pack(mav), gcs.sock.getsockname())


def test_a_message_within_the_simulated_budget_is_returned(tmp_path):
    stack = _stack(tmp_path)
    # A slow simulation: 3 s simulated over about 1.5 s of wall time, the heartbeat at its end.
    clock = threading.Thread(target=_advance, args=(stack, 3.0, 0.1, 0.05))
    clock.start()
    clock.join()
    _heartbeat_to(stack.gcs)
    assert stack.wait_for("HEARTBEAT", 5.0).type == mavlink.MAV_TYPE_SUBMARINE
    stack.gcs.close()


def test_the_budget_is_simulated_time_not_wall_time(tmp_path):
    stack = _stack(tmp_path)
    _advance(stack, 1.0, 0.1, 0.0)
    clock = threading.Thread(target=_advance, args=(stack, 60.0, 1.0, 0.1))
    clock.start()
    with pytest.raises(TimeoutError, match=r"within 2\.0 s simulated"):
        stack.wait_for("HEARTBEAT", 2.0)
    assert clock.is_alive()  # it gave up at its budget, long before the simulation's 60 s
    clock.join()
    stack.gcs.close()


def test_a_stalled_simulation_fails_the_wait(tmp_path):
    stack = _stack(tmp_path)
    _advance(stack, 1.0, 0.1, 0.0)
    with pytest.raises(TimeoutError, match="stalled"):
        stack.wait_for("HEARTBEAT", 100.0, stall_s=1.5)
    stack.gcs.close()
