"""systemd's service notifications (sd_notify(3)) on ``$NOTIFY_SOCKET``: READY=1 once the loop runs,
WATCHDOG=1 from the loop at half of ``WatchdogSec`` so that a loop locked up for longer is killed
and restarted by systemd, STOPPING=1 on the way out. Inert when not started by systemd.

The protocol is one datagram per state on a Unix socket; systemd's own libsystemd is a C library, so
this is written here rather than bound (``systemd-python`` needs libsystemd's headers to build)."""

from __future__ import annotations

import logging
import math
import socket
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field

log = logging.getLogger(__name__)


@dataclass
class ServiceNotifier:
    """Sends service states to ``address`` (None: not under systemd, every call a no-op)."""

    address: str | None
    watchdog_interval_s: float | None  # how often to send WATCHDOG=1; None: no watchdog asked
    sent: Counter[str] = field(default_factory=Counter)
    failed: int = 0
    _sock: socket.socket | None = field(init=False, default=None)
    _last_kick_s: float = field(init=False, default=-math.inf)

    @classmethod
    def from_environment(cls, env: Mapping[str, str], pid: int) -> ServiceNotifier:
        """As sd_notify(3) and sd_watchdog_enabled(3) read the environment systemd sets: the watchdog
        only when ``WATCHDOG_PID`` is unset or this process. Values that do not parse leave that part
        off, with a warning: a broken environment must not stop the autopilot."""
        address = env.get("NOTIFY_SOCKET") or None
        if address is not None and not (address.startswith("/") or address.startswith("@")):
            log.warning("NOTIFY_SOCKET %r is neither a path nor an abstract name: not notifying", address)
            address = None
        interval = None
        usec, owner = env.get("WATCHDOG_USEC"), env.get("WATCHDOG_PID")
        if usec is not None and address is not None:
            try:
                mine = owner is None or int(owner) == pid
                period_s = int(usec) / 1e6
            except ValueError:
                log.warning("WATCHDOG_USEC %r / WATCHDOG_PID %r do not parse: no watchdog", usec, owner)
            else:
                if mine and period_s > 0:
                    interval = period_s / 2  # sd_watchdog_enabled(3): notify at half the period
        return cls(address, interval)

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def notify(self, state: str) -> bool:
        """One datagram; a failure (systemd gone, socket full) is counted and logged once."""
        if self.address is None:
            return False
        target = "\0" + self.address[1:] if self.address.startswith("@") else self.address
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            self._sock.sendto(state.encode(), target)
        except OSError as err:
            self.failed += 1
            if self.failed == 1:
                log.warning("sd_notify %s failed: %s", state, err)
            return False
        self.sent[state] += 1
        return True

    def ready(self) -> None:
        self.notify("READY=1")

    def kick(self, now_s: float | None = None) -> None:
        """WATCHDOG=1 if half the watchdog period has passed since the last one (``now_s`` monotonic,
        read here when not given: only with a watchdog, since a clock read is a syscall per loop pass)."""
        if self.watchdog_interval_s is None:
            return
        now_s = time.monotonic() if now_s is None else now_s
        if now_s - self._last_kick_s >= self.watchdog_interval_s:
            self._last_kick_s = now_s
            self.notify("WATCHDOG=1")

    def stopping(self) -> None:
        self.notify("STOPPING=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
