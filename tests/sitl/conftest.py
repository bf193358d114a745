"""SITL harness: the simulator and the autopilot as two processes over a real SocketCAN vcan0, the test
as a ground station on MAVLink over 127.0.0.1. Run through ``deploy/with-vcan``; without vcan0 these
tests fail, never skip."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from ukwial.stack import ROOT, Stack

# A SITL test's waits are budgets of simulated time (Stack.wait_for), since its wall time follows the
# machine (x0.3 in one CI run); this cap only catches a hang that the stall check misses.
SITL_TIMEOUT_S = 1200


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/sitl/" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(pytest.mark.sitl)
            if item.get_closest_marker("timeout") is None:
                item.add_marker(pytest.mark.timeout(SITL_TIMEOUT_S))


@pytest.fixture(scope="session")
def vcan0() -> str:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind(("vcan0",))
        s.close()
    except (OSError, AttributeError) as err:
        pytest.fail(f"vcan0 is not available ({err}); run the SITL tests through deploy/with-vcan")
    return "socketcan:vcan0"


@pytest.fixture
def stack_factory(vcan0, tmp_path) -> Iterator:
    stacks: list[Stack] = []
    flags = int(Path("/sys/class/net/vcan0/flags").read_text(), 16)
    if not flags & 0x1:  # IFF_UP; a socket binds to a down interface, so the check above passes
        pytest.fail("vcan0 is down: a test before this one left it so")

    def make(*, lockstep: bool, scenario: Path = ROOT / "sitl" / "scenarios" / "box.toml") -> Stack:
        s = Stack(vcan0, tmp_path / f"stack{len(stacks)}", lockstep, scenario)
        stacks.append(s)
        return s

    yield make
    for s in stacks:
        s.stop()
        print(s.logs())
