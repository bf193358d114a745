"""systemd's notify protocol: READY=1, WATCHDOG=1 at half of WatchdogSec from the control loop (so a
loop stalled for longer is killed and restarted), STOPPING=1; inert without systemd; a broken
environment or a gone systemd never stops the autopilot."""

from __future__ import annotations

import configparser
import itertools
import os
import socket
import threading
import time

import pytest

from drivers.sd_notify import ServiceNotifier
from tests.test_mavlink_inprocess import session  # noqa: F401  (the in-process autopilot fixture)
from ukwial.stack import ROOT


@pytest.fixture
def systemd(tmp_path):
    """A Unix datagram socket standing in for systemd's notify socket."""
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.setblocking(False)
    yield path, sock
    sock.close()


def _heard(sock: socket.socket) -> list[tuple[float, str]]:
    out = []
    while True:
        try:
            out.append((time.monotonic(), sock.recv(4096).decode()))
        except BlockingIOError:
            return out


def test_the_environment_as_sd_notify_reads_it():
    pid = os.getpid()
    n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": "/run/x", "WATCHDOG_USEC": "2000000"}, pid)
    assert n.enabled and n.watchdog_interval_s == 1.0
    n = ServiceNotifier.from_environment(
        {"NOTIFY_SOCKET": "@abstract", "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(pid + 1)}, pid
    )
    assert n.enabled and n.watchdog_interval_s is None  # the watchdog is another process's
    assert not ServiceNotifier.from_environment({}, pid).enabled
    # Broken values: warned about and left off, never an exception.
    assert not ServiceNotifier.from_environment({"NOTIFY_SOCKET": "relative"}, pid).enabled
    n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": "/run/x", "WATCHDOG_USEC": "2s"}, pid)
    assert n.enabled and n.watchdog_interval_s is None
    n = ServiceNotifier.from_environment({"NOTIFY_SOCKET": "/run/x", "WATCHDOG_USEC": "0"}, pid)
    assert n.watchdog_interval_s is None


def test_states_reach_the_socket_and_kicks_are_paced(systemd):
    path, sock = systemd
    n = ServiceNotifier(path, watchdog_interval_s=1.0)
    n.ready()
    for t in (0.0, 0.4, 0.99, 1.0, 1.5, 2.1):
        n.kick(t)
    n.stopping()
    assert [s for _, s in _heard(sock)] == ["READY=1", "WATCHDOG=1", "WATCHDOG=1", "WATCHDOG=1", "STOPPING=1"]
    n.close()


def test_an_abstract_socket_name(tmp_path):
    name = f"ukwial-test-{os.getpid()}-{time.monotonic_ns()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    try:
        n = ServiceNotifier("@" + name, None)
        n.ready()
        assert sock.recv(100) == b"READY=1"
        n.close()
    finally:
        sock.close()


def test_systemd_gone_is_counted_not_raised(tmp_path):
    n = ServiceNotifier(str(tmp_path / "nobody"), watchdog_interval_s=0.5)
    n.ready()
    n.kick(0.0)
    assert n.failed == 2 and not n.sent
    n.close()
    inert = ServiceNotifier(None, None)
    inert.ready()
    inert.kick(0.0)
    assert not inert.sent and inert.failed == 0


def test_the_control_loop_kicks_the_watchdog_and_a_stall_stops_the_kicks(session, systemd):  # noqa: F811
    path, sock = systemd
    app = session.loop.app
    passes = []
    spin = app.spin_once

    def spin_once(timeout_s: float = 0.0) -> int:
        passes.append(time.monotonic())
        if len(passes) == 40:
            time.sleep(3.0)  # a loop locked up for longer than WatchdogSec (2 s in the unit)
        return spin(timeout_s)

    app.spin_once = spin_once
    heard: list[tuple[float, str]] = []
    sock.setblocking(True)
    sock.settimeout(0.05)

    def listen() -> None:  # as systemd, stamping each datagram as it comes
        while not heard or heard[-1][1] != "STOPPING=1":
            try:
                heard.append((time.monotonic(), sock.recv(4096).decode()))
            except TimeoutError:
                continue

    systemd_side = threading.Thread(target=listen, daemon=True)
    systemd_side.start()
    service = ServiceNotifier(path, watchdog_interval_s=0.2)
    app.run(should_stop=lambda: len(passes) >= 80, service=service)
    systemd_side.join(timeout=10)
    states = [s for _, s in heard]
    assert states[0] == "READY=1" and states[-1] == "STOPPING=1"
    kicks = [t for t, s in heard if s == "WATCHDOG=1"]
    assert len(kicks) >= 3
    gaps = [b - a for a, b in itertools.pairwise(kicks)]
    # systemd, at WatchdogSec=2, would have killed the process in the stall and nowhere else.
    assert max(gaps) >= 3.0 and sorted(gaps)[-2] < 2.0
    assert service.failed == 0


@pytest.mark.parametrize("unit", ["ukwial-autopilot.service", "ukwial-companion.service"])
def test_the_units_ask_for_the_watchdog(unit):
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.read(ROOT / "deploy" / "systemd" / unit)
    service = parser["Service"]
    assert service["Type"] == "notify" and service["NotifyAccess"] == "main"
    assert service["WatchdogSec"] == "2" and service["Restart"] in ("on-failure", "always")
