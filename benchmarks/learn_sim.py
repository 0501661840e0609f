"""``learn2drive learn`` on simulated desert drives written as MCAP: the targets of issue 19.

1. ``drive``: one long drive (default 10 miles, seed 11, two roof lasers at 1 degree, the
   calibrated human driving) learned by ``learn LOG --out BUNDLE``: its wall and CPU time (with the
   load average, the machine is shared), whether the terrain classifier's held-out ROC lies above
   both z-difference baselines at FPR 5-20 %, and whether the planner's held-out loss is below the
   best constant speed's.
2. ``updates``: successive drives (default five quarter miles of the hard desert, seeds 102-106;
   ``--first-seed``)
   learned through the bundle path: ``learn`` on the first, then ``learn --update`` with each next
   one. After each bundle, its terrain classifier is scored on one fixed held-out drive (half a
   mile of the desert route itself, seed 101) by AUROC with a 95 % bootstrap band over 50 m blocks
   of its road, and its planner by its loss (eq. 2.4) on that drive's human. The planner's
   run-to-run noise is the spread (std) of that loss over planners learned from each drive alone.
   Plotted: AUROC vs miles learned.
3. ``humans``: the speed part alone on drives of each simulated human (default 1.2 miles, seeds
   11-13, no lasers: the speed part needs none): the near-limit human follows the limits within a
   few per cent, so there is little for the planner to learn.

Simulated drives are cached in ``--work`` (simulating is not timed). Usage::

    .venv/bin/python benchmarks/learn_sim.py drive [--miles 10] [--workers 2]
    .venv/bin/python benchmarks/learn_sim.py updates [--miles 0.25] [--drives 5]
    .venv/bin/python benchmarks/learn_sim.py humans [--miles 1.2] [--seeds 11 12 13]

Writes benchmarks/results/learn_sim_<mode>.json (or ``--result``; and learn_sim_updates.png, or
``--figure``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

from learn2drive import outputs
from learn2drive.cli import main
from learn2drive.tables import format_table

RESULTS = Path(__file__).parent / "results"


def cpu_seconds() -> float:
    """CPU time of this process and its finished children (Dask workers), user + system."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def sim_log(
    work: Path,
    miles: float,
    seed: int,
    zones_per_mile: float | None = None,
    *,
    lasers: int = 2,
    human: str = "calibrated",
) -> Path:
    """A simulated desert drive (by default the calibrated human, two lasers at 1 degree) as MCAP,
    made once."""
    from learn2drive.io.mcap_writer import write_mcap
    from learn2drive.sim import laser_set, simulate
    from learn2drive.sim.terrain import ROUTES

    route = ROUTES["desert"]
    tag = "desert"
    if zones_per_mile is not None:
        route = dataclasses.replace(route, name="desert-hard", zones_per_mile=zones_per_mile)
        tag = f"desert-{zones_per_mile:g}zones"
    if (lasers, human) != (2, "calibrated"):
        tag += f"-{lasers}lasers-{human}"
    path = work / f"{tag}-{miles:g}mi-seed{seed}.mcap"
    if not path.exists():
        t0 = time.perf_counter()
        drive = simulate(
            route=route, miles=miles, seed=seed, lasers=laser_set(lasers, 1.0), human=human
        )
        write_mcap(drive, path)
        print(f"simulated {path.name} in {time.perf_counter() - t0:.0f} s", flush=True)
    return path


def timed_learn(argv: list[str]) -> dict:
    """``learn2drive ARGV`` here: exit code, wall and CPU seconds, load averages around it."""
    load0, cpu0, t0 = os.getloadavg(), cpu_seconds(), time.perf_counter()
    code = main(argv)
    wall, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
    return {
        "exit": code,
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "load_1_5_15_start": [round(x, 2) for x in load0],
        "load_1_5_15_end": [round(x, 2) for x in os.getloadavg()],
    }


def drive_mode(args) -> dict:
    log = sim_log(args.work, args.miles, args.seed)
    bundle = args.work / f"bundle-{log.stem}"
    argv = ["learn", str(log), "--out", str(bundle), "--parts", "speed", "terrain", "-q"]
    if args.workers:
        argv += ["--scheduler", "local", "--workers", str(args.workers)]
    timing = timed_learn(argv)
    doc = json.loads((bundle / "manifest.json").read_text())
    speed, terrain = doc["parts"]["speed"], doc["parts"]["terrain"]
    sm, tm = speed["metrics"], terrain["metrics"]
    return {
        "log": log.name,
        "miles": args.miles,
        "seed": args.seed,
        "timing": timing,
        "under_10_minutes_wall": timing["wall_s"] < 600,
        "speed": {
            "params": speed["params"],
            "test_loss": sm["test_loss"],
            "constant_test_loss": sm["constant_test_loss"],
            "limits_test_loss": sm["limits_test_loss"],
            "beats_constant": sm["beats_constant"],
            "beats_limits": sm["beats_limits"],
            "test_length_m": sm["test_length_m"],
        },
        "terrain": {
            "auroc": tm["auroc"],
            "tpr_at_fpr": tm["tpr_at_fpr"],
            "above_both_baselines_fpr_5_20": tm["above_both_baselines_fpr_5_20"],
            "test_events": tm["test_events"],
            "test_positives": tm["test_positives"],
            "train_events": tm["train_events"],
            "train_positives": tm["train_positives"],
            "notes": terrain["notes"],
        },
    }


