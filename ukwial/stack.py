"""`ukwial sitl` and `ukwial autopilot` as two child processes, for the SITL tests and benchmarks."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ukwial.gcs import GroundStation

ROOT = Path(__file__).resolve().parents[1]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@dataclass
class Stack:
    can: str
    workdir: Path
    lockstep: bool
    scenario: Path
    config: Path = ROOT / "deploy" / "vehicle.toml"
    track_from_scenario: bool = True
    autopilot_args: list[str] = field(default_factory=list)  # more of ``ukwial autopilot``'s options
    sitl: subprocess.Popen[bytes] | None = None
    autopilot: subprocess.Popen[bytes] | None = None
    companion: subprocess.Popen[bytes] | None = None
    gcs: GroundStation | None = None
    truth_path: Path = field(init=False)
    dvl: str = field(init=False)
    mav_port: int = field(init=False)
    sonar: str = field(init=False)

    def __post_init__(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.truth_path = self.workdir / "truth.jsonl"
        self.dvl = f"127.0.0.1:{free_port(socket.SOCK_STREAM)}"
        self.mav_port = free_port()
        self.sonar = f"127.0.0.1:{free_port()}"

    def _spawn(self, args: list[str], log_name: str) -> subprocess.Popen[bytes]:
        with open(self.workdir / log_name, "w") as log:
            return subprocess.Popen(
                [sys.executable, "-m", "ukwial.cli", *args], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT
            )

    def start(self, connect_timeout_s: float = 180.0) -> GroundStation:
        # Under user-mode Linux a cold start of the two processes' imports has taken 75-90 s.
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
                "--sonar",
                self.sonar,
            ],
            "sitl.log",
        )
        self.start_autopilot(self.autopilot_args)
        self.gcs = GroundStation(self.mav_port)
        self.gcs.connect(connect_timeout_s)
        return self.gcs

    def start_autopilot(self, extra: list[str] | None = None) -> None:
        self.autopilot = self._spawn(
            [
                "autopilot",
                "--config",
                str(self.config),
                "--can",
                self.can,
                "--dvl",
                self.dvl,
                "--sonar",
                self.sonar,
                "--mavlink",
                f"udpin:127.0.0.1:{self.mav_port}",
                # Each stack its own mission, parameters and .tlog: nothing leaks between tests.
                "--state-dir",
                str(self.workdir / "state"),
                *(["--track-from", str(self.scenario)] if self.track_from_scenario else []),
                *(extra or []),
            ],
            "autopilot.log",
        )

    def start_companion(self, config: Path, fc: str) -> None:
        """``ukwial companion`` on the SITL's sonar, steering the autopilot (as the FC) at ``fc``."""
        self.companion = self._spawn(
            [
                "companion",
                "--config",
                str(config),
                "--fc",
                fc,
                "--sonar",
                self.sonar,
                "--state-dir",
                str(self.workdir / "companion"),
            ],
            "companion.log",
        )

    def truth(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        if not self.truth_path.exists():
            return out
        with open(self.truth_path) as f:
            for line in f:
                if line.endswith("\n"):
                    out.append(json.loads(line))
        return out

    def contact_log(self) -> list[dict[str, Any]]:
        """The autopilot's contact log: a record per sweep with its confirmed contacts and their sigmas."""
        path = self.workdir / "state" / "logs" / "contacts.jsonl"
        if not path.exists():
            return []
        with open(path) as f:
            return [json.loads(line) for line in f if line.endswith("\n")]

    def sim_time(self) -> float:
        """Simulated time of the last complete truth line (reads only the file's tail)."""
        if not self.truth_path.exists():
            return 0.0
        with open(self.truth_path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            lines = f.read().split(b"\n")
        for line in reversed(lines[:-1]):  # the last piece is a partial line or empty
            try:
                return float(json.loads(line)["t_s"])
            except (ValueError, KeyError):
                continue
        return 0.0

    def wait_sim_time(self, t_s: float, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while self.sim_time() < t_s:
            if time.monotonic() > deadline:
                raise TimeoutError(f"simulation did not reach {t_s} s")
            if self.sitl is not None and self.sitl.poll() is not None:
                raise RuntimeError("SITL died:\n" + self.logs())
            if self.gcs is not None:
                self.gcs.drain()
            time.sleep(0.2)

    def wait_for(
        self,
        kind: str,
        sim_s: float,
        predicate: Callable[[Any], bool] = lambda m: True,
        gcs: GroundStation | None = None,
        stall_s: float = 120.0,
    ) -> Any:
        """The ground station's first matching message within ``sim_s`` of simulated time. A slow
        machine stretches the budget in wall time but cannot fail it; a simulation that stops
        advancing for ``stall_s`` of wall time, or a SITL that dies, does."""
        station = gcs if gcs is not None else self.gcs
        assert station is not None, "start() the stack first"
        end = self.sim_time() + sim_s
        seen_t, seen_at = self.sim_time(), time.monotonic()
        scan_from = station._cursor
        while True:
            try:
                return station.wait_for(kind, 1.0, predicate, since=scan_from)
            except TimeoutError:
                # Scanned up to here: rescanning from the cursor every second took a third of user-mode
                # Linux's one CPU by the end of a mission, starving the processes under test.
                scan_from = len(station.seen)
            t, now = self.sim_time(), time.monotonic()
            if t >= end:
                kinds = sorted({m.get_type() for m in station.seen})
                raise TimeoutError(f"no {kind} within {sim_s} s simulated (at t={t:.1f} s); saw {kinds}")
            if t > seen_t:
                seen_t, seen_at = t, now
            elif now - seen_at > stall_s:
                raise TimeoutError(f"simulation stalled at t={t:.1f} s for {stall_s} s waiting for {kind}")
            if self.sitl is not None and self.sitl.poll() is not None:
                raise RuntimeError("SITL died:\n" + self.logs())
            if station is not self.gcs and self.gcs is not None:
                self.gcs.drain()

    def logs(self) -> str:
        parts = []
        for name in ("sitl.log", "autopilot.log", "companion.log"):
            p = self.workdir / name
            if p.exists():
                parts.append(f"--- {name}\n" + p.read_text()[-3000:])
        return "\n".join(parts)

    def stop(self) -> None:
        for p in (self.companion, self.autopilot, self.sitl):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in (self.companion, self.autopilot, self.sitl):
            if p is not None:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        if self.gcs is not None:
            self.gcs.close()
