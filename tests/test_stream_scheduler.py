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
