"""The telemetry streams' schedule: each at its rate, never a burst after a stall, and a clock that steps
back (the wall's swapped for a lockstep simulation's) does not silence them."""

from autopilot.link import StreamScheduler


def sent(s: StreamScheduler, times):
    return [(t, name) for t in times for name in s.due(t)]


def test_each_stream_at_its_rate_and_no_burst_after_a_stall():
    s = StreamScheduler({"HEARTBEAT": 1.0, "ATTITUDE": 10.0})
    out = sent(s, [k * 0.05 for k in range(41)])  # 2 s
    # 0.05 s steps do not add up exactly in binary: the 21st ATTITUDE may fall a step late.
    assert sum(n == "HEARTBEAT" for _, n in out) == 3 and 20 <= sum(n == "ATTITUDE" for _, n in out) <= 21
    assert sent(s, [12.0, 12.01]) == [(12.0, "HEARTBEAT"), (12.0, "ATTITUDE")]  # 10 s late: once each


def test_a_clock_stepping_back_restarts_the_schedule():
    s = StreamScheduler({"HEARTBEAT": 1.0})
    assert sent(s, [5000.0]) == [(5000.0, "HEARTBEAT")]
    # The wall's clock gave way to a simulation's starting at 0: the stream goes on at once.
    assert sent(s, [0.0, 0.5, 1.0]) == [(0.0, "HEARTBEAT"), (1.0, "HEARTBEAT")]


def test_every_path_is_capped_at_50_hz_and_a_nan_changes_nothing():
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from autopilot.link_commands import data_stream, link_command

    s = StreamScheduler({"ATTITUDE": 10.0, "VFR_HUD": 4.0})
    flood = mavlink.MAVLink_request_data_stream_message(1, 1, mavlink.MAV_DATA_STREAM_ALL, 65535, 1)
    data_stream(flood, s, system_id=1)
    assert s.rates_hz["ATTITUDE"] == 50.0 and s.rates_hz["VFR_HUD"] == 50.0
    interval = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_ATTITUDE, 1.0, 0, 0, 0, 0, 0
    )
    link_command(interval, s, build=lambda _: None)
    assert s.rates_hz["ATTITUDE"] == 50.0
    s.set_rate("VFR_HUD", 4.0)
    s.set_rate("VFR_HUD", float("nan"))
    assert s.rates_hz["VFR_HUD"] == 4.0
    # 50 Hz is at most 50 a second, from a flood's request as from any.
    assert sum(n == "ATTITUDE" for t in range(1000) for n in s.due(t / 1000)) <= 51
