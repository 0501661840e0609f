"""``learn2drive sim``: simulate a drive and write it as MCAP (standard ROS 2 messages).

``--driver BUNDLE`` drives in closed loop with a learned bundle. That runs the perception, a layer
above the simulator, which the simulator does not import: the command is set into
:data:`BUNDLE_DRIVER` by :mod:`learn2drive.perception.cli` (``learn2drive.perception.loop``)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

# The faces of the simulator and the readers: the simulator (numba) and the MCAP writer are imported
# when run() calls them, not when every ``learn2drive`` call builds this parser.
from learn2drive import io, sim
from learn2drive.cli import checks
from learn2drive.cli.formatting import example
from learn2drive.errors import ParameterError
from learn2drive.progress import reporter

log = logging.getLogger(__name__)

#: The presets of :data:`learn2drive.sim.PRESETS`, named here so that building the parser stays
#: light.
ROUTE_CHOICES = ("easy", "mountain", "rough", "desert", "flat")
#: The human-driver models of :data:`learn2drive.sim.driver.HUMANS`, named here for the same reason.
HUMAN_CHOICES = ("near-limit", "calibrated")
#: The closed-loop systems of :data:`learn2drive.perception.loop.SYSTEMS`, and auto.
SYSTEM_CHOICES = ("auto", "proactive", "reactive", "limits")
#: Runs ``sim --driver BUNDLE`` (the parsed options in, the exit status out); set by
#: :mod:`learn2drive.perception.cli`, which every ``learn2drive`` parser imports.
BUNDLE_DRIVER: Callable | None = None


def register(sub) -> None:
    p = sub.add_parser(
        "sim",
        help="simulate a drive (IMU, pose, wheel speed, roof lasers) and write it as MCAP",
        description="Simulates a drive on a generated route (IMU, pose, wheel speed and roof "
        "lasers) and writes it as an MCAP file of standard ROS 2 messages, or a "
        "rosbag2 folder when -o names one (no .mcap suffix). A mile with one "
        "laser is about 70-90 MB, so start small.",
        epilog=example(
            "learn2drive sim --route mountain --miles 0.5 -o drive.mcap",
            "learn2drive info drive.mcap",
            "learn2drive sim --route rough --miles 0.5 --lasers 2 --laser-resolution 1 "
            "--driver bundle -o loop.mcap --annotated loop-annotated.mcap",
        ),
    )
    p.add_argument(
        "--route",
        choices=ROUTE_CHOICES,
        default="mountain",
        help="route preset: easy (plains), mountain, rough, desert (the terrain experiment's "
        "road), flat (level and smooth, for sensor tests)",
    )
    p.add_argument("--miles", type=float, default=10.0, help="route length in miles")
    p.add_argument(
        "--seed", type=int, default=1, help="random seed; the same seed gives the same bytes"
    )
    p.add_argument(
        "-o",
        "--output",
        "--out",
        dest="output",
        required=True,
        type=Path,
        metavar="PATH",
        help="output MCAP file (.mcap), or a rosbag2 folder for any other name (x.bag too: no ROS "
        "1 bag is written) (--out: the older spelling)",
    )
    p.add_argument(
        "--lasers",
        type=int,
        default=1,
        help="roof lasers at different tilts, 0 for none; one keeps the file small, `terrain "
        "label` and `terrain experiment` simulate 5 at 1 degree, the thesis setting",
    )
    p.add_argument(
        "--laser-resolution",
        type=float,
        default=0.5,
        help="degrees between a laser's beams over its 90-degree view (0.5: 181 beams)",
    )
    p.add_argument(
        "--driver",
        default="human",
        metavar="{human,limit,BUNDLE}",
        help="human (the human-driver model), limit (the speed limits alone), or a bundle folder "
        "from `learn2drive learn`: closed loop, the bundle's planner sets the car's speed every "
        "10 ms from the simulated IMU and lasers (see --system)",
    )
    p.add_argument(
        "--human",
        choices=HUMAN_CHOICES,
        default="near-limit",
        help="which human: near-limit (close under the limits, slows 5-12 %% on rough road), or "
        "calibrated (slows to a comfortable shock on rough road, as the thesis's driver; "
        "docs/human_driver.md)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing output: an MCAP file "
        "or a rosbag2 folder (nothing else is removed)",
    )
    p.add_argument("--compress", action="store_true", help="zstd-compress the MCAP chunks")
    loop = p.add_argument_group("closed loop (--driver BUNDLE)")
    loop.add_argument(
        "--system",
        choices=SYSTEM_CHOICES,
        default="auto",
        help="what drives: proactive (the planner slowing before ground predicted rugged; needs "
        "the bundle's terrain part), reactive (the planner on the felt shock alone), limits (the "
        "speed limits alone); auto: proactive when the bundle has a terrain part, else reactive",
    )
    loop.add_argument(
        "--result",
        type=Path,
        metavar="PATH",
        default=None,
        help="the closed loop's result JSON: completion time, L4 shock, the perception's "
        "latency (default: the output's name with .json)",
    )
    loop.add_argument(
        "--annotated",
        type=Path,
        metavar="PATH",
        default=None,
        help="also write the perception's outputs as `learn2drive run` does, into this .mcap "
        "(default: none)",
    )
    loop.add_argument(
        "--start-time",
        metavar="ISO8601",
        default=None,
        help="with --annotated: the wall-clock time of the drive's start, e.g. "
        "2026-06-01T12:00:00Z (default: the simulated clock, from 0)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    checks.options(
        args,
        miles=checks.positive,
        seed=checks.nonnegative,
        lasers=checks.nonnegative,
        laser_resolution=checks.positive,
        output=checks.out_path,
    )
    if args.driver not in ("human", "limit"):  # closed loop: the bundle's own options next
        if BUNDLE_DRIVER is None:  # the parser was built without learn2drive.perception.cli
            raise ParameterError("--driver BUNDLE needs learn2drive.perception")
        return BUNDLE_DRIVER(args)
    io.check_target(
        args.output, overwrite=args.overwrite
    )  # before minutes of simulation, not after
    start = time.perf_counter()
    lasers = sim.laser_set(args.lasers, args.laser_resolution)
    drive = sim.simulate(
        args.route,
        args.miles,
        args.seed,
        driver=args.driver,
        lasers=lasers,
        human=args.human,
        progress=reporter("simulate"),
    )
    took = time.perf_counter() - start
    t0, t1 = drive.span
    log.info(
        "simulated %g mi of %r in %.1f s (%.0fx real time, %.0f s of driving)",
        drive.meta["route"]["length_m"] / io.MILE,
        args.route,
        took,
        (t1 - t0) / took,
        t1 - t0,
    )
    path = io.write_mcap(
        drive,
        args.output,
        overwrite=args.overwrite,
        compress=args.compress,
        progress=reporter("write mcap"),
    )
    print(path)
    return 0
