"""``learn2drive reproduce`` (every experiment the data supports, resumable, one HTML report) and
``learn2drive demo`` (the quick tour on the simulator)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from learn2drive import report as report_face
from learn2drive.cli.formatting import example

log = logging.getLogger(__name__)

DEMO_MILES, DEMO_RUN_MILES = 1.2, 0.1  # learn2drive.report.demo.MILES / RUN_MILES, spelled out
# here to keep the parser light

# The report's face imports the runner and its HTML (Pillow, and every part when an experiment runs)
# when a command uses them: every ``learn2drive`` call builds this parser, and must not pay for
# them.

EXIT_STATUS = (
    "Exit status: 0 when no experiment failed (those the data does not support are listed in the "
    "report, not failures); 1 when one failed: the last line names them, their errors are in the "
    "report; 2 on a bad argument, unreadable input or unwritable output (one line says which)."
)


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run every thesis experiment the data supports and write one HTML report",
        description="Runs every registered experiment that the data supports, skipping those "
        "already finished in --out with the same parameters, and writes "
        "report.html (self-contained) and report.json in --out. A run with "
        "--only merges into the report in --out: the other experiments keep "
        "their earlier results. " + EXIT_STATUS,
        epilog=example(
            "learn2drive reproduce --quick --out out/reproduce",
            "learn2drive reproduce --data ../shared/data --out out/reproduce",
            "learn2drive reproduce --list --data ../shared/data",
        ),
    )
    p.add_argument(
        "--data",
        type=Path,
        help="data root: the layout of ../shared/data, or one log (KITTI raw "
        "drive, ROS 1/2 bag, MCAP) (default: the simulator alone; "
        "unlike the other commands it does not read $LEARN2DRIVE_DATA)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("out/reproduce"),
        help="output folder: report.html, report.json and one folder per experiment",
    )
    p.add_argument("--seed", type=int, default=1, help="seed of every stochastic step")
    p.add_argument(
        "--quick", action="store_true", help="small settings: minutes instead of the full run"
    )
    p.add_argument(
        "--only",
        nargs="+",
        metavar="PATTERN",
        help="run only experiments matching these globs; the report in --out still covers every "
        "experiment, the others with the results --out holds from earlier runs (default: "
        "every experiment)",
    )
    p.add_argument(
        "--list", action="store_true", help="list the experiments and what each needs, then stop"
    )
    p.add_argument(
        "--update-readme",
        type=Path,
        metavar="README",
        help="after the run, regenerate the results table in this README from the report; "
        "refused (README unchanged, exit 2) when the table has rows for experiments the report "
        "has no result for, instead of dropping them (default: no README is touched)",
    )
    p.add_argument(
        "--readme-only",
        action="store_true",
        help="with --update-readme: do not run, take the table from an existing --out/report.json",
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="run nothing: assemble the report from the results already in --out (those made with "
        "other parameters or code are kept and marked)",
    )
    p.set_defaults(func=run_reproduce)

    d = sub.add_parser(
        "demo",
        help="the whole loop on the simulator: drive, learn, run, report (a few minutes)",
        description="Runs the whole loop on the simulator, one step after another, printing "
        "each step's command and wall time: simulates a training drive (train.mcap), learns "
        "the speed and terrain parts from it (bundle/), simulates a different drive "
        "(test.mcap), runs the bundle on it causally into annotated.mcap (open it in "
        "Foxglove), then runs the thesis's experiments that need no outside data with quick "
        "settings and writes report.html; the step times go to demo.json. " + EXIT_STATUS,
        epilog=example(
            "learn2drive demo --out out/demo",
            "learn2drive demo --miles 3 --run-miles 1 --out out/demo-long",
        ),
    )
    d.add_argument(
        "--out",
        type=Path,
        default=Path("out/demo"),
        help="output folder: the drives, the bundle, annotated.mcap, report.html, report.json, "
        "demo.json and one folder per experiment",
    )
    d.add_argument("--seed", type=int, default=1, help="seed of every stochastic step")
    d.add_argument(
        "--miles", type=float, default=DEMO_MILES, help="length of the simulated training drive"
    )
    d.add_argument(
        "--run-miles",
        type=float,
        default=DEMO_RUN_MILES,
        help="length of the simulated drive the learned bundle runs on",
    )
    d.add_argument(
        "--report-only",
        action="store_true",
        help="skip the loop (drive, learn, run): only the quick report",
    )
    d.set_defaults(func=run_demo)


def run_reproduce(args) -> int:
    if args.list:
        for exp in report_face.experiments.select(args.only):
            why = exp.unsupported(args.data, args.quick)
            print(
                f"{exp.name:34s} {exp.thesis:22s} needs: {', '.join(exp.needs) or 'simulator'}"
                f"{'  [' + why + ']' if why else ''}"
            )
        return 0

    if args.readme_only:
        if args.update_readme is None:
            print("learn2drive: error: --readme-only needs --update-readme README", file=sys.stderr)
            return 2
        report = report_face.load_report(args.out / report_face.REPORT_JSON)
    else:
        report = report_face.reproduce(
            args.data,
            args.out,
            seed=args.seed,
            quick=args.quick,
            only=args.only,
            run=not args.report_only,
        )
        print(args.out / report_face.REPORT_HTML)
    if args.update_readme is not None:
        report_face.update_readme(args.update_readme, report)
        log.info("updated the results table in %s", args.update_readme)
    return 0 if args.readme_only else _failures("reproduce", report, args.out)


def run_demo(args) -> int:
    import time

    from learn2drive import outputs
    from learn2drive.cli import checks, main
    from learn2drive.report import demo

    checks.options(
        args,
        out=checks.out_dir,
        miles=checks.positive,
        run_miles=checks.positive,
        seed=checks.nonnegative,
    )
    steps = demo.loop_steps(args.out, miles=args.miles, run_miles=args.run_miles, seed=args.seed)
    steps = [] if args.report_only else steps
    code, rows = demo.run_steps(steps, main, total=len(steps) + 1)
    if code:
        print(f"learn2drive demo: the step '{rows[-1]['step']}' failed", file=sys.stderr)
        return code
    n = len(steps) + 1
    print(f"[{n}/{n}] the quick report: learn2drive reproduce --quick --out {args.out}")
    start = time.perf_counter()
    report = report_face.reproduce(
        None,
        args.out,
        seed=args.seed,
        quick=True,
        title="learn2drive demo: the thesis on a simulated drive",
    )
    rows.append({"step": "the quick report", "command": "", "wall_s": time.perf_counter() - start})
    print(f"[{n}/{n}] the quick report: {rows[-1]['wall_s']:.1f} s")
    outputs.write_result(args.out / demo.DEMO_JSON, {"steps": rows}, args)
    if steps:
        print(f"annotated MCAP: {(args.out / 'annotated.mcap').resolve()}")
    print(f"report: {(args.out / report_face.REPORT_HTML).resolve()}")
    return _failures("demo", report, args.out)


def _failures(command: str, report: dict, out: Path) -> int:
    """1 with a last line naming the experiments that failed in this run, else 0."""

    failed = report_face.failed_in_run(report)
    if not failed:
        return 0
    print(
        f"learn2drive {command}: {len(failed)} experiment(s) failed: {', '.join(failed)} "
        f"(their errors are in {out / report_face.REPORT_HTML})",
        file=sys.stderr,
    )
    return 1