def held_out(log: Path) -> tuple[object, object]:
    """The held-out drive's human trace and labelled events, as ``learn`` prepares a log."""
    from learn2drive.perception.logs import read_log
    from learn2drive.speed import HumanTrace
    from learn2drive.terrain import TerrainDataset
    from learn2drive.terrain.dataset import ARRAY_FIELDS

    head, prep = read_log(log, parts={"speed": {}, "terrain": {}})
    if head["failed"] or set(prep) != {"speed", "terrain"}:
        raise SystemExit(f"{log}: cannot hold it out: {head['failed'] or head['skipped']}")
    s, t = prep["speed"].arrays, prep["terrain"].arrays
    trace = HumanTrace(
        *(np.asarray(s[f], float) for f in ("t", "position", "speed", "shock", "limit")),
        source=log.name,
    )
    events = TerrainDataset(**{f: t[f] for f in ARRAY_FIELDS}, meta={"source": log.name})
    return trace, events


def planner_loss(planner, trace) -> float:
    """Eq. 2.4 of ``planner`` on the whole of ``trace``: tracking loss plus alpha / beta."""
    from learn2drive.speed.learn import loss

    track, pen = loss([trace], planner)
    return float(track + pen)


def updates_mode(args) -> dict:
    from sklearn.metrics import roc_auc_score

    from learn2drive.perception.bundle import load_bundle
    from learn2drive.speed.learn import best_constant_speed, fit_to_human, tracking_loss
    from learn2drive.terrain import figures
    from learn2drive.terrain.experiments import (
        UpdateResult,
        block_bootstrap_weights,
        weighted_auroc,
    )

    zones = args.zones_per_mile
    test_log = sim_log(args.work, args.test_miles, args.test_seed)  # the desert route itself
    seeds = range(args.first_seed, args.first_seed + args.drives)
    logs = [sim_log(args.work, args.miles, s, zones) for s in seeds]
    trace, events = held_out(test_log)
    bundle = args.work / f"bundle-updates-{args.miles:g}mi"
    fast = ["--parts", "speed", "terrain", "--restarts", str(args.restarts), "-q"]
    weights = block_bootstrap_weights(events.distance, block_m=50.0, n_boot=1000, seed=0)
    rows, scores, tp, obj, traces, positives = [], [], [], [], [], []
    for k, log in enumerate(logs):
        argv = ["learn", str(log), "--out", str(bundle), *fast]
        if k:
            argv += ["--update", str(bundle)]
        timing = timed_learn(argv)
        if timing["exit"] != 0:
            raise SystemExit(f"learn exited {timing['exit']} on {log.name}")
        b = load_bundle(bundle)
        if "terrain" not in b.parts:  # e.g. a first drive whose held-out tail has no rugged event
            why = b.skipped.get("terrain", "not in the bundle")
            raise SystemExit(f"no terrain part after {log.name}: {why}")
        clf = b.parts["terrain"].model.models["self-supervised"]
        truth = events.labels(clf.positive_threshold)
        score = clf.decision_function(events)
        pred = score > clf.mu_
        scores.append(score)
        tp.append(float(pred[truth].mean() - clf.lam * pred[~truth].mean()))
        obj.append(float(getattr(clf, "objective_", np.nan)))
        positives.append(b.parts["terrain"].metrics["train_positives"])
        model = b.parts["speed"].model
        traces = model.traces
        rows.append(
            {
                "bundle after": log.name,
                "miles_learned": round(args.miles * (k + 1), 3),
                "terrain_train_events": b.parts["terrain"].metrics["train_events"],
                "terrain_bundle_test_events": b.parts["terrain"].metrics["test_events"],
                "auroc": round(float(roc_auc_score(truth, score)), 4),
                "planner_alpha_g": round(model.planner.alpha_g, 4),
                "planner_beta_mph_s": round(model.planner.beta_mph_s, 4),
                "planner_loss": round(planner_loss(model.planner, trace), 4),
                "wall_s": timing["wall_s"],
                "cpu_s": timing["cpu_s"],
            }
        )
        print(format_table(rows[-1:]), flush=True)
    # the planner's run-to-run noise: its held-out loss when learned from each drive alone
    alone = [planner_loss(fit_to_human([tr]).planner, trace) for tr in traces]
    noise = float(np.std(alone, ddof=1))
    losses = [r["planner_loss"] for r in rows]
    worse = [b - a for a, b in zip(losses, losses[1:])]
    const = best_constant_speed([tr.take(slice(0, tr.cut(0.5))) for tr in traces])
    truth = events.labels(clf.positive_threshold)
    boot = np.array([[weighted_auroc(s, truth, w) for w in weights] for s in scores])
    auroc = np.array([r["auroc"] for r in rows])
    result = UpdateResult(
        [r["bundle after"] for r in rows],
        np.array([r["miles_learned"] for r in rows]),
        np.array([r["terrain_train_events"] for r in rows]),
        np.array(positives),
        auroc,
        np.nanpercentile(boot, [2.5, 97.5], axis=1).T,
        np.array(tp),
        np.array(obj),
        float(auroc[-1] - auroc[0]),
        np.nanpercentile(boot[-1] - boot[0], [2.5, 97.5]),
        test_log.name,
        len(events),
        int(truth.sum()),
        50.0,
        1000,
    )
    fig = figures.plot_auroc_vs_miles_learned(result)
    fig.axes[0].set_xlabel("miles learned (logs given to learn / learn --update)")
    outputs.save_figure(fig, args.figure, dpi=110)
    return {
        "drives": [log.name for log in logs],
        "held_out": test_log.name,
        "held_out_events": len(events),
        "held_out_positives": int(truth.sum()),
        "restarts": args.restarts,
        "rows": rows,
        "auroc_gain": round(result.gain, 4),
        "auroc_gain_band_95": [round(float(x), 4) for x in result.gain_band],
        "auroc_band_95": [[round(float(x), 4) for x in b] for b in result.auroc_band],
        "gain_at_least_0_03": bool(result.gain >= 0.03),
        "planner_loss_each_drive_alone": [round(x, 4) for x in alone],
        "planner_noise_std": round(noise, 4),
        "planner_worst_step": round(max(worse), 4) if worse else None,
        "planner_never_worse_than_noise": bool(all(w <= noise for w in worse)),
        "held_out_constant_speed_loss": round(
            tracking_loss([trace], [np.full(len(trace), const)]), 4
        ),
        "held_out_limits_loss": round(tracking_loss([trace], [trace.limit]), 4),
        "figure": str(args.figure),
    }


