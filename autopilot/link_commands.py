"""The link's own commands, answered without the vehicle: message intervals, requested messages and
the old REQUEST_DATA_STREAM, all on the app's :class:`StreamScheduler`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.link import DATA_STREAMS, DEFAULT_RATES_HZ, StreamScheduler, message_name

LINK_COMMANDS = (
    mavlink.MAV_CMD_GET_HOME_POSITION,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_MESSAGE,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
)


def link_command(msg: Any, streams: StreamScheduler, build: Callable[[str], Any]) -> list[Any]:
    """The replies to the sender, in order: the ACK, then any message it asked for."""
    cmd = int(msg.command)
    result = mavlink.MAV_RESULT_ACCEPTED
    extra = []
    if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
        name = message_name(int(msg.param1))
        interval_us = float(msg.param2)
        if name is None or name not in DEFAULT_RATES_HZ:
            result = mavlink.MAV_RESULT_DENIED
        elif interval_us == 0:
            streams.reset(name)
        elif interval_us < 0:
            streams.set_rate(name, 0.0)
        else:
            streams.set_rate(name, 1e6 / interval_us)
    elif cmd in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
        name = (
            "AUTOPILOT_VERSION" if cmd != mavlink.MAV_CMD_REQUEST_MESSAGE else message_name(int(msg.param1))
        )
        reply = build(name) if name is not None else None
        if reply is None:
            result = mavlink.MAV_RESULT_DENIED
        else:
            extra = [reply]
    ack = mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
    return [ack, *extra]


def data_stream(msg: Any, streams: StreamScheduler, system_id: int) -> None:
    """REQUEST_DATA_STREAM: each message of the stream at the asked rate, or off."""
    if msg.target_system != system_id:
        return
    for name in DATA_STREAMS.get(int(msg.req_stream_id), ()):
        streams.set_rate(name, float(msg.req_message_rate) if msg.start_stop else 0.0)
