"""``learn2drive run``'s speed against real time, and its per-message latency.

A bundle is learned (``learn``, not timed; or ``--bundle``) on one simulated desert drive, then a
different drive (IMU 100 Hz, pose 100 Hz, wheel speed, limits, ``--lasers`` roof lasers at 75 Hz)
is streamed through :class:`learn2drive.perception.run.Perception` in this process three ways:

1. messages only -- the log's messages merged in time order, nothing run (the loop's own cost);
2. perception    -- every message through ``Perception.step`` (speed, terrain, proactive);
3. perception + MCAP -- the same written to an annotated MCAP (what ``learn2drive run`` does).

For each: wall seconds, times faster than real time (log seconds / wall seconds), and for (2) the
p50 / p99 latency of a message per stream. Targets (issue 20): 20x real time, p99 under one sensor
period (10 ms IMU, 13 ms laser scan), on one core.

The camera part (:func:`camera_speed`, ``--camera``; BLAS and OpenCV held to one thread): windows
scored per second by the camera student window by window (``car_score``, OpenCV's SIFT per crop:
the baseline) and batched (``car_score_batched``), on the shared GTI test crops, for the student
``learn`` trains (K = 100) and the project's K = 1000 student, both fitted here on shared training
crops; then frames per second of :class:`learn2drive.camera.detect.CarDetector` on the shared KITTI
object frames with laser-proposed windows (the teacher's segments; its segmentation timed apart)
and with sliding windows on the frames resized to 1242 x 375. Targets: 2,000 windows/s, 10
frames/s (laser), 2 frames/s (sliding).
Usage: .venv/bin/python benchmarks/run.py [--miles 1] [--lasers 5] [--bundle B] [--quick];
``--quick`` (0.2 mile, 2 lasers at 1 degree) shows that it runs. Writes benchmarks/results/run.json.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

from learn2drive import outputs
from learn2drive.cli import main
from learn2drive.io.mcap_writer import write_mcap
from learn2drive.perception.annotate import write_annotated
from learn2drive.perception.run import Perception, messages
from learn2drive.sim import laser_set, simulate
from learn2drive.tables import format_table

RESULTS = Path(__file__).parent / "results" / "run.json"
#: The training drive: a stretch of the desert route with rough zones (seed 7: 45 % of 0.6 mi).
TRAIN_SEED, TRAIN_MILES = 7, 0.6


def learn_bundle(work: Path, lasers: int, resolution: float) -> Path:
    drive = simulate("desert", TRAIN_MILES, TRAIN_SEED, lasers=laser_set(lasers, resolution))
    log = write_mcap(drive, work / "train.mcap")
    bundle = work / "bundle"
    argv = ["learn", str(log), "--out", str(bundle), "--restarts", "1", "--sweeps", "2"]
    if main([*argv, "--parts", "speed", "terrain"]) != 0:
        raise SystemExit("learn failed")
    return bundle


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--miles", type=float, default=1.0, help="miles of the drive run on")
    ap.add_argument("--lasers", type=int, default=5, help="roof lasers at 75 Hz")
    ap.add_argument("--resolution", type=float, default=1.0, help="degrees between laser beams")
    ap.add_argument("--bundle", type=Path, default=None, help="a bundle (default: learn one)")
    ap.add_argument("--quick", action="store_true", help="0.2 mile, 2 lasers: shows it runs")
    ap.add_argument("--out", type=Path, default=RESULTS, help="results JSON")
    ap.add_argument("--camera", action="store_true", help="also time the camera part")
    ap.add_argument("--camera-only", action="store_true", help="only time the camera part")
    args = ap.parse_args(argv)
    camera = camera_speed() if args.camera or args.camera_only else None
    if args.camera_only:
        outputs.write_json(args.out.with_name("run_camera.json"), camera)
        print(f"wrote {args.out.with_name('run_camera.json')}")
        return 0
    miles, lasers = (0.2, 2) if args.quick else (args.miles, args.lasers)
    with tempfile.TemporaryDirectory(prefix="run-bench-") as tmp:
        work = Path(tmp)
        bundle = args.bundle or learn_bundle(work, lasers, args.resolution)
        drive = simulate("desert", miles, 8, lasers=laser_set(lasers, args.resolution))
        t0, t1 = drive.span
        log_s = t1 - t0
        perception = Perception.load(bundle)
        runs = {}
        perception.bind(drive)
        start = time.perf_counter()
        n = sum(1 for _ in messages(drive, perception.roles))
        runs["messages only"] = time.perf_counter() - start
        start = time.perf_counter()
        produced = sum(1 for _ in perception.run(drive))
        runs["perception"] = time.perf_counter() - start
        info = perception.summary()
        start = time.perf_counter()
        write_annotated(Perception.load(bundle).run(drive), work / "annotated.mcap")
        runs["perception + MCAP"] = time.perf_counter() - start
    rows = [
        {"how": how, "seconds": round(s, 2), "x real time": round(log_s / s, 1)}
        for how, s in runs.items()
    ]
    latency = [
        {
            "stream": s,
            "messages": v["messages"],
            "p50 ms": round(v["p50_ms"], 3),
            "p99 ms": round(v["p99_ms"], 3),
        }
        for s, v in sorted(info["latency"].items())
    ]
    print(
        f"{log_s:.1f} s simulated desert drive ({miles:g} mi, {lasers} lasers at "
        f"{args.resolution:g} deg): {n} messages in, {produced} outputs; skipped: "
        f"{info['skipped'] or 'none'}"
    )
    print(format_table(rows))
    print()
    print(format_table(latency))
    outputs.write_json(
        args.out,
        {
            "benchmark": "run",
            "miles": miles,
            "lasers": lasers,
            "resolution_deg": args.resolution,
            "quick": args.quick,
            "log_seconds": log_s,
            "messages": n,
            "outputs": produced,
            "rows": rows,
            "latency": latency,
            "skipped": info["skipped"],
            "camera": camera,
            "python": platform.python_version(),
            "machine": platform.machine(),
        },
    )
    print(f"wrote {args.out}")
    return 0


def _rate(fn, n: int) -> float:
    start = time.perf_counter()
    fn()
    return n / (time.perf_counter() - start)


def camera_speed(per_crop: int = 40, batched: int = 2000, frames: int = 3) -> dict:
    """Windows/s per crop and batched, frames/s with laser and sliding windows (one core)."""
    import cv2
    import numpy as np
    from threadpoolctl import threadpool_limits

    from learn2drive.camera.dataset import load_crops
    from learn2drive.camera.descriptors import read_gray
    from learn2drive.camera.detect import CarDetector, laser_proposals
    from learn2drive.camera.experiments import StudentConfig
    from learn2drive.io import open_drive, shared_data_root
    from learn2drive.perception.camera import STUDENT, camera_model, sensors_of

    root = shared_data_root()
    train = load_crops(root / "images/vehicles/train")
    pick = np.r_[np.flatnonzero(train.labels == 1)[:200], np.flatnonzero(train.labels == 0)[:200]]
    train = train.subset(pick)
    test = load_crops(root / "images/vehicles/test")
    windows = [read_gray(p) for p in test.paths[:batched]]
    students = {
        "learn's student (K = 100)": STUDENT,
        "K = 1000 student": StudentConfig(K=1000, codebook_descriptors=100_000),
    }
    kitti = open_drive(root / "lidar/kitti_object/data/object/training")
    sensors, _ = sensors_of(kitti)
    images = [np.asarray(kitti[sensors.images][i]) for i in range(frames)]
    big = [cv2.resize(im, (1242, 375), interpolation=cv2.INTER_LINEAR) for im in images]
    cams = [camera_model(kitti, sensors, i, im) for i, im in enumerate(images)]
    scans = [np.asarray(kitti[sensors.points][i].xyz) for i in range(frames)]
    rows, frame_rows = [], []
    cv2.setNumThreads(1)
    with threadpool_limits(1):
        for label, cfg in students.items():
            pipe = cfg.pipeline().fit([read_gray(p) for p in train.paths], train.labels)
            pipe.car_score_batched(windows[:10])  # compiles the numba kernels
            one = _rate(lambda: [pipe.car_score([w]) for w in windows[:per_crop]], per_crop)
            many = _rate(lambda: pipe.car_score_batched(windows), len(windows))
            rows.append(
                {
                    "student": label,
                    "per crop windows/s": round(one, 1),
                    "batched windows/s": round(many, 1),
                    "speed-up": round(many / one, 1),
                }
            )
            det = CarDetector(pipe)
            props = []
            seg = _rate(
                lambda: props.extend(laser_proposals(x, c) for x, c in zip(scans, cams)), frames
            )
            score = _rate(
                lambda: [
                    det.student.car_score_batched(_crops(im, b)) for im, b in zip(images, props)
                ],
                frames,
            )
            laser = _rate(
                lambda: [det.detect(im, xyz=x, camera=c) for im, x, c in zip(images, scans, cams)],
                frames,
            )
            n_slide = det.detect(big[0]).n_windows
            slide = _rate(lambda: [det.detect(im) for im in big], frames)
            frame_rows.append(
                {
                    "student": label,
                    "laser frames/s": round(laser, 2),
                    "laser: segmentation frames/s": round(seg, 2),
                    "laser: scoring frames/s": round(score, 2),
                    "laser windows/frame": round(sum(len(b) for b in props) / frames, 1),
                    "sliding frames/s": round(slide, 2),
                    "sliding windows/frame": n_slide,
                }
            )
    load = Path("/proc/loadavg").read_text().split()[:3]
    print(f"camera part, one core (load average {' '.join(load)}):")
    print(format_table(rows))
    print()
    print(format_table(frame_rows))
    return {"windows": rows, "frames": frame_rows, "load_average": load}


def _crops(image, boxes):
    from learn2drive.camera.descriptors import as_gray
    from learn2drive.camera.detect import crops_of

    return list(crops_of(as_gray(image), boxes))


if __name__ == "__main__":
    sys.exit(main_())
