"""The autopilot's MAVLink input, a part of :class:`autopilot.app.AutopilotApp` (a mixin with no state
of its own): each message screened (other components, who may command), then handed to the mission,
parameter, link or vehicle handlers. A handler that raises costs the message, never the process: a
command is still answered (COMMAND_ACK, MAV_RESULT_FAILED), so its sender is not left retrying.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import params as parameters
from autopilot.link_commands import LINK_COMMANDS, data_stream, link_command
from autopilot.param_protocol import handle_param

if TYPE_CHECKING:
    from autopilot.app import AutopilotApp

log = logging.getLogger(__name__)
COMMANDS = ("COMMAND_LONG", "COMMAND_INT")


class MavlinkIn:
    def _handle_mavlink(self: AutopilotApp) -> None:
        now_vehicle = self.navigator.stamp_s or 0.0
        now = time.monotonic()
        commanders = self.config.mavlink.commanders()
        for msg, channel in self.router.poll():
            kind = msg.get_type()
            self.gcs.heard(msg, now, commanders, self.core)
            if getattr(msg, "target_component", 0) not in (0, self.config.vehicle.component_id):
                self._reject("other_component")  # a companion's (the router forwarded it)
                continue
            if (refused := commanders.refuse(msg)) is not None:
                self._reject("not_a_commander")
                for ack in refused:
                    self.router.send(ack, to=channel)
                continue
            try:
                if kind.startswith("MISSION_"):
                    for reply, peer in self.missions.handle(msg, channel, now):
                        self.router.send(reply, to=peer)
                        if kind == "MISSION_SET_CURRENT" and reply.get_type() == "MISSION_CURRENT":
                            # Every stored item past home is a NAV_WAYPOINT: item k is turn point k - 1.
                            self.core.set_current(int(reply.seq) - 1)
                    self._mission_changed()
                elif kind.startswith("PARAM_"):
                    self._param(msg, channel)
                elif kind in COMMANDS and int(msg.command) in LINK_COMMANDS:
                    for reply in link_command(msg, self.streams, self._build):
                        self.router.send(reply, to=channel)
                elif kind == "SETUP_SIGNING":
                    # The key comes from a file on the vehicle only: never from the link it protects.
                    self._reject("setup_signing")
                    self.core.announce("SETUP_SIGNING refused", mavlink.MAV_SEVERITY_WARNING)
                elif kind == "REQUEST_DATA_STREAM":
                    data_stream(msg, self.streams, self.config.vehicle.system_id)
                else:
                    for reply in self.core.handle(msg, now_vehicle):
                        self.router.send(reply, to=channel)
            except (ValueError, TypeError, OverflowError) as err:
                # A field that decodes but cannot be used (e.g. a NaN where an index belongs).
                self._reject(f"bad_{kind.lower()}")
                log.debug("dropped %s: %s", kind, err)
                self._answer_failed(msg, channel)
            except Exception:  # a bug in a handler: the sender gets its ACK, the link lives on
                self._reject(f"failed_{kind.lower()}")
                log.exception("handling %s failed", kind)
                self._answer_failed(msg, channel)
        for reply, peer in self.missions.tick(now):
            self.router.send(reply, to=peer)

    def _mission_changed(self: AutopilotApp) -> None:
        if not self.missions.changed:
            return
        self.missions.changed = False
        self._persist_mission()
        self.core.set_track(self.missions.track())
        self.core.announce(f"Mission: {max(0, len(self.missions.items) - 1)} items")

    def _param(self: AutopilotApp, msg: Any, channel: Any) -> None:
        out = handle_param(msg, self.config)
        if out.rejected is not None:
            self._reject(out.rejected)
        if out.warning is not None:
            self.core.announce(out.warning, mavlink.MAV_SEVERITY_WARNING)
        if out.config is not self.config:
            self.config = out.config
            self.core.apply_params(out.config.core_params())
            self.navigator.params = out.config.navigation
            if self.state_dir is not None:
                parameters.save_overrides(self.state_dir / "params.toml", out.config, self._defaults)
        for reply in out.to_sender:
            self.router.send(reply, to=channel)
        for reply in out.to_all:
            self.router.send(reply)

    def _answer_failed(self: AutopilotApp, msg: Any, channel: Any) -> None:
        if msg.get_type() in COMMANDS:
            ack = mavlink.MAVLink_command_ack_message(
                int(msg.command), mavlink.MAV_RESULT_FAILED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
            self.router.send(ack, to=channel)
