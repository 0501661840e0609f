"""Simulating, labelling and fitting a terrain stretch (thesis ch. 3): this tree against an old one.

The laser simulation (``sim/simulate.py`` and ``sim/kernels.py``: ``cast_scans``), the labelling
(``terrain/labelling.py``: ``label_drive``) and the classifier's fit (``terrain/classifier.py``:
the coordinate descent) of the commit ``--old`` are loaded from git beside the current ones and run
on the same stretch in the same process, one after the other, so that a busy machine slows both
alike: the ratios old / new are what this measures. The new simulation runs twice: casting every
beam (its laser points checked against the old ones bit for bit) and casting only near the wheels
(``lasers_near_wheels``, as the report's terrain part does: its labelled dataset checked against
the old pipeline's bit for bit, but for the count of points given to the labeller), and the fitted
parameters are compared too. Prints a table and writes benchmarks/results/terrain_prep.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from learn2drive.sim import laser_set, simulate
from learn2drive.terrain import classifier, labelling
from learn2drive.terrain.labelling import THESIS_LABELS

ROOT = Path(__file__).resolve().parents[1]
simulate_module = sys.modules["learn2drive.sim.simulate"]  # the package's name is the function


def old_module(commit: str, path: str, name: str, folder: Path):
    """The module at ``path`` as of ``commit``, imported from a file in ``folder`` (numba caches
    beside a kernel's source file, so the old kernels need one)."""
    source = subprocess.run(
        ["git", "show", f"{commit}:{path}"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout
    file = folder / f"{name}.py"
    file.write_text(source)
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w0, time.process_time() - c0, out


def points(drive) -> list[np.ndarray]:
    out = []
    for name in sorted(drive.streams):
        s = drive.streams[name]
        if s.kind == "points":
            out += [s.loader.xyz, s.loader.t, s.loader.beam, s.loader.range, s.loader.offsets]
    return out


def same_dataset(a, b) -> bool:
    fields = ("points", "offsets", "laser", "t", "shock", "speed", "ruggedness", "distance")
    return (
        all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in fields)
        and a.skipped == b.skipped
        and a.meta == b.meta
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", default="ac2bdec", help="the commit to compare with")
    ap.add_argument("--route", default="desert")
    ap.add_argument("--miles", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--lasers", type=int, default=5)
    ap.add_argument("--resolution", type=float, default=1.0, help="degrees between beams")
    ap.add_argument("--radius", type=float, default=0.10, help="patch radius, m")
    ap.add_argument("--sweeps", type=int, default=4, help="sweeps of the fits compared")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="l2d-old-"))
    old_kn = old_module(args.old, "src/learn2drive/sim/kernels.py", "old_sim_kernels", tmp)
    old_sim = old_module(args.old, "src/learn2drive/sim/simulate.py", "old_sim_simulate", tmp)
    old_sim.kn = old_kn
    old_lab = old_module(args.old, "src/learn2drive/terrain/labelling.py", "old_labelling", tmp)
    old_clf = old_module(args.old, "src/learn2drive/terrain/classifier.py", "old_classifier", tmp)
    config = dataclasses.replace(THESIS_LABELS, radius=args.radius)

    def sim(miles, old=False, near=None):
        kw = {} if near is None else {"lasers_near_wheels": near}
        return (old_sim.simulate if old else simulate)(
            route=args.route,
            miles=miles,
            seed=args.seed,
            lasers=laser_set(args.lasers, args.resolution),
            **kw,
        )

    def label(module, drive):
        track = drive.meta["config"].vehicle.track_m
        return module.label_drive(drive, dataclasses.replace(config, track=track))

    for old, near in ((True, None), (False, None), (False, args.radius)):  # compile outside
        label(labelling, sim(0.02, old, near))
    w_old, c_old, old_drive = timed(lambda: sim(args.miles, old=True))
    w_all, c_all, all_drive = timed(lambda: sim(args.miles))
    w_new, c_new, new_drive = timed(lambda: sim(args.miles, near=args.radius))
    same_points = all(np.array_equal(a, b) for a, b in zip(points(old_drive), points(all_drive)))
    del all_drive
    wl_old, cl_old, old_data = timed(lambda: label(old_lab, old_drive))
    wl_new, cl_new, new_data = timed(lambda: label(labelling, new_drive))
    seen = old_data.meta["points_seen"], new_data.meta["points_seen"]
    old_data.meta.pop("points_seen")
    new_data.meta.pop("points_seen")
    same_labels = same_dataset(old_data, new_data)

    def fit(module):
        return module.RoughnessClassifier(n_sweeps=args.sweeps, random_state=0).fit(new_data)

    fit(classifier)  # compile outside the timings
    wf_old, cf_old, old_fit = timed(lambda: fit(old_clf))
    wf_new, cf_new, new_fit = timed(lambda: fit(classifier))
    same_fit = np.array_equal(old_fit.theta_, new_fit.theta_) and (
        old_fit.mu_,
        old_fit.objective_,
    ) == (new_fit.mu_, new_fit.objective_)
    rows = [
        ("simulate (laser casting), old", w_old, c_old),
        ("simulate, new, every beam", w_all, c_all),
        ("simulate, new, near the wheels", w_new, c_new),
        ("label_drive, old", wl_old, cl_old),
        ("label_drive, new", wl_new, cl_new),
        (f"fit ({args.sweeps} sweeps), old", wf_old, cf_old),
        (f"fit ({args.sweeps} sweeps), new", wf_new, cf_new),
    ]
    load = os.getloadavg()[0]
    print(
        f"{args.miles:g} mi of {args.route!r} seed {args.seed}, {args.lasers} lasers at "
        f"{args.resolution:g} deg; {len(new_data)} events, {new_data.n_points:,} points; "
        f"{os.cpu_count()} cores, numba {numba.config.NUMBA_NUM_THREADS} threads; "
        f"load average {load:.1f}"
    )
    print(f"{'step':34s} {'wall s':>8s} {'CPU s':>8s}")
    for name, w, c in rows:
        print(f"{name:34s} {w:8.2f} {c:8.2f}")
    ratios = {"simulate": w_old / w_new, "label": wl_old / wl_new, "fit": wf_old / wf_new}
    ratios["all"] = (w_old + wl_old + wf_old) / (w_new + wl_new + wf_new)
    print(
        "old / new (wall): "
        + ", ".join(f"{k} {v:.2f}x" for k, v in ratios.items())
        + f"; same laser points (every beam): {same_points}; same dataset: {same_labels} (points "
        + f"given to the labeller {seen[0]:,} -> {seen[1]:,}); same fit: {same_fit}"
    )
    result = {
        "args": vars(args),
        "load_average": load,
        "cores": os.cpu_count(),
        "threads": numba.config.NUMBA_NUM_THREADS,
        "events": len(new_data),
        "points": new_data.n_points,
        "rows": [{"step": n, "wall_s": w, "cpu_s": c} for n, w, c in rows],
        "ratios": ratios,
        "same_laser_points": same_points,
        "same_dataset": same_labels,
        "points_seen_old_new": seen,
        "same_fit": same_fit,
    }
    out = Path(__file__).with_name("results") / "terrain_prep.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
