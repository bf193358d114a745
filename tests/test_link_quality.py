"""Packet loss from sequence gaps, per sender, per window: what SYS_STATUS drop_rate_comm reports."""

from __future__ import annotations

import random

from drivers.link_quality import LinkQuality


def test_loss_is_measured_from_each_senders_sequence_gaps_per_window():
    q, rng = LinkQuality(window_s=10.0), random.Random(2)
    gcs, companion = (255, 190), (1, 196)
    lost = sent = 0
    for k in range(1000):  # 10 s of two senders at 50 Hz each, 30 % of the GCS's packets lost
        t = k * 0.01
        if rng.random() > 0.3:
            q.heard(gcs, k % 256, t)
        else:
            lost += 1
        q.heard(companion, k % 256, t)
        sent += 2
    q.heard(gcs, 1000 % 256, 10.0)  # the window closes
    assert abs(q.drop_rate - lost / sent) < 0.01  # of all the packets sent
    assert q.drop_rate_comm() == round(10_000 * q.drop_rate)
    assert 1300 <= q.drop_rate_comm() <= 1700  # 15 % of both senders' packets


def test_reordering_and_repeats_are_not_loss():
    q = LinkQuality(window_s=1.0)
    for t, seq in enumerate((10, 11, 11, 10, 12, 14, 255, 1)):
        q.heard((255, 190), seq, t * 0.1)
    # 11 repeated and 10 late cost nothing; 13 is lost; 255 and 1 are more than half the sequence
    # space from 14, so taken for late packets, not 240 lost.
    assert q.lost_total == 1 and q.received_total == 8
    for t, seq in enumerate((16, 20)):
        q.heard((255, 190), seq, 1.0 + t * 0.1)
    assert q.lost_total == 1 + 1 + 3  # 15, then 17-19
    wrap = LinkQuality()
    for t, seq in enumerate((254, 255, 1)):
        wrap.heard((255, 190), seq, t)
    assert wrap.lost_total == 1  # 0, across the wrap


def test_the_table_of_senders_is_bounded():
    q = LinkQuality(max_sources=4)
    for s in range(100):
        q.heard((s, 1), 0, 0.0)
        q.heard((s, 1), 5, 0.1)
    assert len(q._last_seq) == 4 and q.lost_total == 4 * 4
