"""Feature-optimisation speed (thesis ch. 4), each against a baseline measured in the same run.

1. Patch-set extraction, frames/s on the driving video (frames decoded once, up front, for both;
   one OpenCV thread; wall and CPU time, the CPU-time ratio being the steadier on a shared machine):
   ours (tracking + forward-backward check + outliers + patch cutting + bookkeeping) against a bare
   OpenCV loop making the same calls (cvtColor, goodFeaturesToTrack, calcOpticalFlowPyrLK forward
   and backward) and nothing else. Target: ratio >= 0.8. A forward-only bare loop is reported too.
2. Descriptors/s on 32x32 patches, one core (cv2.setNumThreads(1), numba single-threaded): batched
   HOG against a per-patch ``HOGDescriptor.compute`` loop (target >= 20,000/s), and our batched SIFT
   against OpenCV's ``SIFT.compute`` with one keypoint per patch.
3. The whole search (HOG and SIFT, eq. 4.2, the experiment's defaults: scale-invariant objective,
   HOG at length 36) for the endoscopy domain on 2 workers (target < 600 s).

Usage: .venv/bin/python benchmarks/features.py [--repeat 3] [--skip-search]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from learn2drive.features import hog, sift
from learn2drive.features.experiments import (
    ExperimentConfig,
    domain_patch_sets,
    endoscopy_evaluation,
    objective_data,
)
from learn2drive.features.patchsets import TrackerParams, extract_patch_sets, iter_frames
from learn2drive.features.search import hog_space, search
from learn2drive.io import shared_data_root

ROOT = Path(__file__).resolve().parent


def bare_loop(frames, p: TrackerParams, backward: bool = True) -> int:
    lk = dict(
        winSize=(p.lk_window, p.lk_window),
        maxLevel=p.lk_levels,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
    )
    prev = pts = None
    tracked = 0
    for _, img in frames:
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if pts is not None and len(pts):
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, gray, pts, None, **lk)
            if backward:
                cv2.calcOpticalFlowPyrLK(gray, prev, nxt, None, **lk)
            tracked += int(st.sum())
        pts = cv2.goodFeaturesToTrack(
            gray, p.max_corners, p.quality_level, p.min_distance, blockSize=p.corner_block_size
        )
        prev = gray
    return tracked


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--patches", type=int, default=20000)
    ap.add_argument("--skip-search", action="store_true")
    args = ap.parse_args()
    data = shared_data_root()
    video = data / "video" / "driving" / "solidWhiteRight.mp4"
    if not video.exists():
        raise SystemExit(f"driving video not found at {video} (set LEARN2DRIVE_DATA)")
    rows = {}

    frames = list(iter_frames(video))
    p = TrackerParams()
    cv2.setNumThreads(1)  # one OpenCV thread each: on a shared machine, threads only thrash
    extract_patch_sets(frames[:5], p)  # warm-up
    best = {}
    runs = {
        "ours": lambda: extract_patch_sets(frames, p),
        "bare": lambda: bare_loop(frames, p),
        "bare_fwd": lambda: bare_loop(frames, p, backward=False),
    }
    for _ in range(args.repeat):  # alternate, keep the best wall and CPU time of each
        for name, fn in runs.items():
            w, c = time.perf_counter(), time.process_time()
            out = fn()
            w, c = time.perf_counter() - w, time.process_time() - c
            if name == "ours":
                sets = out
            bw, bc = best.get(name, (w, c))
            best[name] = (min(bw, w), min(bc, c))
    n = len(frames)
    rows["extraction"] = {
        "frames": n,
        "sets": sets.n_sets,
        "patches": int(len(sets.set_ids)),
        "ours_fps": n / best["ours"][0],
        "bare_fb_fps": n / best["bare"][0],
        "bare_forward_only_fps": n / best["bare_fwd"][0],
        "ratio_vs_bare_fb": best["bare"][0] / best["ours"][0],
        "ratio_vs_bare_forward_only": best["bare_fwd"][0] / best["ours"][0],
        "cpu_ratio_vs_bare_fb": best["bare"][1] / best["ours"][1],
        "cpu_ratio_vs_bare_forward_only": best["bare_fwd"][1] / best["ours"][1],
    }

    os.environ["NUMBA_NUM_THREADS"] = "1"
    rng = np.random.default_rng(0)
    src = frames[50][1]
    ys = rng.integers(0, src.shape[0] - 32, args.patches)
    xs = rng.integers(0, src.shape[1] - 32, args.patches)
    patches = np.stack([src[y : y + 32, x : x + 32] for y, x in zip(ys, xs)])
    hp = hog.HogParams()
    hog.describe_patches(patches[:10], hp)
    ours = best_of(lambda: hog.describe_patches(patches, hp), args.repeat)
    d = hp.descriptor()
    base = best_of(lambda: [d.compute(q) for q in patches], args.repeat)
    rows["hog_32x32"] = {
        "patches": args.patches,
        "ours_per_s": args.patches / ours,
        "cv2_loop_per_s": args.patches / base,
        "ratio": base / ours,
    }
    sift.describe_patches(patches[:10])
    ours = best_of(lambda: sift.describe_patches(patches), args.repeat)
    gray = [cv2.cvtColor(q, cv2.COLOR_BGR2GRAY) for q in patches]
    cv = cv2.SIFT_create()
    kp = [
        cv2.KeyPoint(16.0, 16.0, 2 * 1.6 * 2, 0.0)
    ]  # size = 2 * sigma (octave 0 layer 0: sigma 1.6 at 2x)
    base = best_of(lambda: [cv.compute(g, kp) for g in gray], args.repeat)
    rows["sift_32x32"] = {
        "patches": args.patches,
        "ours_per_s": args.patches / ours,
        "cv2_compute_loop_per_s": args.patches / base,
        "ratio": base / ours,
    }
    cv2.setNumThreads(-1)

    if not args.skip_search:
        cfg = ExperimentConfig(
            data_root=str(data), cache_dir=str(ROOT.parent / "out" / "features" / "cache")
        )
        sets = domain_patch_sets(cfg)
        _, optimise, _ = endoscopy_evaluation(cfg, sets["endoscopy"])
        od = objective_data(cfg, sets, optimise)["endoscopy"]
        spaces = {"hog": hog_space(cfg.hog_length), "sift": None}
        t = time.perf_counter()
        res = {f: search(f, od, space=spaces[f], passes=cfg.passes, n_jobs=2) for f in spaces}
        total = time.perf_counter() - t
        rows["search_endoscopy"] = {
            "seconds": total,
            "settings_scored": sum(len(r.history) for r in res.values()),
            "sets": int(od.patches.shape[0]),
            "per_set": int(od.patches.shape[1]),
            "target_seconds": 600,
            "within_target": total < 600,
        }

    e, h, s = rows["extraction"], rows["hog_32x32"], rows["sift_32x32"]
    print(f"{'measurement':44s} {'ours':>12s} {'baseline':>12s} {'ratio':>7s}")
    print(
        f"{'extraction frames/s (vs bare fwd+bwd LK)':44s} {e['ours_fps']:12.1f} "
        f"{e['bare_fb_fps']:12.1f} {e['ratio_vs_bare_fb']:7.2f}"
    )
    print(
        f"{'extraction frames/s (vs bare fwd-only LK)':44s} {e['ours_fps']:12.1f} "
        f"{e['bare_forward_only_fps']:12.1f} {e['ratio_vs_bare_forward_only']:7.2f}"
    )
    print(
        f"{'extraction CPU-time ratio (vs bare fwd+bwd)':44s} "
        f"{'':12s} {'':12s} {e['cpu_ratio_vs_bare_fb']:7.2f}"
    )
    print(
        f"{'HOG 32x32 descriptors/s, 1 core':44s} {h['ours_per_s']:12.0f} "
        f"{h['cv2_loop_per_s']:12.0f} {h['ratio']:7.2f}"
    )
    print(
        f"{'SIFT 32x32 descriptors/s, 1 core (vs cv2)':44s} {s['ours_per_s']:12.0f} "
        f"{s['cv2_compute_loop_per_s']:12.0f} {s['ratio']:7.2f}"
    )
    if "search_endoscopy" in rows:
        r = rows["search_endoscopy"]
        print(
            f"{'whole search, endoscopy, 2 workers (s)':44s} "
            f"{r['seconds']:12.1f} {'600 target':>12s}"
        )
    rows["machine"] = {
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "opencv": cv2.__version__,
        "load_average": os.getloadavg(),
    }
    out = ROOT / "results" / "features.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    print(f"-> {out}")


if __name__ == "__main__":
    main()
