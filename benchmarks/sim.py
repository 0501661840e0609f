"""Simulator benchmark: 10 miles of the mountain route with a 100 Hz IMU and a 75 Hz laser.

Cases, each in a fresh process (so that its peak memory is its own), after an untimed warm-up run:

1. ``mountain + laser``: ``simulate("mountain", 10, seed)`` with the preset's one roof laser (181
   beams, 75 Hz) and the human driver. Targets: at least 20x faster than real time on one core (CPU
   time), peak resident memory under 2 GB.
2. ``mountain, no laser``: the same drive with ``lasers=0`` (what a speed-planner sweep runs).
3. ``closed loop``: 2 miles with a Python callable commanding the speed every 10 ms.
4. ``ray caster``: the simulator's caster (Illinois on the smooth surface, feature band marched)
   against the direct way (uniform 2 cm steps along the whole ray, then bisection) on the same beams
   of the first 4 s of driving (300 scans), in the same run; both numba. Reports ns per beam and the
   largest range difference.

The baseline of cases 1-3 is the clock itself: the real-time factor is seconds driven per CPU
second. Prints a table and writes benchmarks/results/sim.json.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import resource
import time
from pathlib import Path

import numpy as np
from numba import njit

from learn2drive.io import MILE
from learn2drive.sim import kernels as kn

RESULTS = Path(__file__).resolve().parent / "results" / "sim.json"


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _case_simulate(queue, miles, seed, lasers, driver):
    from learn2drive.sim import simulate

    simulate("mountain", 0.02, seed, lasers=lasers)  # warm: load the numba cache
    fn = (lambda state: state.speed_limit * 0.9) if driver == "callable" else driver
    rss0 = _peak_rss_mb()
    wall, cpu = time.perf_counter(), time.process_time()
    drive = simulate("mountain", miles, seed, lasers=lasers, driver=fn)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    t0, t1 = drive.span
    points = sum(s.meta.get("points", 0) for s in drive.of_kind("points").values())
    queue.put(
        {
            "miles": miles,
            "driven_s": t1 - t0,
            "cpu_s": cpu,
            "wall_s": wall,
            "rtf_cpu": (t1 - t0) / cpu,
            "rtf_wall": (t1 - t0) / wall,
            "peak_rss_mb": _peak_rss_mb(),
            "rss_before_mb": rss0,
            "imu_samples": len(drive["imu"]),
            "scans": sum(len(s) for s in drive.of_kind("points").values()),
            "points": int(points),
        }
    )


@njit(cache=False)  # it calls the simulator's kernels: never a stale cache
def _march(o, dvec, tmax, hint, cl, tile, stretches, items, params, step):
    """The direct ray cast: uniform steps from the origin, first sign change bisected."""
    prev = 0.0
    t = 0.0
    while t < tmax:
        t = min(t + step, tmax)
        s, d, hint = kn.to_sd(o[0] + t * dvec[0], o[1] + t * dvec[1], hint, cl)
        f = o[2] + t * dvec[2] - kn.height(s, d, cl, tile, stretches, items, params)
        if f <= 0.0:
            a, b = prev, t
            for _ in range(14):
                m = 0.5 * (a + b)
                s, d, hint = kn.to_sd(o[0] + m * dvec[0], o[1] + m * dvec[1], hint, cl)
                if o[2] + m * dvec[2] - kn.height(s, d, cl, tile, stretches, items, params) > 0:
                    a = m
                else:
                    b = m
            return 0.5 * (a + b), hint
        prev = t
    return -1.0, hint


def _case_caster(queue, seconds, seed):
    from learn2drive.sim import LaserConfig, PoseErrorConfig, simulate

    drive = simulate("mountain", 0.5, seed, lasers=0, pose_error=PoseErrorConfig.none())
    truth = drive.meta["truth"]
    # start where the car is under way, just before a rough stretch if there is one
    under_way = truth.speed > 5.0
    rough = np.flatnonzero(under_way & (truth.wheel_labels.max(axis=1) > 0))
    k0 = max(int(rough[0]) - 200, 0) if len(rough) else int(np.flatnonzero(under_way)[0])
    cl, tile, stretches, items, bound, params = truth.route.arrays
    laser = LaserConfig()
    mount = laser.mount_matrix()
    dirs = laser.directions() @ mount[:3, :3].T
    k1 = min(k0 + int(seconds * 100), len(truth.t))
    idx = np.arange(k0, k1, 100 / laser.rate_hz).astype(int)
    rays = []
    for k in idx:
        rot = np.empty((3, 3))
        kn._rot(*truth.rpy[k], rot)
        o = truth.position[k] + rot @ mount[:3, 3]
        hint = kn.seg_index(truth.distance[k], params, len(cl))
        rays += [(o, rot @ d, hint) for d in dirs]
    origins = np.array([r[0] for r in rays])
    dvecs = np.array([r[1] for r in rays])
    hints = np.array([r[2] for r in rays], dtype=np.int64)

    def run(kind, n=len(rays)):
        out = np.empty(n)
        cpu = time.process_time()
        _cast_all(
            kind,
            origins[:n],
            dvecs[:n],
            hints[:n],
            laser.max_range_m,
            cl,
            tile,
            stretches,
            items,
            bound,
            params,
            out,
        )
        return out, time.process_time() - cpu

    run(0, 10), run(1, 10)  # compile / warm
    ours, t_ours = run(0)
    direct, t_direct = run(1)
    both = (ours > 0) & (direct > 0)
    hit = origins[ours > 0] + ours[ours > 0, None] * dvecs[ours > 0]
    on_surface = np.abs(hit[:, 2] - truth.route.height(hit[:, 0], hit[:, 1]))
    queue.put(
        {
            "beams": len(rays),
            "ns_per_beam": 1e9 * t_ours / len(rays),
            "direct_ns_per_beam": 1e9 * t_direct / len(rays),
            "speedup": t_direct / t_ours,
            "same_hit_fraction": float(np.mean((ours > 0) == (direct > 0))),
            "within_1cm_fraction": float(np.mean(np.abs(ours[both] - direct[both]) < 0.01)),
            "max_height_residual_m": float(on_surface.max()),
        }
    )


@njit(cache=False)  # it calls the simulator's kernels: never a stale cache
def _cast_all(kind, origins, dvecs, hints, tmax, cl, tile, stretches, items, bound, params, out):
    for i in range(origins.shape[0]):
        if kind == 0:
            out[i], _ = kn.raycast(
                origins[i],
                dvecs[i],
                tmax,
                hints[i],
                hints[i],
                cl,
                tile,
                stretches,
                items,
                bound,
                params,
                np.zeros(2),
                np.zeros(2),
                0.0,
                np.empty(0, np.int64),
                1.0,
            )
        else:
            out[i], _ = _march(
                origins[i], dvecs[i], tmax, hints[i], cl, tile, stretches, items, params, 0.02
            )


def _in_process(target, *args):
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(queue, *args))
    proc.start()
    result = queue.get()
    proc.join()
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--miles", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--caster-seconds",
        type=float,
        default=4.0,
        help="driving time whose beams the casters compare",
    )
    args = ap.parse_args()

    rows = {
        "mountain + laser": _in_process(_case_simulate, args.miles, args.seed, 1, "human"),
        "mountain, no laser": _in_process(_case_simulate, args.miles, args.seed, 0, "human"),
        "closed loop (callable)": _in_process(
            _case_simulate, min(args.miles, 2.0), args.seed, 0, "callable"
        ),
    }
    caster = _in_process(_case_caster, args.caster_seconds, args.seed)

    print(
        f"{'case':24s} {'miles':>6s} {'driven s':>9s} {'cpu s':>8s} {'wall s':>8s} "
        f"{'x real (cpu)':>13s} {'x real (wall)':>14s} {'peak MB':>8s} {'points':>11s}"
    )
    for name, r in rows.items():
        print(
            f"{name:24s} {r['miles']:6.1f} {r['driven_s']:9.0f} "
            f"{r['cpu_s']:8.1f} {r['wall_s']:8.1f} {r['rtf_cpu']:13.1f} "
            f"{r['rtf_wall']:14.1f} {r['peak_rss_mb']:8.0f} {r['points']:11,d}"
        )
    print(
        f"\nray caster on {caster['beams']:,d} beams: "
        f"{caster['ns_per_beam']:.0f} ns/beam vs direct 2 cm march "
        f"{caster['direct_ns_per_beam']:.0f} ns/beam ({caster['speedup']:.1f}x); same hit/miss on "
        f"{100 * caster['same_hit_fraction']:.2f} % of beams, same range within 1 cm on "
        f"{100 * caster['within_1cm_fraction']:.2f} %; every hit "
        f"within {caster['max_height_residual_m'] * 1000:.1f} mm "
        "of the true surface (the rest: grazing rays where "
        "the two pick different crossings of the texture)"
    )
    main_case = rows["mountain + laser"]
    ok = main_case["rtf_cpu"] >= 20 and main_case["peak_rss_mb"] < 2048
    print(f"\ntarget (>= 20x real time on one core, < 2 GB): {'met' if ok else 'NOT met'}")
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "benchmark": "sim",
                "route": "mountain",
                "seed": args.seed,
                "route_m": args.miles * MILE,
                "cases": rows,
                "ray_caster": caster,
                "target_met": ok,
                "machine": {
                    "python": platform.python_version(),
                    "cpus": os.cpu_count(),
                    "load_avg": os.getloadavg(),
                },
            },
            indent=2,
        )
    )
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
