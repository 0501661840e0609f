"""``learn2drive demo``: the whole loop on the simulator, step by step, each step the command a user
would type (printed before it runs, its wall time after): simulate a training drive, ``learn`` a
bundle from it, simulate a different drive, ``run`` the bundle on it into an annotated MCAP, drive
the simulated car on that road with the bundle in closed loop (``sim --driver``), then the quick
report (``reproduce --quick``). The step times go to ``demo.json`` beside the report.

The drives are short and ``learn`` runs one restart of two sweeps so that ``make demo`` stays within
its budget (timings: benchmarks/README.md); a step is one more entry in :func:`loop_steps`.
"""

from __future__ import annotations

import dataclasses
import shlex
import time
from collections.abc import Callable
from pathlib import Path

#: The demo's drives: the terrain experiment's road with two lasers at 1 degree, as the drive
#: tests/perception/test_sim_logs.py learns both parts from (1.2 miles, seed 11). On one laser, or
#: a mile of seed 1, the terrain part met too few rugged events to learn (it is then skipped,
#: with the reason, and the speed part runs alone).
ROUTE, LASERS, LASER_RESOLUTION_DEG = "desert", 2, 1.0
#: Miles of the training drive, and its seed at the demo's default ``--seed`` 1.
MILES, TRAIN_SEED = 1.2, 11
#: Miles of the drive the bundle runs on.
RUN_MILES = 0.1
#: The annotated MCAP's first stamp (a simulated clock starts at 0, which Foxglove shows as 1970).
START_TIME = "2026-06-01T12:00:00Z"
DEMO_JSON = "demo.json"


@dataclasses.dataclass(frozen=True)
class Step:
    """One step of the demo: what it does and the ``learn2drive`` command line that does it."""

    title: str
    argv: tuple[str, ...]


def loop_steps(
    out: Path, *, miles: float = MILES, run_miles: float = RUN_MILES, seed: int = 1
) -> list[Step]:
    """The simulated loop's steps writing into ``out``: train.mcap (``miles``), bundle/, test.mcap
    (``run_miles``, another seed: a different drive), annotated.mcap, and the closed-loop drive of
    the same road (closed_loop.mcap, closed_loop.json)."""
    train, test = out / "train.mcap", out / "test.mcap"
    bundle, annotated = out / "bundle", out / "annotated.mcap"

    def sim(path: Path, length: float, s: int) -> tuple[str, ...]:
        return ("sim", "--route", ROUTE, "--miles", f"{length:g}", "--seed", str(s)) + (
            "--lasers", str(LASERS), "--laser-resolution", f"{LASER_RESOLUTION_DEG:g}",
            "-o", str(path), "--overwrite",
        )  # fmt: skip

    return [
        Step("simulate a training drive", sim(train, miles, TRAIN_SEED + seed - 1)),
        Step(
            "learn the speed and terrain parts from it",
            ("learn", str(train), "--out", str(bundle), "--parts", "speed", "terrain")
            + ("--restarts", "1", "--sweeps", "2", "--seed", str(seed)),
        ),
        Step("simulate a different drive", sim(test, run_miles, TRAIN_SEED + seed)),
        Step(
            "run the bundle on it, causally, into an annotated MCAP",
            ("run", str(bundle), str(test), "-o", str(annotated), "--overwrite")
            + ("--start-time", START_TIME),
        ),
        Step(
            "drive the simulated car with the bundle, closed loop",
            sim(out / "closed_loop.mcap", run_miles, TRAIN_SEED + seed)
            + ("--driver", str(bundle), "--result", str(out / "closed_loop.json")),
        ),
    ]


def run_steps(
    steps: list[Step], main: Callable[[list[str]], int], *, total: int | None = None
) -> tuple[int, list[dict]]:
    """Run each step's command with ``main`` (``learn2drive.cli.main``) in order, printing
    ``[k/total]`` with the command before and its wall time after; stop at the first that fails.
    Returns (its exit status or 0, one row per step run)."""
    total = len(steps) if total is None else total
    rows = []
    for k, step in enumerate(steps, 1):
        command = shlex.join(step.argv)
        print(f"[{k}/{total}] {step.title}: learn2drive {command}", flush=True)
        start = time.perf_counter()
        code = main(list(step.argv))
        rows.append({"step": step.title, "command": command, "wall_s": time.perf_counter() - start})
        print(f"[{k}/{total}] {step.title}: {rows[-1]['wall_s']:.1f} s", flush=True)
        if code:
            return code, rows
    return 0, rows


__all__ = ["DEMO_JSON", "MILES", "RUN_MILES", "Step", "loop_steps", "run_steps"]
