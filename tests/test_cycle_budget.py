"""The control cycle's budget: overruns counted, sustained overrun said once, recovery said once."""

from autopilot.cycle_budget import CycleBudget


def test_an_occasional_long_cycle_is_counted_but_not_announced():
    b = CycleBudget(window=100)
    texts = [b.record(0.05 if k % 20 == 0 else 0.005) for k in range(500)]  # 5 % over
    assert b.overruns == 25 and b.cycles == 500 and b.longest_s == 0.05
    assert not any(texts) and not b.late


def test_sustained_overrun_is_said_once_and_the_recovery_once():
    b = CycleBudget(window=100)
    late = [b.record(0.03 if k % 4 == 0 else 0.01) for k in range(400)]  # 25 % over 20 ms
    said = [t for t in late if t]
    assert said == ["Control loop late: 25% of cycles over 20 ms"] and b.late
    back = [t for t in (b.record(0.01) for _ in range(200)) if t]
    assert back == ["Control loop on time: 4% over 20 ms"] and not b.late


def test_nothing_is_judged_before_a_whole_window():
    b = CycleBudget(window=50)
    assert all(b.record(1.0) is None for _ in range(49))
    assert b.record(1.0) == "Control loop late: 100% of cycles over 20 ms"
