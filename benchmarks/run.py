"""``learn2drive run``'s speed against real time, and its per-message latency.

A bundle is learned (``learn``, not timed; or ``--bundle``) on one simulated desert drive, then a
different drive (IMU 100 Hz, pose 100 Hz, wheel speed, limits, ``--lasers`` roof lasers at 75 Hz)
is streamed through :class:`learn2drive.perception.run.Perception` in this process four ways:

1. messages only -- the log's messages merged in time order, nothing run (the loop's own cost);
2. perception    -- every message through ``Perception.step`` (speed, terrain, proactive);
3. perception + MCAP -- the same written to an annotated MCAP (what ``learn2drive run`` does);
4. baseline      -- the previous terrain path (:class:`PerScanRescoring`: every scan rescores
   every event ahead, cut relative to the car), on the first ``--baseline-seconds`` of the drive.

For each: wall and CPU seconds and times faster than real time (log seconds / those seconds), and
for (2) the p50 / p99 latency of a message per stream, wall clock (what ``Perception`` reports on
its diagnostic topic) and CPU time of the thread (what a loaded machine does not inflate). Targets
(issue 20): 20x real time, p99 under one sensor period (10 ms IMU, 13 ms laser scan), on one core.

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
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from learn2drive import outputs
from learn2drive.cli import main
from learn2drive.io.mcap_writer import write_mcap
from learn2drive.perception.annotate import write_annotated
from learn2drive.perception.run import Output, Perception, messages
from learn2drive.sim import laser_set, simulate
from learn2drive.speed.model import planner_step
from learn2drive.tables import format_table
from learn2drive.terrain.dataset import TerrainDataset

RESULTS = Path(__file__).parent / "results" / "run.json"
#: The training drive: the one tests/perception/test_sim_logs.py learns both parts from (1.2 mi of
#: the desert route, seed 11, two lasers; 0.6 mi of seed 7 holds no rugged event in its held-out
#: stretch, so no terrain part). The classifier does not depend on how many lasers the run has.
TRAIN_SEED, TRAIN_MILES, TRAIN_LASERS = 11, 1.2, 2


class PerScanRescoring(Perception):
    """The terrain path before events sat at fixed route positions (commit 263c8e0): every scan
    cuts the points of the last 5 s on the wheels' tracks into events relative to the rear axle and
    scores every event ahead again, so a scan costs all the points ahead."""

    memory_s = 5.0

    def _terrain_setup(self) -> None:
        super()._terrain_setup()
        self._pts = np.zeros((0, 6))
        self._pts_laser = np.zeros(0, np.int16)

    def _frame(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Along-track and leftward coordinates of ``xy`` (N, 2) from the rear axle, heading yaw."""
        _, pos, rpy = self._pose
        c, s = math.cos(rpy[2]), math.sin(rpy[2])
        dx, dy = xy[:, 0] - pos[0], xy[:, 1] - pos[1]
        return dx * c + dy * s, -dx * s + dy * c

    def _scan(self, stream: str, t: float, cloud) -> list[Output]:
        if "terrain" in self.skipped:
            return []
        xyz = np.asarray(cloud.xyz, dtype=np.float64).reshape(-1, 3)
        tau = np.broadcast_to(np.asarray(cloud.t, dtype=np.float64), (len(xyz),))
        good = np.isfinite(xyz).all(axis=1) & np.isfinite(tau)
        if not good.all():
            self.nan_points += int((~good).sum())
            if not good.any():
                self.nan_skipped[stream] = self.nan_skipped.get(stream, 0) + 1
                return []
            xyz, tau = xyz[good], tau[good]
        if self._pose is None:
            return []
        st = self.settings
        along, left = self._frame(xyz[:, :2])
        corridor = (np.abs(np.abs(left) - self._half) <= self._radius + 1.0) & (along > 0)
        new = np.column_stack([xyz, tau, np.broadcast_to(self._rates, (len(xyz), 2))])[corridor]
        laser = np.full(len(new), self.roles.lasers.index(stream), np.int16)
        pts = np.concatenate([self._pts, new])
        lid = np.concatenate([self._pts_laser, laser])
        a_all, l_all = self._frame(pts[:, :2])
        keep = (pts[:, 3] > t - self.memory_s) & (a_all > -self._radius)
        self._pts, self._pts_laser = pts[keep], lid[keep]
        a_all, l_all = a_all[keep], l_all[keep]
        scores, event_of, data = self._score(a_all, l_all)
        # this scan's points ahead, each with the score of the event it lies in
        ahead = along > 0
        a_s, l_s = along[ahead], left[ahead]
        k_s = np.floor(a_s / self._event).astype(np.int64)
        on = (np.abs(l_s - self._half) <= self._radius) | (np.abs(l_s + self._half) <= self._radius)
        rough = np.full(len(a_s), np.nan, np.float32)
        idx = np.where(on & (k_s < len(event_of)), k_s, -1)
        hit = idx >= 0
        ev = event_of[idx[hit]]
        scored = np.flatnonzero(hit)[ev >= 0]
        rough[scored] = scores[ev[ev >= 0]].astype(np.float32)
        out = [
            Output(
                t,
                "/perception/terrain/scan",
                {
                    "xyz": xyz[ahead].astype(np.float32),
                    "roughness": rough,
                    "laser": stream,
                    "scores": scores,
                    "events": data,
                },
            )
        ]
        self._update_cells(a_all, l_all, scores, event_of)
        self._update_cap(scores, event_of)
        if self._next_grid is None or t >= self._next_grid:
            self._next_grid = t + st.grid_period_s
            out.append(Output(t, "/perception/terrain/grid", self._grid()))
        return out

    def _score(self, along, left):
        """Score the events ahead: ``(scores, event_of, dataset)``, ``event_of[k]`` the row in
        ``scores`` of the k-th event ahead (-1 when a patch has under 2 points)."""
        n_events = int(math.ceil(self.settings.horizon_m / self._event))
        k = np.floor(along / self._event).astype(np.int64)
        inside = (k >= 0) & (k < n_events)
        wheel_l = inside & (np.abs(left - self._half) <= self._radius)
        wheel_r = inside & (np.abs(left + self._half) <= self._radius)
        # patch p = 2 k + wheel (0 left, 1 right); points of a patch in time order
        patch = np.concatenate([2 * k[wheel_l], 2 * k[wheel_r] + 1])
        rows = np.concatenate([np.flatnonzero(wheel_l), np.flatnonzero(wheel_r)])
        sizes = np.bincount(patch, minlength=2 * n_events).reshape(n_events, 2)
        ok = (sizes >= 2).all(axis=1)
        event_of = np.where(ok, np.cumsum(ok) - 1, -1)
        sel = ok[patch // 2]
        patch, rows = patch[sel], rows[sel]
        order = np.lexsort((self._pts[rows, 3], patch))
        patch, rows = patch[order], rows[order]
        # the newest max_patch_points of each patch (a slow car piles up points on one patch)
        end = np.r_[np.flatnonzero(np.diff(patch)), len(patch) - 1] if len(patch) else patch
        from_end = np.repeat(end, np.diff(np.r_[-1, end])) - np.arange(len(patch))
        newest = from_end < self.settings.max_patch_points
        patch, rows = patch[newest], rows[newest]
        n_ok = int(ok.sum())
        if not n_ok:
            return np.zeros(0), event_of, None
        new_patch = 2 * event_of[patch // 2] + patch % 2
        counts = np.bincount(new_patch, minlength=2 * n_ok)
        pose_t, pos, _ = self._pose
        data = TerrainDataset(
            points=self._pts[rows],
            offsets=np.r_[0, np.cumsum(counts)],
            laser=self._pts_laser[rows],
            t=np.full(n_ok, pose_t),
            shock=np.zeros(n_ok),
            speed=np.full(n_ok, self._speed),
            ruggedness=np.zeros(n_ok),
            distance=self._event * np.flatnonzero(ok),
            position=np.broadcast_to(pos[:2], (n_ok, 2)),
            meta={"source": "run"},
        )
        return self._clf.decision_function(data), event_of, data

    def _update_cells(self, along, left, scores, event_of) -> None:
        if not len(scores):
            return
        res = self.settings.grid_resolution_m
        k = np.floor(along / self._event).astype(np.int64)
        on = (np.abs(np.abs(left) - self._half) <= self._radius) & (k >= 0) & (k < len(event_of))
        e = np.where(on, event_of[np.where(on, k, 0)], -1)
        use = e >= 0
        cells = np.floor(self._pts[use, :2] / res).astype(np.int64)
        for (cx, cy), v in zip(cells.tolist(), scores[e[use]].tolist()):
            self._cells[(cx, cy)] = v

    def _update_cap(self, scores, event_of) -> None:
        """The speed cap now: arrive at every event predicted rugged at the planner's speed
        there."""
        if "proactive" in self.skipped:
            return
        ahead = np.flatnonzero(event_of >= 0)
        rugged = ahead[scores[event_of[ahead]] > self._mu] if len(ahead) else ahead
        if not len(rugged):
            self._cap = math.inf
            return
        p, (alpha, beta) = self._planner, self._pair
        lim = self.limit_now()
        v_lim = lim if math.isfinite(lim) else 100.0
        felt = self._predicted_ruggedness * v_lim
        target = planner_step(math.inf, felt, v_lim, lim, 0.0, alpha, beta, p.floor, 0.0, False)
        d = np.maximum(rugged * self._event - self._radius, 0.0)
        self._cap = float(np.min(np.sqrt(target * target + 2.0 * self._decel * d)))


def learn_bundle(work: Path) -> Path:
    drive = simulate("desert", TRAIN_MILES, TRAIN_SEED, lasers=laser_set(TRAIN_LASERS, 1.0))
    log = write_mcap(drive, work / "train.mcap")
    bundle = work / "bundle"
    argv = ["learn", str(log), "--out", str(bundle), "--restarts", "1", "--sweeps", "2"]
    if main([*argv, "--parts", "speed", "terrain"]) != 0:
        raise SystemExit("learn failed")
    return bundle


def timed_steps(perception: Perception, drive) -> tuple[int, dict[str, list[float]]]:
    """Step every message of ``drive``; outputs produced and each message's thread CPU time."""
    perception.bind(drive)
    cpu: dict[str, list[float]] = {}
    produced = 0
    for t, stream, msg in messages(drive, perception.roles):
        c0 = time.thread_time()
        produced += len(perception.step(stream, t, msg))
        cpu.setdefault(stream, []).append(time.thread_time() - c0)
    return produced, cpu


def clocked(run) -> tuple[float, float, object]:
    """Wall and CPU seconds of ``run()``, and what it returned."""
    w0, c0 = time.perf_counter(), time.process_time()
    value = run()
    return time.perf_counter() - w0, time.process_time() - c0, value


def main_(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--miles", type=float, default=1.0, help="miles of the drive run on")
    ap.add_argument("--lasers", type=int, default=5, help="roof lasers at 75 Hz")
    ap.add_argument("--resolution", type=float, default=1.0, help="degrees between laser beams")
    ap.add_argument("--bundle", type=Path, default=None, help="a bundle (default: learn one)")
    ap.add_argument(
        "--baseline-seconds", type=float, default=10.0, help="log seconds the baseline runs on"
    )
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
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="run-bench-") as tmp:
        work = Path(tmp)
        bundle = args.bundle or learn_bundle(work)
        drive = simulate("desert", miles, 8, lasers=laser_set(lasers, args.resolution))
        t0, t1 = drive.span
        log_s = t1 - t0
        perception = Perception.load(bundle)
        perception.bind(drive)
        list(perception.run(drive.slice(None, t0 + 2.0)))  # compiled kernels loaded, not timed
        runs = {}
        runs["messages only"] = clocked(
            lambda: sum(1 for _ in messages(drive, perception.roles))
        ) + (log_s,)
        runs["perception"] = clocked(lambda: sum(1 for _ in perception.run(drive))) + (log_s,)
        info = perception.summary()
        n, produced = runs["messages only"][2], runs["perception"][2]
        runs["perception + MCAP"] = clocked(
            lambda: write_annotated(Perception.load(bundle).run(drive), work / "annotated.mcap")
        ) + (log_s,)
        _, cpu = timed_steps(Perception.load(bundle), drive)
        short = drive.slice(None, t0 + args.baseline_seconds)
        old = PerScanRescoring(perception.bundle)
        runs[f"baseline: per-scan rescoring, first {args.baseline_seconds:g} s"] = clocked(
            lambda: sum(1 for _ in old.run(short))
        ) + (min(args.baseline_seconds, log_s),)
    load_after = os.getloadavg()
    rows = [
        {
            "how": how,
            "wall s": round(wall, 2),
            "CPU s": round(cpu_s, 2),
            "x real time (wall)": round(span / wall, 1),
            "x real time (CPU)": round(span / cpu_s, 1),
        }
        for how, (wall, cpu_s, _, span) in runs.items()
    ]
    latency = [
        {
            "stream": s,
            "messages": v["messages"],
            "p50 ms": round(v["p50_ms"], 3),
            "p99 ms": round(v["p99_ms"], 3),
            "CPU p50 ms": round(float(np.percentile(cpu[s], 50)) * 1e3, 3),
            "CPU p99 ms": round(float(np.percentile(cpu[s], 99)) * 1e3, 3),
            "CPU max ms": round(max(cpu[s]) * 1e3, 3),
        }
        for s, v in sorted(info["latency"].items())
    ]
    print(
        f"{log_s:.1f} s simulated desert drive ({miles:g} mi, {lasers} lasers at "
        f"{args.resolution:g} deg): {n} messages in, {produced} outputs; skipped: "
        f"{info['skipped'] or 'none'}; load average {load_before[0]:.1f} before, "
        f"{load_after[0]:.1f} after"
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
            "load_average": {"before": load_before, "after": load_after},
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
        segmentation = _segmentation_rates(scans, cams)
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
    print()
    print(format_table([segmentation]))
    return {
        "windows": rows,
        "frames": frame_rows,
        "segmentation": segmentation,
        "load_average": load,
    }


def _segmentation_rates(scans, cams) -> dict:
    """The laser teacher's frames/s with its compiled DBSCAN and, as the baseline in the same run,
    with scikit-learn's ``DBSCAN`` in its place (the same labels, so the same proposals)."""
    from unittest import mock

    from sklearn.cluster import DBSCAN

    from learn2drive.camera import teacher
    from learn2drive.camera.detect import laser_proposals

    def sklearn_labels(xyz, eps, min_points):
        return DBSCAN(eps=eps, min_samples=min_points).fit_predict(xyz)

    def run():
        return [laser_proposals(x, c) for x, c in zip(scans, cams)]

    ours = run()  # compiles the kernel
    rate = _rate(run, len(scans))
    with mock.patch.object(teacher, "dbscan_labels", sklearn_labels):
        theirs = run()
        base = _rate(run, len(scans))
    return {
        "teacher segmentation frames/s": round(rate, 2),
        "with scikit-learn DBSCAN (baseline)": round(base, 2),
        "speed-up": round(rate / base, 2),
        "same proposals": all(np.array_equal(a, b) for a, b in zip(ours, theirs)),
    }


def _crops(image, boxes):
    from learn2drive.camera.descriptors import as_gray
    from learn2drive.camera.detect import crops_of

    return list(crops_of(as_gray(image), boxes))


if __name__ == "__main__":
    sys.exit(main_())
