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

# pytest's 300 s (pyproject) guards against a hang. A SITL test's wall time follows the machine: the
# abeam encounter took 299 s in one CI run, and all three encounters passed 300 s on a loaded one.
SITL_TIMEOUT_S = 600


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

    def make(*, lockstep: bool, scenario: Path = ROOT / "sitl" / "scenarios" / "box.toml") -> Stack:
        s = Stack(vcan0, tmp_path / f"stack{len(stacks)}", lockstep, scenario)
        stacks.append(s)
        return s

    yield make
    for s in stacks:
        s.stop()
        print(s.logs())
