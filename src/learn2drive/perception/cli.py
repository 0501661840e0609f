"""``learn2drive learn LOG [LOG ...] --out BUNDLE``: learn every part the logs' sensors support;
``learn2drive run BUNDLE LOG --output annotated.mcap``: run the learned parts on a log, causally."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from learn2drive.cli import checks
from learn2drive.cli.formatting import example
from learn2drive.cli.reader import add_reader_options, reader_options
from learn2drive.errors import ParameterError
from learn2drive.progress import reporter
from learn2drive.sim import cli as sim_cli
from learn2drive.terrain.settings import THESIS_EXPERIMENT

log = logging.getLogger(__name__)

# numpy, the parts and Dask are imported in run(): every ``learn2drive`` call builds this parser.

#: :data:`learn2drive.perception.registry.LEARNERS`' names, spelled out to keep the parser light.
PART_NAMES = ("speed", "terrain", "camera", "features")
SCHEDULER_ENV = "LEARN2DRIVE_SCHEDULER"  # learn2drive.parallel.cluster.SCHEDULER_ENV
LIVE_HOST, LIVE_PORT = "127.0.0.1", 8765  # learn2drive.perception.live.DEFAULT_HOST / _PORT


def register(sub) -> None:
    p = sub.add_parser(
        "learn",
        help="learn every part the logs' sensors support into one perception bundle",
        description="Reads each log, learns every part its streams support (speed: IMU and "
        "the human's speed; terrain: laser, IMU and pose; camera, features) and writes one "
        "bundle folder: manifest.json and each part's files. A part a log cannot teach is "
        "skipped with the reason; a log that cannot be read is reported and the others still "
        "learn (exit status 1). The summary prints as a table and goes to BUNDLE.summary.json.",
        epilog=example(
            "learn2drive sim --route desert --miles 1 --lasers 2 --human calibrated -o drive.mcap",
            "learn2drive learn drive.mcap --out bundle",
            "learn2drive learn trip1_sensors.csv --time-policy spread --out phone-bundle",
            "learn2drive learn next.mcap --update bundle --out bundle",
        ),
    )
    p.add_argument(
        "logs", nargs="+", metavar="LOG", help="logs to learn from (any format `info` reads)"
    )
    p.add_argument(
        "--out", required=True, type=Path, metavar="BUNDLE", help="the bundle folder to write"
    )
    p.add_argument(
        "--update",
        type=Path,
        metavar="BUNDLE",
        help="an earlier bundle to refine with the new logs instead of learning from scratch "
        "(default: learn from scratch); --out may name the same folder",
    )
    p.add_argument(
        "--parts",
        nargs="+",
        choices=PART_NAMES,
        default=list(PART_NAMES),
        help="the parts to try",
    )
    p.add_argument("--seed", type=int, default=0, help="random state of every part's learning")
    p.add_argument(
        "--restarts",
        type=int,
        default=None,
        help="terrain: visiting orders the coordinate descent tries per model (default: the "
        f"thesis experiment's {THESIS_EXPERIMENT['restarts']})",
    )
    p.add_argument(
        "--sweeps",
        type=int,
        default=None,
        help="terrain: sweeps of each coordinate descent (default: the thesis experiment's "
        f"{THESIS_EXPERIMENT['sweeps']})",
    )
    add_reader_options(p)
    group = p.add_argument_group("where work runs")
    group.add_argument(
        "--scheduler",
        metavar="ADDR",
        default=None,
        help="read and label the logs on Dask: a running scheduler (tcp://host:8786), or local / "
        f"threads (default: ${SCHEDULER_ENV} if set, else here, one log after another)",
    )
    group.add_argument(
        "--workers",
        type=int,
        default=None,
        help="workers of the local cluster, with --scheduler local (default: one per core)",
    )
    p.set_defaults(func=run)
    register_run(sub)
    sim_cli.BUNDLE_DRIVER = run_sim_driver


def register_run(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run a bundle's parts on a log, causally, into an annotated MCAP",
        description="Streams the log in time order through every part the bundle holds and the "
        "log's sensors feed (an output at time t uses only messages at or before t) and writes "
        "standard ROS 2 messages: shock and the reactive speed command, each laser scan's points "
        "ahead with their roughness, a roughness grid in the odometry frame, the proactive speed "
        "command, car detections on each camera image (vision_msgs/Detection2DArray; windows from "
        "the laser's segments, or sliding windows without a calibrated laser) and per-message "
        "diagnostics. A part the log cannot feed is skipped and named; a "
        "message with NaN values is skipped and counted.",
        epilog=example(
            "learn2drive sim --route desert --miles 1 --lasers 2 -o drive.mcap",
            "learn2drive learn drive.mcap --out bundle",
            "learn2drive sim --route desert --miles 1 --lasers 2 --seed 2 -o other.mcap",
            "learn2drive run bundle other.mcap --output annotated.mcap "
            "--start-time 2026-06-01T12:00:00Z",
        ),
    )
    p.add_argument("bundle", type=Path, metavar="BUNDLE", help="a bundle from `learn2drive learn`")
    p.add_argument(
        "log", type=Path, metavar="LOG", help="the log to run on (any format `info` reads)"
    )
    p.add_argument(
        "-o",
        "--output",
        "--out",
        dest="output",
        type=Path,
        metavar="PATH",
        help="the annotated MCAP file to write (.mcap) (default: none; needs --foxglove then)",
    )
    p.add_argument(
        "--start-time",
        metavar="ISO8601",
        default=None,
        help="the wall-clock time (UTC unless it says) at which the log's first message is "
        "stamped, e.g. 2026-06-01T12:00:00Z, so that a simulated clock does not begin in 1970 "
        "(default: the log's own clock)",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace an existing MCAP file at --output"
    )
    p.add_argument("--compress", action="store_true", help="zstd-compress the MCAP chunks")
    live = p.add_argument_group("live view (needs the foxglove-sdk package: the 'live' extra)")
    live.add_argument(
        "--foxglove",
        action="store_true",
        help="also serve the outputs live over the Foxglove WebSocket protocol (open "
        "ws://HOST:PORT in Foxglove), the same topics and messages as the MCAP",
    )
    live.add_argument(
        "--host",
        default=LIVE_HOST,
        help="the address the live server binds to (another than 127.0.0.1 lets other "
        "machines watch)",
    )
    live.add_argument(
        "--port", type=int, default=LIVE_PORT, help="the live server's port (0: any free port)"
    )
    live.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="replay speed with --foxglove: 1 real time, 2 twice as fast, 0 as fast as possible",
    )
    live.add_argument(
        "--wait-client",
        action="store_true",
        help="with --foxglove, start the replay only when a client has subscribed to a topic",
    )
    add_reader_options(p)
    p.set_defaults(func=run_log)


def _start_ns(text: str | None, t0: float) -> int:
    """Nanoseconds to add to log times so that ``t0`` is stamped ``text``."""
    import datetime

    if text is None:
        return 0
    try:
        when = datetime.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise ParameterError(
            f"--start-time: {text!r} is not an ISO 8601 time such as 2026-06-01T12:00:00Z"
        ) from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=datetime.timezone.utc)
    epoch = datetime.datetime(1970, 1, 1, tzinfo=datetime.timezone.utc)
    delta = when - epoch
    ns = (delta.days * 86400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000
    return ns - int(round(t0 * 1e9))


def run_log(args) -> int:
    import contextlib
    import time

    from learn2drive.io import open_drive
    from learn2drive.io.mcap_writer import check_target
    from learn2drive.perception.annotate import write_annotated
    from learn2drive.perception.run import Perception
    from learn2drive.tables import format_table

    checks.options(
        args,
        positional=("bundle", "log"),
        port=checks.number(0, 65535),
        rate=checks.nonnegative,
        output=checks.out_file,
        bundle=checks.input_dir,
        log=checks.input_path,
    )
    if args.output is None and not args.foxglove:
        raise ParameterError("give --output FILE.mcap, --foxglove, or both")
    if args.output is not None:
        if args.output.suffix != ".mcap":
            raise ParameterError(f"{args.output}: --output must name a .mcap file")
        check_target(args.output, overwrite=args.overwrite)
    if args.foxglove:
        from learn2drive.perception import live

        live.require_sdk()  # before any work
    reader = reader_options(args)
    perception = Perception.load(args.bundle)
    drive = open_drive(args.log, **reader)
    offset = _start_ns(args.start_time, drive.span[0] if drive.streams else 0.0)
    for part, why in perception.bind(drive).items():
        log.info("skipped %s: %s", part, why)
    counts: dict[str, int] = {}

    def count(out) -> None:
        counts[out.topic] = counts.get(out.topic, 0) + 1

    with contextlib.ExitStack() as stack:
        results = perception.run(drive)
        if args.foxglove:
            server = stack.enter_context(live.LiveServer(args.host, args.port))
            print(f"serving on {server.url} (open it in Foxglove)", flush=True)
            if args.wait_client:
                log.info("waiting for a client to subscribe on %s", server.url)
                server.wait_for_client()
            results = live.served(results, server, rate=args.rate, offset_ns=offset)
        start = time.perf_counter()
        if args.output is not None:
            write_annotated(
                results, args.output, offset_ns=offset, compress=args.compress, on_output=count
            )
        else:
            for out in results:
                count(out)
        wall = time.perf_counter() - start
    info = perception.summary()
    print(format_table([{"topic": k, "messages": v} for k, v in sorted(counts.items())]))
    print()
    rows = [
        {
            "stream": s,
            "messages": info["messages"].get(s, 0),
            "skipped (NaN)": info["skipped_nan"].get(s, 0),
            "latency p50 ms": f"{lat['p50_ms']:.3f}",
            "latency p99 ms": f"{lat['p99_ms']:.3f}",
        }
        for s, lat in sorted(info["latency"].items())
    ]
    print(format_table(rows))
    for part, why in info["skipped"].items():
        print(f"skipped {part}: {why}")
    if info["nan_points_dropped"]:
        print(f"non-finite laser points dropped: {info['nan_points_dropped']}")
    t0, t1 = drive.span
    log.info(
        "%.1f s of log in %.1f s (%.1fx real time)", t1 - t0, wall, (t1 - t0) / max(wall, 1e-9)
    )
    if args.output is not None:
        log.info("wrote %s", args.output)
    return 0


def run(args) -> int:
    from learn2drive.perception.learn import learn, summary_path
    from learn2drive.tables import format_table

    checks.options(
        args,
        out=checks.out_dir,
        update=checks.input_dir,
        seed=checks.nonnegative,
        restarts=checks.at_least(1),
        sweeps=checks.at_least(1),
        workers=checks.at_least(1),
    )
    reader = reader_options(args)
    terrain = {k: getattr(args, k) for k in ("restarts", "sweeps") if getattr(args, k) is not None}
    scheduler = args.scheduler or os.environ.get(SCHEDULER_ENV) or None

    progress = reporter("logs read")

    def go(client):
        return learn(
            args.logs,
            out=args.out,
            update=args.update,
            parts=args.parts,
            settings={"terrain": terrain} if terrain else None,
            random_state=args.seed,
            client=client,
            progress=progress,
            args=args,
            **reader,
        )

    if scheduler:
        from learn2drive.parallel.cluster import client_for

        with client_for(scheduler, n_workers=args.workers) as client:
            log.info(
                "reading and labelling %d log(s) on %s", len(args.logs), client.scheduler.address
            )
            bundle = go(client)
    else:
        bundle = go(None)
    print(format_table(bundle.rows()))
    print()
    rows = [
        {
            "log": e["log"],
            "format": e["format"],
            "read for": ", ".join(e["parts"]) or "-",
            "skipped": "; ".join(f"{n}: {why}" for n, why in e["skipped"].items()) or "-",
        }
        for e in bundle.logs
    ]
    if rows:
        print(format_table(rows))
    for name, why in bundle.failed.items():
        print(f"failed: {why}" if why.startswith(name) else f"failed: {name}: {why}")
    log.info("wrote %s and %s", args.out, summary_path(args.out))
    return 1 if bundle.failed else 0


def run_sim_driver(args) -> int:
    """``learn2drive sim --driver BUNDLE``: the bundle drives the simulated car in closed loop
    (:class:`learn2drive.perception.loop.ClosedLoop`); writes the recorded drive (``-o``), the
    result JSON and, with ``--annotated``, the perception's outputs."""
    import dataclasses

    from learn2drive import io, outputs, sim
    from learn2drive.io.mcap_writer import check_target
    from learn2drive.perception.annotate import write_annotated
    from learn2drive.perception.loop import ClosedLoop, LoopScore
    from learn2drive.perception.run import Perception
    from learn2drive.tables import format_table

    args.driver = Path(args.driver)
    result = args.result or args.output.with_suffix(".json")
    # `sim` checked the drive's options (miles, seed, lasers, output) before handing over
    checks.options(args, driver=checks.input_dir, result=checks.out_file, annotated=checks.out_file)
    if args.annotated is not None:
        if args.annotated.suffix != ".mcap":
            raise ParameterError(f"{args.annotated}: --annotated must name a .mcap file")
        check_target(args.annotated, overwrite=args.overwrite)
    io.check_target(args.output, overwrite=args.overwrite)
    perception = Perception.load(args.driver)
    system = args.system
    if system == "auto":
        system = "proactive" if "terrain" in perception.bundle.parts else "reactive"
    lasers = sim.laser_set(args.lasers, args.laser_resolution)
    loop = ClosedLoop(perception, args.route, args.miles, args.seed, system=system, lasers=lasers)
    progress = reporter("closed loop (m)")
    if args.annotated is not None:
        write_annotated(
            loop.outputs(progress),
            args.annotated,
            offset_ns=_start_ns(args.start_time, 0.0),
            compress=args.compress,
        )
    else:
        loop.run(progress)
    drive = loop.drive()
    score = LoopScore.of(loop, drive, args.route, args.seed)
    path = io.write_mcap(
        drive,
        args.output,
        overwrite=args.overwrite,
        compress=args.compress,
        progress=reporter("write mcap"),
    )
    info = perception.summary()
    outputs.write_result(
        result,
        {
            "bundle": str(args.driver),
            "system": system,
            "drive": str(path),
            "annotated": None if args.annotated is None else str(args.annotated),
            "score": dataclasses.asdict(score),
            "skipped": dict(loop.skipped),
            "latency": info["latency"],
            # where the proactive command slows, chosen on the bundle's training drive
            "proactive": None if perception.operating is None else perception.operating.summary(),
        },
        args,
    )
    print(format_table([{k: v for k, v in dataclasses.asdict(score).items()}]))
    for part, why in loop.skipped.items():
        print(f"skipped {part}: {why}")
    log.info(
        "%.1f s of driving in %.1f s; wrote %s and %s", score.time_s, loop.wall_s, path, result
    )
    return 0


__all__ = ["register", "run_sim_driver"]