def humans_mode(args) -> dict:
    """The speed part on each simulated human (no lasers: the speed part needs none), per seed."""
    from learn2drive.perception.speed import SpeedLearner
    from learn2drive.sim import simulate

    rows = []
    for human in ("near-limit", "calibrated"):
        for seed in args.seeds:
            drive = simulate("desert", args.miles, seed, human=human)
            m = SpeedLearner().learn([drive]).metrics
            rows.append(
                {
                    "human": human,
                    "seed": seed,
                    "planner": round(m["test_loss"], 3),
                    "constant": round(m["constant_test_loss"], 3),
                    "limits": round(m["limits_test_loss"], 3),
                    "beats_constant": m["beats_constant"],
                    "beats_limits": m["beats_limits"],
                }
            )
            print(format_table(rows[-1:]), flush=True)
    return {"miles": args.miles, "rows": rows}


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=("drive", "updates", "humans"), help="which target to measure")
    ap.add_argument("--work", type=Path, default=Path("/tmp/learn-sim"), help="drives cached here")
    ap.add_argument("--miles", type=float, default=None, help="miles of each drive learned")
    ap.add_argument("--seed", type=int, default=11, help="drive: the drive's seed")
    ap.add_argument("--workers", type=int, default=None, help="drive: --scheduler local workers")
    ap.add_argument("--drives", type=int, default=5, help="updates: successive drives")
    ap.add_argument("--first-seed", type=int, default=102, help="updates: the first drive's seed")
    ap.add_argument(
        "--seeds", type=int, nargs="+", default=[11, 12, 13], help="humans: the drives' seeds"
    )
    ap.add_argument("--zones-per-mile", type=float, default=12.0, help="updates: rough zones")
    ap.add_argument("--test-miles", type=float, default=0.5, help="updates: held-out drive miles")
    ap.add_argument("--test-seed", type=int, default=101, help="updates: held-out drive seed")
    ap.add_argument("--restarts", type=int, default=1, help="updates: terrain visiting orders")
    ap.add_argument(
        "--figure", type=Path, default=RESULTS / "learn_sim_updates.png", help="updates: plot"
    )
    ap.add_argument(
        "--result", type=Path, default=None, help="the JSON (default results/learn_sim_<mode>.json)"
    )
    args = ap.parse_args(argv)
    if args.miles is None:
        args.miles = {"drive": 10.0, "updates": 0.25, "humans": 1.2}[args.mode]
    args.work.mkdir(parents=True, exist_ok=True)
    modes = {"drive": drive_mode, "updates": updates_mode, "humans": humans_mode}
    doc = modes[args.mode](args)
    doc.update(
        benchmark=f"learn_sim {args.mode}",
        python=platform.python_version(),
        machine=platform.machine(),
        cores=os.cpu_count(),
    )
    out = args.result or RESULTS / f"learn_sim_{args.mode}.json"
    outputs.write_json(out, doc)
    print(json.dumps(doc, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main_())
