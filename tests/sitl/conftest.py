"""SITL harness: the simulator and the autopilot as two processes over a real SocketCAN vcan0, the test
as a ground station on MAVLink over 127.0.0.1. Run through ``deploy/with-vcan``; without vcan0 these
tests fail, never skip."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

ROOT = Path(__file__).resolve().parents[2]


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/sitl/" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(pytest.mark.sitl)


@pytest.fixture(scope="session")
def vcan0() -> str:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind(("vcan0",))
        s.close()
    except (OSError, AttributeError) as err:
        pytest.fail(f"vcan0 is not available ({err}); run the SITL tests through deploy/with-vcan")
    return "socketcan:vcan0"


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@dataclass
class GroundStation:
    """A minimal pymavlink ground station on a UDP socket talking to the autopilot's udpin endpoint."""

    port: int
    sock: socket.socket = field(init=False)
    mav: mavlink.MAVLink = field(init=False)
    seen: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", self.port))
        self.mav.seq = (self.mav.seq + 1) % 256

    def drain(self) -> list:
        out = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            out += self.mav.parse_buffer(data) or []
        self.seen += out
        return out

    def wait_for(self, kind: str, timeout_s: float, predicate=lambda m: True, poke=None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.drain():
                if m.get_type() == kind and predicate(m):
                    return m
            if poke is not None:
                poke()
            time.sleep(0.05)
        raise AssertionError(
            f"no {kind} within {timeout_s} s; saw {sorted({m.get_type() for m in self.seen})}"
        )

    def command(self, cmd: int, *params: float, timeout_s: float = 10.0):
        p = (*params, 0, 0, 0, 0, 0, 0, 0)[:7]
        self.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        return self.wait_for("COMMAND_ACK", timeout_s, lambda m: m.command == cmd)

    def connect(self, timeout_s: float = 60.0):
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
        )
        return self.wait_for("HEARTBEAT", timeout_s, poke=lambda: self.send(hb))

    def close(self) -> None:
        self.sock.close()


@dataclass
class Stack:
    """`ukwial sitl` and `ukwial autopilot` as child processes."""

    can: str
    tmp: Path
    lockstep: bool
    scenario: Path
    sitl: subprocess.Popen | None = None
    autopilot: subprocess.Popen | None = None
    gcs: GroundStation | None = None
    truth_path: Path = field(init=False)

    def __post_init__(self) -> None:
        self.truth_path = self.tmp / "truth.jsonl"
        self.dvl = f"127.0.0.1:{free_port(socket.SOCK_STREAM)}"
        self.mav_port = free_port()

    def _spawn(self, args: list[str], log_name: str) -> subprocess.Popen:
        with open(self.tmp / log_name, "w") as log:
            return subprocess.Popen(
                [sys.executable, "-m", "ukwial.cli", *args], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT
            )

    def start(self) -> GroundStation:
        clock = "--lockstep" if self.lockstep else "--realtime"
        self.sitl = self._spawn(
            [
                "sitl",
                "--scenario",
                str(self.scenario),
                "--can",
                self.can,
                clock,
                "--truth-log",
                str(self.truth_path),
                "--dvl",
                self.dvl,
            ],
            "sitl.log",
        )
        self.start_autopilot()
        self.gcs = GroundStation(self.mav_port)
        self.gcs.connect()
        return self.gcs

    def start_autopilot(self) -> None:
        self.autopilot = self._spawn(
            [
                "autopilot",
                "--config",
                str(ROOT / "deploy" / "vehicle.toml"),
                "--can",
                self.can,
                "--dvl",
                self.dvl,
                "--mavlink",
                f"udpin:127.0.0.1:{self.mav_port}",
                "--track-from",
                str(self.scenario),
            ],
            "autopilot.log",
        )

    def truth(self) -> list[dict]:
        out = []
        if not self.truth_path.exists():
            return out
        with open(self.truth_path) as f:
            for line in f:
                if line.endswith("\n"):
                    out.append(json.loads(line))
        return out

    def sim_time(self) -> float:
        t = self.truth()
        return t[-1]["t_s"] if t else 0.0

    def wait_sim_time(self, t_s: float, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while self.sim_time() < t_s:
            assert time.monotonic() < deadline, f"simulation did not reach {t_s} s"
            assert self.sitl.poll() is None, "SITL died: " + (self.tmp / "sitl.log").read_text()[-2000:]
            if self.gcs is not None:
                self.gcs.drain()
            time.sleep(0.2)

    def logs(self) -> str:
        return "\n".join(
            f"--- {n}\n" + (self.tmp / n).read_text()[-3000:]
            for n in ("sitl.log", "autopilot.log")
            if (self.tmp / n).exists()
        )

    def stop(self) -> None:
        for p in (self.autopilot, self.sitl):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in (self.autopilot, self.sitl):
            if p is not None:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        if self.gcs is not None:
            self.gcs.close()


@pytest.fixture
def stack_factory(vcan0, tmp_path) -> Iterator:
    stacks: list[Stack] = []

    def make(*, lockstep: bool, scenario: Path = ROOT / "sitl" / "scenarios" / "box.toml") -> Stack:
        s = Stack(vcan0, tmp_path, lockstep, scenario)
        stacks.append(s)
        return s

    yield make
    for s in stacks:
        s.stop()
        print(s.logs())
