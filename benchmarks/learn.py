"""``learn2drive learn`` against the per-part commands it chains, and 2 Dask workers against 1.

Simulated desert drives (IMU, pose, wheel speed, speed limit, two roof lasers at 1 degree, the
calibrated human driving) are written as MCAP files (not timed), then learned three ways, every
command run in this process:

1. parts    -- per log, one after another: ``speed fit --drive LOG``, ``terrain label --log LOG``
               and ``terrain fit`` of the classifier and both z-difference baselines on its dataset;
2. learn    -- ``learn LOG ... --out BUNDLE`` (the same sweeps, one visiting order: ``--restarts
               1``), here, one log after another;
3. dask N   -- the same with ``--scheduler local --workers N`` for N = 1 and 2 (reading and
               labelling each log is one task; the fits run here).

Logs learned per minute (wall clock) for each: the bundle must not be slower than the parts' own
steps. Usage: .venv/bin/python benchmarks/learn.py [--logs 4] [--miles 2] [--quick]
[--log MCAP ...] [--warm-up]; ``--quick`` (2 logs of 0.2 mile) shows that it runs and measures
little; ``--log`` learns MCAPs made before instead; ``--warm-up`` first learns the first log
untimed. Writes benchmarks/results/learn.json.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from learn2drive import outputs
from learn2drive.cli import main
from learn2drive.io.mcap_writer import write_mcap
from learn2drive.sim import laser_set, simulate
from learn2drive.tables import format_table

RESULTS = Path(__file__).parent / "results" / "learn.json"


#: Commands that exited non-zero (a drive too short to have rugged events: its terrain fit refuses),
#: listed with the results; their time still counts, the work was done up to the refusal.
FAILED: list[str] = []


def _run(argv: list[str]) -> float:
    """Seconds ``learn2drive ARGV`` took here."""
    t0 = time.perf_counter()
    if main(argv) != 0:
        FAILED.append(" ".join(argv))
    return time.perf_counter() - t0


def parts(logs: list[Path], work: Path, sweeps: int) -> float:
    took = 0.0
    for log in logs:
        out = work / "parts" / log.stem
        took += _run(["speed", "fit", "--drive", str(log), "--out", str(out)])
        took += _run(["terrain", "label", "--log", str(log), "--out", str(out)])
        for model in ("self-supervised", "zdiff-all", "zdiff-closest"):
            took += _run(
                [
                    "terrain",
                    "fit",
                    str(out / f"{log.stem}.npz"),
                    "--model",
                    model,
                    "--sweeps",
                    str(sweeps),
                    "-o",
                    str(out / f"{model}.json"),
                ]
            )
    return took


def learn(logs: list[Path], work: Path, sweeps: int, workers: int | None) -> float:
    name = "learn" if workers is None else f"dask-{workers}"
    argv = ["learn", *map(str, logs), "--out", str(work / name), "--restarts", "1"]
    argv += ["--sweeps", str(sweeps), "--parts", "speed", "terrain"]
    if workers is not None:
        argv += ["--scheduler", "local", "--workers", str(workers)]
    return _run(argv)


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--logs", type=int, default=4, help="simulated drives to learn from")
    ap.add_argument("--miles", type=float, default=2.0, help="miles of each drive")
    ap.add_argument("--sweeps", type=int, default=4, help="coordinate-descent sweeps of each fit")
    ap.add_argument("--quick", action="store_true", help="2 logs of 0.2 mile: shows it runs")
    ap.add_argument("--out", type=Path, default=RESULTS, help="results JSON")
    ap.add_argument(
        "--log", type=Path, nargs="+", default=None, help="learn these MCAPs (not simulated ones)"
    )
    ap.add_argument(
        "--warm-up",
        action="store_true",
        help="first an untimed learn of the first log, so that no way pays the imports",
    )
    args = ap.parse_args(argv)
    n, miles = (2, 0.2) if args.quick else (args.logs, args.miles)
    if args.log:
        n, miles = len(args.log), None
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="learn-bench-") as tmp:
        work = Path(tmp)
        logs = list(args.log or [])
        for seed in range(11, 11 + n) if not logs else ():
            drive = simulate("desert", miles, seed, lasers=laser_set(2, 1.0), human="calibrated")
            logs.append(write_mcap(drive, work / f"desert-{seed}.mcap"))
        if args.warm_up:
            (work / "warm-up").mkdir()
            learn(logs[:1], work / "warm-up", args.sweeps, None)
        runs = {"parts one after another": parts(logs, work, args.sweeps)}
        runs["learn, here"] = learn(logs, work, args.sweeps, None)
        for w in (1, 2):
            runs[f"learn, {w} Dask worker(s)"] = learn(logs, work, args.sweeps, w)
    rows = [
        {"how": how, "seconds": round(s, 2), "logs_per_minute": round(60 * n / s, 3)}
        for how, s in runs.items()
    ]
    load = os.getloadavg()
    what = f"simulated desert drive(s) of {miles:g} mi" if miles else "log(s) given"
    print(f"{n} {what}, 2 lasers, {args.sweeps} sweeps")
    print(format_table(rows))
    for cmd in FAILED:
        print(f"exited non-zero: learn2drive {cmd}")
    outputs.write_json(
        args.out,
        {
            "benchmark": "learn",
            "logs": n,
            "miles": miles,
            "sweeps": args.sweeps,
            "quick": args.quick,
            "logs_given": [str(p) for p in args.log or []],
            "warm_up": args.warm_up,
            "rows": rows,
            "load_average_1_5_15_min": {
                "start": [round(x, 2) for x in load0],
                "end": [round(x, 2) for x in load],
            },
            "failed_commands": FAILED,
            "python": platform.python_version(),
            "machine": platform.machine(),
        },
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main_())
