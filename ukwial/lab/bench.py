"""``ukwial bench loop``: the closed loop's real-time factor and its control latency.

- real-time factor: simulated seconds per wall second, lockstep clock, AUTO along the box track;
- control latency: from the end of each AHRS transfer on the bus to the end of the RawCommand the
  autopilot sends in reply, read by a third listener on the same bus (kernel receive stamps on
  vcan0, send stamps on the virtual bus), p50 and p99.

In-process (python-can ``virtual``) by default; ``--can socketcan:vcan0`` runs `ukwial sitl` and
`ukwial autopilot` as two processes over vcan0 (use ``deploy/with-vcan`` where the kernel has no CAN).
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import can
import dronecan
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.commands import arm_then_auto
from autopilot.config import AutopilotConfig
from autopilot.modes import Mode
from drivers import strict_json
from drivers.canbus import data_type_id
from sitl.scenario import Scenario, packaged_scenario

AHRS_DTID = data_type_id(dronecan.uavcan.equipment.ahrs.Solution)
RAW_DTID = data_type_id(dronecan.uavcan.equipment.esc.RawCommand)


def transfer_ends(frames: list[can.Message]) -> tuple[list[float], list[float]]:
    """Stamps of the last frame of each AHRS and RawCommand transfer (no DSDL decoding needed)."""
    ahrs, raw = [], []
    for f in frames:
        if not f.is_extended_id or not f.data or not f.data[-1] & 0x40:
            continue
        dtid = (f.arbitration_id >> 8) & 0xFFFF
        if dtid == AHRS_DTID:
            ahrs.append(f.timestamp)
        elif dtid == RAW_DTID:
            raw.append(f.timestamp)
    return ahrs, raw


def latencies(ahrs: list[float], raw: list[float]) -> np.ndarray:
    """For each AHRS sample, the time to the first RawCommand after it (before the next sample)."""
    out = []
    raw_arr = np.asarray(raw)
    for i, t in enumerate(ahrs):
        j = int(np.searchsorted(raw_arr, t))
        nxt = ahrs[i + 1] if i + 1 < len(ahrs) else np.inf
        if j < len(raw_arr) and raw_arr[j] < nxt:
            out.append(raw_arr[j] - t)
    return np.asarray(out)


def _stats(lat: np.ndarray) -> dict[str, float]:
    if lat.size == 0:
        return {"samples": 0}
    return {
        "samples": int(lat.size),
        "p50_ms": round(float(np.percentile(lat, 50)) * 1e3, 3),
        "p99_ms": round(float(np.percentile(lat, 99)) * 1e3, 3),
        "max_ms": round(float(lat.max()) * 1e3, 3),
    }


def bench_in_process(duration_s: float) -> dict[str, Any]:
    from ukwial.demo import InProcessLoop

    loop = InProcessLoop(Scenario.load(packaged_scenario("box")), AutopilotConfig())
    listener = can.Bus(interface="virtual", channel=loop.channel)
    frames: list[can.Message] = []
    try:
        loop.start_auto()
        while listener.recv(timeout=0) is not None:
            pass
        t_sim0, t0 = loop.runner.sim.t_s, time.perf_counter()
        while loop.runner.sim.t_s < t_sim0 + duration_s:
            loop.tick()
            while (m := listener.recv(timeout=0)) is not None:
                frames.append(m)
        wall = time.perf_counter() - t0
        sim = loop.runner.sim.t_s - t_sim0
    finally:
        listener.shutdown()
        loop.close()
    ahrs, raw = transfer_ends(frames)
    return {
        "transport": "virtual (one process)",
        "sim_s": round(sim, 2),
        "wall_s": round(wall, 2),
        "realtime_factor": round(sim / wall, 2),
        "latency": _stats(latencies(ahrs, raw)),
    }


def bench_vcan(can_spec: str, duration_s: float, workdir: Path) -> dict[str, Any]:
    from ukwial.stack import ROOT, Stack

    interface, _, channel = can_spec.partition(":")
    stack = Stack(can_spec, workdir, lockstep=True, scenario=ROOT / "sitl" / "scenarios" / "box.toml")
    gcs = stack.start()
    listener = can.Bus(interface=interface, channel=channel)
    frames: list[can.Message] = []
    try:
        stack.wait_sim_time(3.0, 60)
        for cmd, params in (
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
            (mavlink.MAV_CMD_DO_SET_MODE, (1, Mode.AUTO)),
        ):
            ack = gcs.command(cmd, *params)
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"command {cmd} refused")
        while listener.recv(timeout=0) is not None:
            pass
        t_sim0, t0 = stack.sim_time(), time.perf_counter()
        while stack.sim_time() < t_sim0 + duration_s:
            until = time.monotonic() + 0.2
            while time.monotonic() < until and (m := listener.recv(timeout=0.05)) is not None:
                frames.append(m)
            gcs.drain()
        wall = time.perf_counter() - t0
        sim = stack.sim_time() - t_sim0
    finally:
        listener.shutdown()
        stack.stop()
    ahrs, raw = transfer_ends(frames)
    return {
        "transport": f"{can_spec} (two processes)",
        "sim_s": round(sim, 2),
        "wall_s": round(wall, 2),
        "realtime_factor": round(sim / wall, 2),
        "latency": _stats(latencies(ahrs, raw)),
    }


def run_loop_bench(out: Path, *, can: str | None, duration_s: float) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    if can:
        with tempfile.TemporaryDirectory() as tmp:
            result = bench_vcan(can, duration_s, Path(tmp))
    else:
        result = bench_in_process(duration_s)
    result["machine"] = {
        "python": platform.python_version(),
        "kernel": platform.release(),
        "cpus": os.cpu_count(),
    }
    (out / "loop.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    lat = result["latency"]
    print(
        f"{result['transport']}: real-time factor x{result['realtime_factor']} "
        f"({result['sim_s']} s simulated in {result['wall_s']} s); control latency "
        f"p50 {lat.get('p50_ms')} ms, p99 {lat.get('p99_ms')} ms over {lat['samples']} cycles"
    )
    return result


def run_float16_bench(out: Path, *, duration_s: float, reps: int = 3) -> dict[str, Any]:
    """The in-process lockstep loop with dronecan's float16 codec and with ours
    (``drivers.dronecan_float16``), alternated ``reps`` times: simulated seconds per CPU second, which
    another load on the machine moves less than the wall's."""
    from drivers.dronecan_float16 import install

    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list[float]] = {"dronecan": [], "struct": []}
    try:
        for _ in range(reps):
            for name in rows:
                install(fast=name == "struct")
                c0 = time.process_time()
                r = bench_in_process(duration_s)
                rows[name].append(round(r["sim_s"] / (time.process_time() - c0), 2))
    finally:
        install()
    med = {k: float(np.median(v)) for k, v in rows.items()}
    result = {"sim_s_per_cpu_s": rows, "median": med, "ratio": round(med["struct"] / med["dronecan"], 3)}
    (out / "float16.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    print(f"simulated s per CPU s: dronecan's float16 {rows['dronecan']}, ours {rows['struct']}")
    print(f"ratio of the medians: x{result['ratio']}")
    return result


def run_mavlink_bench_signing(out: Path, *, rates_hz: tuple[float, ...], seconds: float) -> dict[str, Any]:
    """The MAVLink bench with signing off, then on (the flood signs), side by side in one run."""
    off = run_mavlink_bench(out / "signing_off", rates_hz=rates_hz, seconds=seconds)
    on = run_mavlink_bench(out / "signing_on", rates_hz=rates_hz, seconds=seconds, signing_key=os.urandom(32))
    print(
        f"{'offered':>8} | {'answered off':>12} {'control off':>11} | {'answered on':>11} {'control on':>10}"
    )
    for a, b in zip(off["rows"], on["rows"], strict=True):
        print(
            f"{a['offered_hz']:>8.0f} | {a['answered_hz']:>12.1f} {a['control_hz']:>11.1f} | "
            f"{b['answered_hz']:>11.1f} {b['control_hz']:>10.1f}"
        )
    result = {"signing_off": off, "signing_on": on}
    (out / "mavlink_signing.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    return result


def run_mavlink_bench(
    out: Path, *, rates_hz: tuple[float, ...], seconds: float, signing_key: bytes | None = None
) -> dict[str, Any]:
    """MAVLink messages per second handled while the control loop keeps its rate.

    Real-time clock: the SITL steps on the wall clock in a thread (python-can ``virtual`` bus, DVL on
    loopback TCP) while the autopilot runs its loop; a separate process offers PARAM_REQUEST_READ at a
    fixed rate on ``udpin:127.0.0.1`` and counts the PARAM_VALUE answers. For each offered rate:
    requests answered per second, control cycles per second (the AHRS gives 50) and the p99 interval
    between cycles.
    """
    import subprocess
    import sys
    import threading

    from drivers.config import CanSpec
    from ukwial.runtime import build_autopilot, build_sitl, with_overrides
    from ukwial.stack import free_port

    out.mkdir(parents=True, exist_ok=True)
    scenario = Scenario.load(packaged_scenario("box"))
    can = CanSpec("virtual", f"ukwial-bench-{os.getpid()}")
    runner = build_sitl(scenario, can, dvl_port=0)
    port = free_port()
    rows = []
    stop = threading.Event()
    with tempfile.TemporaryDirectory() as tmp:
        key_path = ""
        if signing_key is not None:
            key_path = str(Path(tmp) / "key")
            Path(key_path).write_text(signing_key.hex())
        config = with_overrides(
            AutopilotConfig(),
            mavlink=[f"udpin:127.0.0.1:{port}"],
            signing_key=key_path or None,
            dvl=f"127.0.0.1:{runner.dvl.port}",
            track=list(scenario.track.points),
        )
        app = build_autopilot(config, can, state_dir=Path(tmp), track_forced=True)
        stamps: list[float] = []
        app.on_cycle = lambda _c: stamps.append(time.monotonic())
        sim = threading.Thread(target=runner.run, kwargs={"lockstep": False, "should_stop": stop.is_set})
        sim.start()
        try:
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:
                app.spin_once(0.02)
            for msg in arm_then_auto():
                app.core.handle(msg, 0.0)
            for rate in rates_hz:
                proc = subprocess.Popen(
                    [sys.executable, "-m", "ukwial.flood", str(port), str(rate), str(seconds)]
                    + ([signing_key.hex()] if signing_key is not None else []),
                    stdout=subprocess.PIPE,
                    text=True,
                )
                stamps.clear()
                t0 = time.monotonic()
                while proc.poll() is None:
                    app.spin_once(0.02)
                result = json.loads(proc.stdout.read() if proc.stdout else "{}")
                window = [t for t in stamps if t0 + 2.0 <= t]  # after the flood's own start-up
                gaps = np.diff(window) if len(window) > 2 else np.array([np.nan])
                span = window[-1] - window[0] if len(window) > 2 else np.nan
                row = {
                    **{k: round(v, 1) for k, v in result.items()},
                    "control_hz": round((len(window) - 1) / span, 2),
                    "cycle_interval_p99_ms": round(float(np.percentile(gaps, 99)) * 1e3, 2),
                }
                rows.append(row)
                print(
                    f"offered {row['offered_hz']:>7.0f} msg/s: answered {row['answered_hz']:>7.1f} msg/s, "
                    f"control {row['control_hz']:.1f} Hz, "
                    f"cycle interval p99 {row['cycle_interval_p99_ms']} ms"
                )
        finally:
            stop.set()
            sim.join()
            runner.close()
            app.close()
    keeps = [r for r in rows if r["control_hz"] >= 0.95 * scenario.sim.tick_hz]
    result = {
        "rows": rows,
        "max_answered_hz_with_control_at_rate": max((r["answered_hz"] for r in keeps), default=0.0),
        "control_rate_required_hz": 0.95 * scenario.sim.tick_hz,
    }
    (out / "mavlink.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    print(
        f"handled up to {result['max_answered_hz_with_control_at_rate']} msg/s with the control loop at rate"
    )
    return result
