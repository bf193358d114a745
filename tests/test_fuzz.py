"""The fuzz campaign (``ukwial bench fuzz``) in short: structure-aware MAVLink and CAN frames through
the autopilot's decode and dispatch with the SITL flying, nothing raised and no state a validated
command could not have made; and the harness catching both kinds of failure when they are planted."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot import params
from autopilot.vehicle import VehicleCore
from drivers.mavlink_framing import make_codec
from ukwial.lab.fuzz import FuzzRun
from ukwial.lab.fuzz_frames import LAYOUTS, CanFrames, MavlinkFrames


def test_every_frame_generated_is_a_valid_frame_of_the_dialect():
    rng = np.random.default_rng(7)
    frames, codec = MavlinkFrames(rng, 1, 255), make_codec(0, 0)
    kinds = set()
    for _ in range(3000):
        frame = frames.frame()
        (msg,) = codec.parse_buffer(frame)
        # An incompatibility flag the parser does not know makes the frame one it must drop.
        assert (msg.get_type() == "BAD_DATA") == (frame[2] not in (0, 1)), frame.hex()
        if frame[2] in (0, 1):
            kinds.add(msg.get_msgId())
    assert len(kinds) > 0.9 * len(LAYOUTS)  # every message id of the dialect is drawn
    can_frames = CanFrames(rng, (10, 20, 30))
    assert all(f.arbitration_id < 1 << 29 for f in (can_frames.frame() for _ in range(3000)))


def test_a_short_campaign_raises_nothing_and_leaves_only_valid_state():
    result = FuzzRun(mavlink_frames=20_000, can_frames=20_000, seed=3).run()
    counts = result["counts"]
    assert result["uncaught"] == 0, result["failures"][:3]
    assert result["violations"] == 0, result["failures"][:3]
    # Every frame decoded, but those with an unknown incompatibility flag (2 or 0x80), dropped.
    assert (
        counts["mavlink_received"] + counts["mavlink_sent_unknown_flags"] == counts["mavlink_sent"] == 20_000
    )
    assert counts["mavlink_sent_unknown_flags"] < 0.35 * 20_000
    assert counts["can_sent"] == 20_000
    # The frames got past the screens to the handlers: parameters answered, commands judged.
    assert counts["answer_PARAM_VALUE"] > 100
    assert sum(v for k, v in counts.items() if k.startswith("answer_COMMAND_ACK")) > 20
    assert counts["control_cycles"] > 200


def test_the_harness_sees_a_parameter_that_skipped_validation(monkeypatch):
    def unchecked(config, spec, value):
        section = dataclasses.replace(getattr(config, spec.section), **{spec.key: value})
        return dataclasses.replace(config, **{spec.section: section})

    monkeypatch.setattr(params, "with_value", unchecked)
    result = FuzzRun(mavlink_frames=20_000, can_frames=0, seed=3).run()
    assert result["violations"] > 0
    assert "parameters:" in result["failures"][0]["what"]


def test_the_harness_sees_a_handler_that_raises(monkeypatch):
    handle = VehicleCore.handle

    def buggy(self, msg, now_s):
        if msg.get_type() == "COMMAND_LONG" and msg.get_srcSystem() == 255:  # the fuzz's, not the arming
            raise RuntimeError("planted")
        return handle(self, msg, now_s)

    monkeypatch.setattr(VehicleCore, "handle", buggy)
    result = FuzzRun(mavlink_frames=5_000, can_frames=0, seed=3).run()
    assert result["uncaught"] > 0
    assert any("failed_command_long" in f["what"] for f in result["failures"])


@pytest.mark.parametrize("seed", [21, 22])
def test_can_frames_alone_raise_nothing(seed):
    result = FuzzRun(mavlink_frames=0, can_frames=20_000, seed=seed).run()
    assert result["uncaught"] == 0 and result["violations"] == 0, result["failures"][:3]
