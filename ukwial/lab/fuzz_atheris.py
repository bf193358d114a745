"""Coverage-guided fuzzing (atheris, libFuzzer) of the same decode and dispatch ``ukwial bench fuzz``
drives: each input is read by atheris's ``FuzzedDataProvider`` as up to 8 frames, each a MAVLink
frame of a chosen message of the dialect around fuzzer bytes (valid CRC) or a DroneCAN transfer of a
chosen type around fuzzer bytes (valid transfer CRC); one simulation tick of :class:`FuzzSession`
takes them, and any failure it reports is raised, which libFuzzer records as a crash.

    python -m ukwial.lab.fuzz_atheris [libFuzzer options] CORPUS_DIR [SEED_DIR ...]

The corpus kept in ``tests/fuzz_corpus/dispatch`` is what earlier runs found (``-merge=1``).
"""

from __future__ import annotations

import sys

import atheris

# Coverage of our own code and the two protocol libraries; numpy, scipy and the rest uninstrumented.
with atheris.instrument_imports(include=["autopilot", "drivers", "estimation", "pymavlink", "dronecan"]):
    import autopilot.app  # noqa: F401
    import drivers.canbus
    import drivers.mavlink_port  # noqa: F401

from ukwial.lab.fuzz import FuzzSession
from ukwial.lab.fuzz_frames import LAYOUTS, dronecan_types, mavlink_frame, transfer_frames

TYPES = tuple((t.default_dtid, t.base_crc, service) for t, service in dronecan_types())


class FuzzFailureError(AssertionError):
    """A failure the session reported: an exception, or state no validated command could make."""


def frames_of(data: bytes) -> tuple[list[bytes], list]:
    fdp = atheris.FuzzedDataProvider(data)
    mav: list[bytes] = []
    cans: list = []
    for seq in range(fdp.ConsumeIntInRange(1, 8)):
        if fdp.ConsumeBool():
            layout = LAYOUTS[fdp.ConsumeIntInRange(0, len(LAYOUTS) - 1)]
            payload = fdp.ConsumeBytes(fdp.ConsumeIntInRange(1, layout.unpacker.size)) or b"\0"
            source = 255 if fdp.ConsumeBool() else fdp.ConsumeIntInRange(0, 255)
            mav.append(mavlink_frame(layout, payload, seq, source, fdp.ConsumeIntInRange(0, 255)))
        else:
            dtid, base_crc, service = TYPES[fdp.ConsumeIntInRange(0, len(TYPES) - 1)]
            source, dest = fdp.ConsumeIntInRange(0, 127), fdp.ConsumeIntInRange(0, 127)
            priority = fdp.ConsumeIntInRange(0, 31)
            if service:
                can_id = (
                    priority << 24
                    | dtid << 16
                    | fdp.ConsumeIntInRange(0, 1) << 15
                    | dest << 8
                    | 0x80
                    | source
                )
            else:
                can_id = priority << 24 | dtid << 8 | source
            payload = fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 90))
            cans += transfer_frames(can_id, payload, base_crc, seq)
    return mav, cans


def main() -> None:
    session = FuzzSession(seed=1)

    def one_input(data: bytes) -> None:
        mav, cans = frames_of(data)
        failures = session.feed(mav, cans)
        if failures:
            raise FuzzFailureError("; ".join(f"{kind}: {what}" for kind, what in failures))

    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
