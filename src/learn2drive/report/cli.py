"""``learn2drive reproduce`` (every experiment the data supports, resumable, one HTML report) and
``learn2drive demo`` (the quick tour on the simulator)."""

from __future__ import annotations

import sys
from pathlib import Path

from learn2drive.report.readme import load_report, update_readme
from learn2drive.report.runner import REPORT_HTML, REPORT_JSON, reproduce


def register(sub) -> None:
    p = sub.add_parser("reproduce", help="run every thesis experiment the data supports and write one HTML report",
                       description="Runs every registered experiment that the data supports, skipping those "
                                   "already finished in --out with the same parameters, and writes "
                                   "report.html (self-contained) and report.json in --out.")
    p.add_argument("--data", type=Path, help="data root: the layout of ../shared/data, or one log (KITTI raw "
                                             "drive, ROS 1/2 bag, MCAP); without it, the simulator alone")
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output folder (default out/reproduce)")
    p.add_argument("--seed", type=int, default=1, help="seed of every stochastic step (default 1)")
    p.add_argument("--quick", action="store_true", help="small settings: minutes instead of the full run")
    p.add_argument("--only", nargs="+", metavar="PATTERN", help="run only experiments matching these globs")
    p.add_argument("--list", action="store_true", help="list the experiments and what each needs, then stop")
    p.add_argument("--update-readme", type=Path, metavar="README",
                   help="after the run, regenerate the results table in this README from the report")
    p.add_argument("--readme-only", action="store_true",
                   help="with --update-readme: do not run, take the table from an existing --out/report.json")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: assemble the report from the results already in --out (those made with "
                        "other parameters or code are kept and marked)")
    p.set_defaults(func=run_reproduce)

    d = sub.add_parser("demo", help="simulate a drive, run the parts on it, write the report (a few minutes)",
                       description="Simulates a short drive and runs speed selection, terrain learning, "
                                   "proactive control and the vision parts that need no outside data on it, "
                                   "with quick settings; writes report.html and prints where it is.")
    d.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    d.add_argument("--seed", type=int, default=1, help="seed of every stochastic step (default 1)")
    d.set_defaults(func=run_demo)


def run_reproduce(args) -> int:
    if args.list:
        from learn2drive.report.registry import select

        for exp in select(args.only):
            why = exp.unsupported(args.data)
            print(f"{exp.name:34s} {exp.thesis:22s} needs: {', '.join(exp.needs) or 'simulator'}"
                  f"{'  [' + why + ']' if why else ''}")
        return 0
    if args.readme_only:
        if args.update_readme is None:
            print("learn2drive: error: --readme-only needs --update-readme README", file=sys.stderr)
            return 2
        report = load_report(args.out / REPORT_JSON)
    else:
        report = reproduce(args.data, args.out, seed=args.seed, quick=args.quick, only=args.only,
                           run=not args.report_only)
        print(args.out / REPORT_HTML)
    if args.update_readme is not None:
        update_readme(args.update_readme, report)
        print(f"updated the results table in {args.update_readme}", file=sys.stderr)
    failed = [e["name"] for e in report["experiments"] if e["status"] == "failed"]
    return 1 if failed else 0


def run_demo(args) -> int:
    report = reproduce(None, args.out, seed=args.seed, quick=True, title="learn2drive demo: the thesis on a simulated drive")
    failed = [e["name"] for e in report["experiments"] if e["status"] == "failed"]
    if failed:  # the tour still ends with its report; the failures are in it, with their errors
        print(f"learn2drive demo: {len(failed)} experiment(s) failed ({', '.join(failed)}): see the report",
              file=sys.stderr)
    print(f"report: {(args.out / REPORT_HTML).resolve()}")
    return 0
