"""``ukwial``: sitl, autopilot, demo and bench."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import signal
import sys
from pathlib import Path

from autopilot.sonar_schedule import SCHEDULES
from autopilot.sonar_steering import DEFAULT_STEERING, STEERING
from drivers.config import CanSpec, parse_host_port
from drivers.errors import UkwialError
from drivers.sd_notify import ServiceNotifier
from estimation.params import TrackerParams

log = logging.getLogger("ukwial")


class _StopFlag:
    def __init__(self) -> None:
        self.stop = False
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._set)

    def _set(self, *_: object) -> None:
        self.stop = True

    def __call__(self) -> bool:
        return self.stop


def _cmd_sitl(args: argparse.Namespace) -> int:
    from sitl.scenario import Scenario
    from ukwial.runtime import build_sitl

    scenario = Scenario.load(args.scenario)
    if args.duration is not None:
        scenario = dataclasses.replace(
            scenario, sim=dataclasses.replace(scenario.sim, duration_s=args.duration)
        )
    if args.dynamic_node_id:
        scenario = dataclasses.replace(
            scenario, escs=dataclasses.replace(scenario.escs, dynamic_node_id=True)
        )
    dvl_port = parse_host_port(args.dvl, "--dvl")[1] if args.dvl else None
    sonar_port = parse_host_port(args.sonar, "--sonar")[1] if args.sonar else None
    runner = build_sitl(
        scenario, CanSpec.parse(args.can), truth_log=args.truth_log, dvl_port=dvl_port, sonar_port=sonar_port
    )
    stop = _StopFlag()
    log.info(
        "SITL %s on %s, DVL on tcp %d, %s clock",
        scenario.name,
        args.can,
        runner.dvl.port if runner.dvl else 0,
        "lockstep" if args.lockstep else "realtime",
    )
    try:
        result = runner.run(lockstep=args.lockstep, should_stop=stop)
    finally:
        runner.close()
    log.info(
        "SITL done: %.1f s simulated in %.1f s (x%.1f)",
        result["sim_time_s"],
        result["wall_time_s"],
        result["realtime_factor"],
    )
    return 0


def _cmd_autopilot(args: argparse.Namespace) -> int:
    from autopilot.config import AutopilotConfig
    from sitl.scenario import Scenario
    from ukwial.runtime import build_autopilot, with_overrides

    config = AutopilotConfig.load(args.config) if args.config else AutopilotConfig()
    track = list(Scenario.load(args.track_from).track.points) if args.track_from else None
    config = with_overrides(
        config,
        mavlink=args.mavlink or None,
        forward=args.forward,
        signing_key=args.signing_key,
        dvl=args.dvl,
        track=track,
        sonar=args.sonar,
    )
    can = CanSpec.parse(args.can) if args.can else None
    state = Path(args.state_dir) if args.state_dir else None
    app = build_autopilot(config, can, state_dir=state, track_forced=track is not None)
    stop = _StopFlag()
    log.info("autopilot on %s, MAVLink %s", can or config.can.bus, ", ".join(config.mavlink.endpoints))
    try:
        app.run(should_stop=stop, service=ServiceNotifier.from_environment(os.environ, os.getpid()))
    finally:
        app.close()
    log.info(
        "autopilot stopped after %d cycles (longest %.1f ms, %d over %.0f ms); CAN dropped %s",
        app.cycles,
        app.budget.longest_s * 1e3,
        app.budget.overruns,
        app.budget.period_s * 1e3,
        dict(app.can_port.dropped),
    )
    return 0


def _cmd_companion(args: argparse.Namespace) -> int:
    from autopilot.config import AutopilotConfig, validated
    from ukwial.runtime import build_companion, with_overrides

    config = with_overrides(AutopilotConfig.load(args.config), sonar=args.sonar)
    companion = dataclasses.replace(
        config.companion, fc=args.fc or config.companion.fc, gcs=args.gcs or config.companion.gcs
    )
    config = validated(dataclasses.replace(config, companion=companion), "command line")
    state = Path(args.state_dir) if args.state_dir else None
    app = build_companion(config, state_dir=state)
    stop = _StopFlag()
    log.info("companion on %s as component %d", companion.fc, companion.component_id)
    try:
        app.run(should_stop=stop, service=ServiceNotifier.from_environment(os.environ, os.getpid()))
    finally:
        app.close()
    import numpy as np

    lat = app.sweep_to_setpoint_s
    p50, p99 = np.percentile(lat, [50, 99]) * 1e3 if lat else (float("nan"), float("nan"))
    log.info(
        "companion stopped: %d setpoints sent, stage %s; sweep end to setpoint: %d, p50 %.1f ms, p99 %.1f ms",
        app.takeover.setpoints_sent,
        app.takeover.stage,
        len(lat),
        p50,
        p99,
    )
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from ukwial.demo import run_demo

    summary = run_demo(args.scenario, Path(args.out), args.config)
    return 0 if summary.get("ok", True) else 1


def _tracker(config: str | None) -> TrackerParams | None:
    """The [tracker] of an autopilot TOML, or None for the defaults."""
    if not config:
        return None
    from autopilot.config import AutopilotConfig

    return AutopilotConfig.load(config).tracker


def _cmd_campaign(args: argparse.Namespace) -> int:
    from ukwial.lab.campaign import run_campaign
    from ukwial.lab.companion_feed import LinkModel

    tracker = _tracker(args.config)
    summary = run_campaign(
        Path(args.out),
        runs=args.runs,
        seed0=args.seed,
        workers=args.workers,
        steer=args.steer,
        tracker=tracker,
        space=args.space,
        schedule=args.schedule,
        feed=args.feed,
        link=LinkModel(args.setpoint_hz or LinkModel().setpoint_rate_hz, args.latency_ms / 1000.0, args.loss),
    )
    return 0 if summary["collisions"] == 0 and not summary["errors"] else 1


def _cmd_encounter(args: argparse.Namespace) -> int:
    from ukwial.lab.encounter import SyntheticSonar
    from ukwial.lab.encounter_cmd import run_scenario

    tracker = _tracker(args.config)
    summary = run_scenario(
        Path(args.scenario),
        Path(args.out),
        seeds=args.seeds,
        seed0=args.seed,
        feed=args.feed,
        d_b=args.db,
        sonar=SyntheticSonar(schedule=args.schedule, p_detect=args.p_detect, clutter_per_scan=args.clutter),
        tracker=tracker,
    )
    return 0 if summary["collisions"] == 0 and not summary["errors"] else 1


def _cmd_compare(args: argparse.Namespace) -> int:
    from ukwial.lab.campaign_compare import compare

    print(compare([Path(d) for d in args.dirs]), end="")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from ukwial.lab.bench import run_loop_bench

    if args.what == "loop":
        run_loop_bench(Path(args.out), can=args.can, duration_s=args.duration)
        return 0
    if args.what == "float16":
        from ukwial.lab.bench import run_float16_bench

        run_float16_bench(Path(args.out), duration_s=args.duration)
        return 0
    if args.what == "tracking":
        from ukwial.lab.bench_tracking import run_tracking_bench

        run_tracking_bench(Path(args.out), runs=args.runs, seed=args.seed)
        return 0
    if args.what == "covariance":
        from ukwial.lab.bench_covariance import run_covariance_bench

        run_covariance_bench(Path(args.out), updates=args.updates)
        return 0
    if args.what == "avoidance":
        from ukwial.lab.bench_avoidance import run_avoidance_bench

        run_avoidance_bench(Path(args.out), seeds=args.seeds, workers=args.workers)
        return 0
    if args.what == "schedule":
        from ukwial.lab.revisit import bench_schedule

        bench_schedule(Path(args.out))
        return 0
    if args.what == "reads":
        from ukwial.lab.bench_reads import run_reads_bench

        run_reads_bench(Path(args.out))
        return 0
    if args.what == "cycle":
        from ukwial.lab.bench_cycle import run_cycle_bench

        run_cycle_bench(Path(args.out))
        return 0
    if args.what == "soak":
        from ukwial.lab.soak import run_soak

        result = run_soak(Path(args.out), duration_s=args.duration, seed=args.seed)
        return 0 if result["failure_count"] == 0 else 1
    if args.what == "flood":
        from ukwial.lab.bench_flood import run_flood_bench

        run_flood_bench(Path(args.out), seconds=args.seconds)
        return 0
    if args.what == "lossylink":
        from ukwial.lab.bench_lossy_link import run_lossy_link

        run_lossy_link(Path(args.out), seconds=args.seconds)
        return 0
    if args.what == "linkflood":
        from ukwial.lab.bench_link_flood import run_link_flood_bench

        run_link_flood_bench(Path(args.out), seconds=args.seconds)
        return 0
    if args.what == "fuzz":
        from ukwial.lab.fuzz import run_fuzz

        result = run_fuzz(Path(args.out), frames=args.frames, seed=args.seed)
        print(f"fuzz: {result['uncaught']} uncaught, {result['violations']} violations, {result['wall_s']} s")
        return 0 if result["uncaught"] == 0 and result["violations"] == 0 else 1
    if args.what == "mavlink":
        from ukwial.lab.bench import run_mavlink_bench, run_mavlink_bench_signing

        rates = tuple(float(r) for r in args.rates.split(","))
        if args.signing:
            run_mavlink_bench_signing(Path(args.out), rates_hz=rates, seconds=args.seconds)
        else:
            run_mavlink_bench(Path(args.out), rates_hz=rates, seconds=args.seconds)
        return 0
    raise UkwialError(f"unknown benchmark {args.what}")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ukwial", description=__doc__)
    p.add_argument("-v", "--verbose", action="store_true")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sitl", help="run the UKWIAL simulator on a CAN bus")
    s.add_argument("--scenario", required=True)
    s.add_argument("--can", default="socketcan:vcan0", help="INTERFACE:CHANNEL in python-can's terms")
    clock = s.add_mutually_exclusive_group()
    clock.add_argument(
        "--lockstep", action="store_true", help="simulated time as fast as the autopilot allows"
    )
    clock.add_argument(
        "--realtime", action="store_true", help="simulated time follows the wall clock (default)"
    )
    s.add_argument("--truth-log", help="ground-truth JSON lines file (never read by the autopilot)")
    s.add_argument("--dvl", help="HOST:PORT for the DVL's TCP server (default from the scenario)")
    s.add_argument("--duration", type=float, help="override the scenario's duration, s")
    s.add_argument("--sonar", help="HOST:PORT for the sonar's UDP endpoint (default from the scenario)")
    s.add_argument(
        "--dynamic-node-id",
        action="store_true",
        help="the ESC nodes start without an id and ask the bus's allocator for one",
    )
    s.set_defaults(func=_cmd_sitl)

    a = sub.add_parser("autopilot", help="run the vehicle autopilot")
    a.add_argument("--config", help="autopilot TOML (default: built-in defaults)")
    a.add_argument("--can", help="INTERFACE:CHANNEL, overrides the config")
    a.add_argument("--mavlink", action="append", help="MAVLink endpoint (udpin:HOST:PORT, udpout:HOST:PORT)")
    a.add_argument(
        "--forward", action="append", help="a --mavlink endpoint that forwards messages for other systems"
    )
    a.add_argument("--signing-key", help="MAVLink 2 signing key file (32 raw bytes or 64 hex digits)")
    a.add_argument("--dvl", help="HOST:PORT of the DVL, overrides the config")
    a.add_argument("--sonar", help="HOST:PORT of the Ping360-protocol sonar, overrides the config")
    a.add_argument(
        "--track-from", help="take the preset track from this scenario file (replaces the stored mission)"
    )
    a.add_argument(
        "--state-dir", help="mission, parameters and .tlog directory (overrides storage.state_dir)"
    )
    a.set_defaults(func=_cmd_autopilot)

    m = sub.add_parser("companion", help="tracker and avoidance steering a flight controller over MAVLink")
    m.add_argument("--fc", help="MAVLink connection to the flight controller, overrides [companion] fc")
    m.add_argument("--config", required=True, help="TOML with [companion], [sonar], [tracker], [avoidance]")
    m.add_argument("--sonar", help="HOST:PORT of the Ping360-protocol sonar, overrides the config")
    m.add_argument("--gcs", action="append", help="a ground station's MAVLink endpoint, heard directly")
    m.add_argument("--state-dir", help="contact log directory (overrides storage.state_dir)")
    m.set_defaults(func=_cmd_companion)

    d = sub.add_parser("demo", help="SITL and autopilot in one process, lockstep, with summary and plots")
    d.add_argument("--scenario", help="scenario TOML (default: the packaged reference encounter P1)")
    d.add_argument("--config", help="autopilot TOML (default: built-in defaults, D_b 25 m)")
    d.add_argument("--out", required=True)
    d.set_defaults(func=_cmd_demo)

    c = sub.add_parser("campaign", help="Monte Carlo safety campaign of randomised encounters")
    c.add_argument("--runs", type=int, default=1000)
    c.add_argument("--seed", type=int, default=0, help="first seed")
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--steer", choices=STEERING, default=DEFAULT_STEERING, help="the sonar sector's steering")
    c.add_argument(
        "--config", help="autopilot TOML whose [tracker] the runs use (default: built-in defaults)"
    )
    c.add_argument(
        "--space",
        choices=("whole", "sector"),
        default="whole",
        help="the encounters drawn (sector: the earlier campaigns')",
    )
    c.add_argument("--schedule", choices=SCHEDULES, help="the sonar's schedule (default: the space's)")
    c.add_argument(
        "--feed",
        choices=("tracked", "companion"),
        default="tracked",
        help="tracked: the avoidance on board; companion: off board, steering the FC over a modelled link",
    )
    c.add_argument("--setpoint-hz", type=float, help="companion: its setpoint rate (default: [companion]'s)")
    c.add_argument("--latency-ms", type=float, default=100.0, help="companion: the link's latency, each way")
    c.add_argument("--loss", type=float, default=0.0, help="companion: the fraction of messages lost")
    c.add_argument("--out", required=True)
    c.set_defaults(func=_cmd_campaign)

    k = sub.add_parser("compare", help="campaigns side by side, by class, against the oracle")
    k.add_argument("dirs", nargs="+", help="campaign output directories")
    k.set_defaults(func=_cmd_compare)

    e = sub.add_parser("encounter", help="one scenario TOML through the fast runner, judged by the oracle")
    e.add_argument("--scenario", required=True, help="scenario TOML; [vehicle] speed_mps is the cruise")
    e.add_argument("--seeds", type=int, default=1, help="runs, one per seed of the sonar's noise")
    e.add_argument("--seed", type=int, default=0, help="first seed")
    e.add_argument("--feed", choices=("truth", "tracked"), default="tracked")
    e.add_argument("--db", type=float, help="the safe distance D_b (default: the scenario's safe_distance_m)")
    e.add_argument("--schedule", choices=SCHEDULES, default="survey", help="the sonar's schedule")
    e.add_argument("--p-detect", type=float, default=0.9, help="the sonar's detection probability")
    e.add_argument("--clutter", type=float, default=1.0, help="false echoes per sector sweep")
    e.add_argument("--config", help="autopilot TOML whose [tracker] the runs use")
    e.add_argument("--out", required=True)
    e.set_defaults(func=_cmd_encounter)

    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument(
        "what",
        choices=[
            "loop",
            "float16",
            "mavlink",
            "tracking",
            "covariance",
            "avoidance",
            "cycle",
            "schedule",
            "reads",
            "fuzz",
            "flood",
            "linkflood",
            "lossylink",
            "soak",
        ],
    )
    b.add_argument("--seeds", type=int, default=20, help="avoidance: tracker-in-the-loop runs per encounter")
    b.add_argument("--workers", type=int, default=2, help="avoidance: worker processes")
    b.add_argument("--updates", type=int, default=1_000_000, help="covariance: random filter updates")
    b.add_argument("--runs", type=int, default=100, help="tracking: Monte Carlo runs")
    b.add_argument("--seed", type=int, default=1, help="tracking: first seed; fuzz: the seed")
    b.add_argument("--frames", type=int, default=1_000_000, help="fuzz: MAVLink frames, and as many CAN")
    b.add_argument("--out", required=True)
    b.add_argument("--can", help="socketcan:vcan0 to measure over vcan0 (default: in-process virtual bus)")
    b.add_argument(
        "--duration", type=float, default=120.0, help="loop: simulated s per measurement; soak: simulated s"
    )
    b.add_argument(
        "--rates", default="0,1000,4000,8000,16000,32000", help="mavlink: offered msg/s, comma-separated"
    )
    b.add_argument(
        "--seconds",
        type=float,
        default=6.0,
        help="mavlink, flood, linkflood: wall seconds per row; lossylink: in all",
    )
    b.add_argument("--signing", action="store_true", help="mavlink: signing off and on, side by side")
    b.set_defaults(func=_cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    from drivers.dronecan_float16 import install

    install()  # dronecan's float16 in C, the same bits: every process of ours starts here
    try:
        return int(args.func(args))
    except UkwialError as err:
        print(f"ukwial: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
