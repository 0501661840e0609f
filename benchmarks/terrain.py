"""Terrain-roughness benchmarks (thesis ch. 3 sizes): scoring and fitting the pairwise classifier.

1. ``score``: R_combined of every event of a test stretch of about 1.2 million points (the thesis's
   1,176,375) with the numba kernel, against the plain numpy pairwise version (full N x N matrices,
   full sort) on the same patches in the same run. Targets: at least 30x faster, whole scoring < 10 s.
2. ``fit``: one full coordinate-descent fit (6 sweeps, all 13 parameters) on about 0.9 million
   training points (the thesis's 887,878). Target: under 5 minutes on 2 cores.

Data: by default seeded synthetic stretches at the thesis's sizes (13,325 test and 11,470 training
events, 44 and 39 points per patch: flat ground whose z drifts with the time between scans, 0.4 %
of events with a few-centimetre step under one wheel); ``--train`` / ``--test`` take labelled
datasets from ``learn2drive terrain label`` instead (thinned to ``--max-points`` per patch).
Prints a table and writes benchmarks/results/terrain.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numba
import numpy as np

from learn2drive.terrain import RoughnessClassifier, TerrainDataset
from learn2drive.terrain import _kernel


def synthetic_stretch(n_events: int, points_per_patch: int, seed: int) -> TerrainDataset:
    """Patches 0.6 m wide and 1.5 m long; z drifts 3 cm per second between scans (fig. 3.3) plus 5 mm
    noise; 0.4 % of events (ruggedness 1/s) hold a 2-6 cm step under the left wheel."""
    rng = np.random.default_rng(seed)
    n = 2 * n_events * points_per_patch
    pts = np.empty((n, 6))
    pts[:, 0] = rng.uniform(0.0, 1.5, n)
    pts[:, 1] = rng.uniform(-0.3, 0.3, n)
    pts[:, 3] = rng.uniform(0.0, 1.2, n)
    drift = np.repeat(rng.normal(0.0, 0.03, 2 * n_events), points_per_patch)
    pts[:, 2] = drift * pts[:, 3] + rng.normal(0.0, 0.005, n)
    pts[:, 4:] = rng.normal(0.0, 0.05, (n, 2))
    rugged = rng.random(n_events) < 0.004
    rugged[:3] = True
    for e in np.flatnonzero(rugged):
        a = 2 * e * points_per_patch
        seg = slice(a, a + points_per_patch)
        step = pts[seg, 0] > rng.uniform(0.3, 1.2)
        pts[seg, 2] += np.where(step, rng.uniform(0.02, 0.06), 0.0)
    rug = np.where(rugged, 1.0, rng.uniform(0.0, 0.3, n_events))
    return TerrainDataset(points=pts, offsets=np.arange(0, n + 1, points_per_patch), laser=np.zeros(n, np.int16),
                          t=np.arange(n_events, dtype=float), shock=rug, speed=np.ones(n_events), ruggedness=rug,
                          distance=1.5 * np.arange(n_events), position=np.zeros((n_events, 2)),
                          meta={"source": f"synthetic seed {seed}"})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", help="labelled training dataset (.npz); default synthetic")
    ap.add_argument("--test", help="labelled test dataset (.npz); default synthetic")
    ap.add_argument("--max-points", type=int, default=48)
    ap.add_argument("--sweeps", type=int, default=6)
    ap.add_argument("--threshold", type=float, default=0.5, help="positive ruggedness, 1/s (synthetic: 0.5)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    load = lambda p: TerrainDataset.load(p).subsample(args.max_points)  # noqa: E731
    train = load(args.train) if args.train else synthetic_stretch(11_470, 39, seed=1)
    test = load(args.test) if args.test else synthetic_stretch(13_325, 44, seed=2)

    # -- fit -----------------------------------------------------------------------------------
    clf = RoughnessClassifier(n_sweeps=args.sweeps, positive_threshold=args.threshold, random_state=0)
    clf.fit(train.take(slice(0, 200)))  # compile the kernels outside the timings
    t0 = time.perf_counter()
    clf.fit(train)
    fit_s = time.perf_counter() - t0
    pairs = int(np.sum(train.patch_sizes * (train.patch_sizes - 1) // 2))

    # -- score ---------------------------------------------------------------------------------
    theta = clf.theta_
    a, ups, omega = np.ascontiguousarray(theta[:10]), float(theta[10]), clf.omega_
    _kernel.patch_scores(test.points[:1000], test.offsets[:11], a, ups, omega, np.inf, np.nan)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        score = clf.decision_function(test)
        times.append(time.perf_counter() - t0)
    numba_s = min(times)
    t0 = time.perf_counter()
    ref = _kernel.patch_scores_numpy(test.points, test.offsets, a, ups, omega)
    numpy_s = time.perf_counter() - t0
    same = np.allclose(_kernel.patch_scores(test.points, test.offsets, a, ups, omega, np.inf, np.nan), ref,
                       rtol=1e-9, atol=1e-12)
    truth = test.labels(args.threshold)
    pred = score > clf.mu_

    rows = [
        ("score: numba kernel (whole decision_function)", numba_s, test.n_points / numba_s),
        ("score: plain numpy pairwise", numpy_s, test.n_points / numpy_s),
        ("fit: 13-parameter coordinate descent", fit_s, train.n_points / fit_s),
    ]
    print(f"test: {len(test)} events, {test.n_points:,} points; train: {len(train)} events, {train.n_points:,} "
          f"points, {pairs:,} pairs; {os.cpu_count()} cores, numba {numba.__version__}, "
          f"{numba.config.NUMBA_NUM_THREADS} threads; load average {os.getloadavg()[0]:.1f}")
    print(f"{'step':48s} {'seconds':>9s} {'points/s':>12s}")
    for name, s, rate in rows:
        print(f"{name:48s} {s:9.3f} {rate:12,.0f}")
    speedup = numpy_s / numba_s
    print(f"numba vs numpy: {speedup:.1f}x (target >= 30x), same scores: {same}; scoring "
          f"{'<' if numba_s < 10 else '>='} 10 s; fit {fit_s / 60:.2f} min (target < 5 min)")
    print(f"fit: TP - 5 FP = {clf.objective_:.3f} on train; on test TP {pred[truth].mean():.3f}, "
          f"FP {pred[~truth].mean():.4f}")

    result = {
        "machine": {"cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
                    "numba": numba.__version__, "load_average": os.getloadavg()[0]},
        "data": {"train": args.train or "synthetic seed 1", "test": args.test or "synthetic seed 2",
                 "test_events": len(test), "test_points": test.n_points, "train_events": len(train),
                 "train_points": train.n_points, "train_pairs": pairs},
        "score": {"numba_s": numba_s, "numpy_s": numpy_s, "speedup": speedup, "numba_points_per_s":
                  test.n_points / numba_s, "numpy_points_per_s": test.n_points / numpy_s, "same_scores": bool(same)},
        "fit": {"seconds": fit_s, "sweeps": args.sweeps, "objective_train": clf.objective_,
                "params": clf.learned_parameters()},
    }
    out = Path(__file__).with_name("results") / "terrain.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
