"""Camera student benchmarks (thesis ch. 5) on the real crops under
$LEARN2DRIVE_DATA/images/vehicles.

1. encode   -- descriptors encoded per second, triangle coding, K = 1000, one core (BLAS distances +
               one fused numba pass), against a plain scipy cdist + numpy + np.add.at baseline.
2. codebook -- MiniBatchKMeans codebook of K = 1000 on 1 million descriptors, against full-batch
               k-means (sklearn KMeans, Lloyd) on 100,000 of them; inertia on the same held-out
               sample.
3. train    -- fit time, peak memory (VmHWM growth) and test accuracy per classifier at several
               training sizes up to all training crops, against the exact kernel SVMs (histogram
               intersection; scikit-learn's own poly SVC for the cubic) where they can run.
4. end_to_end -- the best configuration trained from the image files (no descriptor cache) on
               2 cores: extraction, codebook, coding, classifier; the target is 225 s (1 % of the
               thesis's 22,528 s cubic SVM on 20,000 examples).
5. mirror   -- accuracy per test folder (viewpoint) of the best configuration with and without its
               mirrored training crops, on a subset (every 4th training crop, every 2nd test crop of
               each source folder, linked into a temporary folder): does the mirror help side views?

Usage: .venv/bin/python benchmarks/camera.py [--quick] [--skip end_to_end,...] [--config D_cost]

``--config D_cost`` times issue 23's round-3 candidate (camera_viewpoints.COST_CANDIDATES, not
adopted) instead of ``best`` in the encode and end_to_end sections (results ``encode_D_cost``,
``end_to_end_D_cost``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from learn2drive.camera.classifiers import make_classifier
from learn2drive.camera.codebook import Codebook
from learn2drive.camera.coding import CodebookView, PyramidCoder, pyramid_cells
from learn2drive.camera.descriptors import FeatureSet
from learn2drive.camera.experiments import (
    PRESETS,
    Score,
    balanced_subset,
    data_folders,
    encode,
    load_split,
)
from learn2drive.io import shared_data_root

RESULTS = Path(__file__).parent / "results" / "camera.json"


def _status_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def measure(fn, cpu: dict | None = None):
    """(result, wall seconds, peak memory growth in MB) of ``fn()``: the kernel's peak-RSS mark is
    reset first (Linux /proc/self/clear_refs), so allocations inside C libraries (libsvm) count too.
    CPU seconds (all threads of this process) go into ``cpu["s"]`` when given: on a machine shared
    with other jobs, wall time overstates what the work costs, CPU time does not."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass
    before = _status_kb("VmRSS")
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    dt = time.perf_counter() - t
    if cpu is not None:
        cpu["s"] = time.process_time() - c
    return out, dt, max(0, _status_kb("VmHWM") - before) / 1024


def baseline_triangle(feats: FeatureSet, centres: np.ndarray) -> np.ndarray:
    """The textbook version: scipy cdist, numpy triangle coding, np.add.at pooling."""
    from scipy.spatial.distance import cdist

    d = feats.float_descriptors()
    cells = pyramid_cells(feats.xy, feats.image_index, (1, 2))
    out = np.zeros((len(feats) * 5, len(centres)))
    C = cdist(d, centres)
    z = np.maximum(0.0, C.mean(axis=1, keepdims=True) - C)
    for level in range(cells.shape[1]):
        np.add.at(out, cells[:, level], z)
    s = out.sum(axis=1, keepdims=True)
    return np.divide(out, s, out=np.zeros_like(out), where=s > 0).reshape(len(feats), -1)


def bench_encode(
    train_feats: FeatureSet, n_images: int, best_coder=None, best_mirror: bool = False
) -> dict:
    """Triangle coding and pooling rate on one core; ``best_coder`` (the best preset's coding
    step, e.g. the mirror-symmetric one, which codes every descriptor twice, or once with a
    mirror-closed codebook: ``best_mirror``, as the preset's) is timed on the same descriptors as
    well, its rate counted per window descriptor."""
    feats = train_feats.subset(np.arange(min(n_images, len(train_feats))))

    def centres_of(mirror: bool) -> np.ndarray:
        book = Codebook(n_clusters=1000, max_descriptors=50_000, max_iter=3, mirror=mirror)
        return book.fit(feats).cluster_centers_

    centres = centres_of(False)
    view = CodebookView(feats, centres)
    best_view = CodebookView(feats, centres_of(True)) if best_mirror else view
    coder = PyramidCoder(coding="triangle")
    small = feats.subset(np.arange(min(100, len(feats))))
    with threadpool_limits(1):
        coder.transform(CodebookView(small, centres))  # compile / warm up
        c_ours, c_base = {}, {}
        ours, t_ours, _ = measure(lambda: coder.transform(view), c_ours)
        base, t_base, _ = measure(lambda: baseline_triangle(small, centres), c_base)
        if best_coder is not None:
            c_best = {}
            best_coder.transform(CodebookView(small, best_view.centers))  # warm up
            _, t_best, _ = measure(lambda: best_coder.transform(best_view), c_best)
    agree = float(np.abs(coder.transform(CodebookView(small, centres)) - base).max())
    n, nb = len(feats.descriptors), len(small.descriptors)
    return {
        "descriptors": n,
        "ours_s": t_ours,
        "ours_cpu_s": c_ours["s"],
        "ours_per_s": n / t_ours,
        "ours_per_cpu_s": n / c_ours["s"],
        "baseline_descriptors": nb,
        "baseline_s": t_base,
        "baseline_cpu_s": c_base["s"],
        "baseline_per_s": nb / t_base,
        "baseline_per_cpu_s": nb / c_base["s"],
        "speedup": (n / c_ours["s"]) / (nb / c_base["s"]),
        "max_abs_difference": agree,
        "target_per_s": 100_000,
        **(
            {}
            if best_coder is None
            else {
                "best_coder": type(best_coder).__name__,
                "best_mirror_closed_codebook": best_mirror,
                "best_s": t_best,
                "best_cpu_s": c_best["s"],
                "best_per_s": n / t_best,
                "best_per_cpu_s": n / c_best["s"],
            }
        ),
    }


def bench_codebook(train_feats: FeatureSet, n: int) -> dict:
    from sklearn.cluster import KMeans

    rng = np.random.default_rng(0)
    n = min(n, len(train_feats.descriptors))
    rows = rng.choice(len(train_feats.descriptors), n + 100_000, replace=False)
    fit_rows, held = np.sort(rows[:n]), np.sort(rows[n:])

    def one(r):
        return FeatureSet(
            train_feats.descriptors[r],
            train_feats.xy[r],
            train_feats.scale[r],  # noqa: E731
            np.array([0, len(r)]),
            train_feats.kind,
        )

    big, held_out = one(fit_rows), one(held).float_descriptors()
    c_ours, c_base = {}, {}
    book, t_ours, mem = measure(
        lambda: Codebook(n_clusters=1000, max_descriptors=None).fit(big), c_ours
    )
    sub = (
        one(fit_rows[:100_000]).float_descriptors().astype(np.float64)
    )  # float32 k-means++ is very slow
    km, t_base, _ = measure(
        lambda: KMeans(n_clusters=1000, n_init=1, max_iter=10, random_state=0).fit(sub), c_base
    )

    def inertia(c):
        d2 = (
            np.einsum("ij,ij->i", held_out, held_out)[:, None]
            - 2 * held_out @ c.T
            + np.einsum("ij,ij->i", c, c)
        )
        return float(np.maximum(d2.min(axis=1), 0).mean())

    return {
        "descriptors": n,
        "K": 1000,
        "ours_s": t_ours,
        "ours_cpu_s": c_ours["s"],
        "baseline_cpu_s": c_base["s"],
        "ours_peak_mb": mem,
        "ours_heldout_inertia": inertia(book.cluster_centers_),
        "baseline": "KMeans Lloyd, 100,000 descriptors, 10 iterations",
        "baseline_s": t_base,
        "baseline_heldout_inertia": inertia(km.cluster_centers_.astype(np.float32)),
    }


#: Classifiers of the training table and the largest training set each is run at (the exact kernel
#: SVMs' kernels grow as n^2: at 11,034 the exact intersection SVM would take ~10 min and libsvm's
#: own poly SVC longer, so those cells are recorded as skipped, with the reason, rather than left
#: out).
TRAIN_CLASSIFIERS = {
    "hik_exact": 4000,
    "hik_map": None,
    "cubic_libsvm": 4000,
    "cubic": None,
    "linear": None,
    "forest": None,
    "knn": None,
}


def bench_train(Xtr, ytr, Xte, yte, sizes) -> list[dict]:
    rows = []
    for n in sizes:
        idx = balanced_subset(ytr, n) if 2 * n < len(ytr) else np.arange(len(ytr))
        for name, largest in TRAIN_CLASSIFIERS.items():
            if largest is not None and len(idx) > largest:
                rows.append(
                    {
                        "classifier": name,
                        "n_train": int(len(idx)),
                        "skipped": "exact kernel SVM run only up "
                        f"to {largest} examples (O(n^2) kernel)",
                    }
                )
                print(
                    f"  {name:12s} n={len(idx):6d} skipped (exact kernel, run up to {largest})",
                    flush=True,
                )
                continue
            clf = make_classifier(name)
            cpu = {}
            _, t, mem = measure(lambda: clf.fit(Xtr[idx], ytr[idx]), cpu)
            tp = time.perf_counter()
            score = Score.of(yte, clf.predict(Xte))
            tp = time.perf_counter() - tp
            rows.append(
                {
                    "classifier": name,
                    "n_train": int(len(idx)),
                    "fit_s": t,
                    "fit_cpu_s": cpu["s"],
                    "peak_mb": mem,
                    "predict_s": tp,
                    "mean_acc": score.mean,
                    "car": score.car,
                    "noncar": score.noncar,
                }
            )
            print(
                f"  {name:12s} n={len(idx):6d} fit {t:8.1f} s (cpu {cpu['s']:8.1f} s)  "
                f"peak {mem:8.0f} MB  predict {tp:6.1f} s  mean {100 * score.mean:.2f} %",
                flush=True,
            )
    return rows


def bench_end_to_end(train_dir, test_dir, cfg) -> dict:
    """The best configuration from the PNG files, no cache: 2 extraction processes (joblib),
    mirrored crops by permuting the SIFT bins, codebook, coding, classifier. Wall time is the
    measure (the extraction workers' CPU is not this process's); peak memory is this process's
    VmHWM."""
    times = {}
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass
    t0, c0 = time.perf_counter(), time.process_time()
    train = load_split(
        train_dir, cfg, mirror=cfg.mirror, reframe=cfg.reframe, use_cache=False
    )  # as the report trains it, uncached
    feats, labels = train.features, train.labels
    del train
    times["descriptors_s"] = time.perf_counter() - t0
    t = time.perf_counter()
    book = cfg.codebook().fit(feats)
    times["codebook_s"] = time.perf_counter() - t
    t = time.perf_counter()
    coder = cfg.coder()
    X = coder.transform(book.transform(feats))
    times["coding_s"] = time.perf_counter() - t
    del feats  # only the vectors are needed from here on (0.7 GB of descriptors off the SVM's peak)
    clf = cfg.pipeline().named_steps["classifier"]
    _, times["classifier_s"], mem = measure(lambda: clf.fit(X, labels))
    times["total_s"] = time.perf_counter() - t0
    times["main_process_cpu_s"] = time.process_time() - c0
    peak = _status_kb("VmHWM") / 1024
    test = load_split(test_dir, cfg)
    pred = clf.predict(coder.transform(book.transform(test.features)))
    score = Score.of(test.labels, pred, test.crops.groups)
    return {
        "config": cfg.label,
        "n_train": int(len(labels)),
        **times,
        "classifier_peak_mb": mem,
        "peak_rss_mb": peak,
        "target_s": 225.0,
        "thesis_s": 22528.5,
        "mean_acc": score.mean,
        "car": score.car,
        "noncar": score.noncar,
        "folders": score.as_dict()["folders"],
        "worst_folder": score.as_dict()["worst_folder"],
    }


def _linked_subset(src: Path, dst: Path, every: int) -> Path:
    """Every ``every``-th crop (in name order) of each source folder of ``src``, symlinked under
    ``dst``."""
    for folder in sorted(p for p in src.glob("*/*") if p.is_dir()):
        out = dst / folder.relative_to(src)
        out.mkdir(parents=True)
        for f in sorted(folder.glob("*.png"))[::every]:
            (out / f.name).symlink_to(f)
    return dst


def bench_mirror(train_dir, test_dir, cfg, *, every_train: int = 4, every_test: int = 2) -> dict:
    """Per-folder test accuracy of ``cfg`` with and without the mirrored training crops, on
    subsets."""
    import tempfile

    from learn2drive.camera.experiments import table_5_1

    with tempfile.TemporaryDirectory() as tmp:
        train = _linked_subset(Path(train_dir), Path(tmp) / "train", every_train)
        test = _linked_subset(Path(test_dir), Path(tmp) / "test", every_test)
        configs = [
            dataclasses.replace(cfg, mirror=m, symmetric=False, reframe=False)
            for m in (False, True)
        ]
        t = time.perf_counter()
        table = table_5_1(train, test, configs)
        wall = time.perf_counter() - t
    out = {"every_train": every_train, "every_test": every_test, "wall_s": wall}
    for m, row in zip(("no_mirror", "mirror"), table.rows):
        out[m] = {"n_train": row.n_train, **row.score.as_dict()}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    ap.add_argument(
        "--skip",
        default="",
        help="comma-separated sections to skip: encode,codebook,train,end_to_end,mirror",
    )
    ap.add_argument(
        "--seed",
        type=int,
        default=0,
        help="the best configuration's seed for end_to_end (codebook, augmentation; other than 0: "
        "stored as end_to_end_seed<N>)",
    )
    ap.add_argument(
        "--config",
        default="best",
        choices=("best", "D_cost"),
        help="the configuration of encode and end_to_end (default best; D_cost: issue 23's "
        "round-3 candidate, results under <section>_D_cost)",
    )
    args = ap.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    train_dir, test_dir = data_folders(shared_data_root())
    if not train_dir.is_dir():
        print(f"no crops at {train_dir}: set LEARN2DRIVE_DATA", file=sys.stderr)
        return 1
    cfg = PRESETS["best"]
    tag = ""
    if args.config != "best":
        sys.path.insert(0, str(Path(__file__).parent))
        from camera_viewpoints import COST_CANDIDATES

        cfg, tag = COST_CANDIDATES[args.config], f"_{args.config}"
    # sections update the results file in place, so they can be run separately (--skip)
    results = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}
    results.update(
        {
            "machine": {
                "python": platform.python_version(),
                "cpus": 2,
                "note": "shared machine, other jobs running",
            },
            "config" + tag: dataclasses.asdict(cfg),
        }
    )

    def save():
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        fresh = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {}
        fresh.update(results)
        RESULTS.write_text(json.dumps(fresh, indent=2, default=float))

    if not {"encode", "codebook"} <= skip:
        train = load_split(train_dir, dataclasses.replace(cfg, mirror=False))
    if "encode" not in skip:
        r = results["encode" + tag] = bench_encode(
            train.features,
            300 if args.quick else 2000,
            best_coder=cfg.coder(),
            best_mirror=cfg.mirror_codebook,
        )
        print(
            f"encode (triangle, K=1000, 1 core): ours {r['ours_per_cpu_s']:,.0f} descriptors per "
            f"CPU s ({r['ours_per_s']:,.0f}/s wall), baseline {r['baseline_per_cpu_s']:,.0f} "
            f"per CPU s, x{r['speedup']:.1f}; max |difference| {r['max_abs_difference']:.1e}; "
            f"best's coder ({r['best_coder']}) {r['best_per_cpu_s']:,.0f} per CPU s "
            f"({r['best_per_s']:,.0f}/s wall)",
            flush=True,
        )
        save()
    if "codebook" not in skip:
        r = results["codebook"] = bench_codebook(
            train.features, 200_000 if args.quick else 1_000_000
        )
        print(
            f"codebook K=1000 on {r['descriptors']:,} descriptors: {r['ours_s']:.1f} s "
            f"wall, {r['ours_cpu_s']:.1f} s CPU (peak +{r['ours_peak_mb']:.0f} MB), "
            f"held-out inertia {r['ours_heldout_inertia']:.4f}; baseline Lloyd on 100,000: "
            f"{r['baseline_s']:.1f} s, inertia {r['baseline_heldout_inertia']:.4f}",
            flush=True,
        )
        save()
    if "train" not in skip:
        vec = PRESETS[
            "cubic_1000"
        ]  # Table 5.1's K = 1000 vectors (16 / 24 / 32 px, no mirrored crops)
        full = load_split(train_dir, vec)
        test = load_split(test_dir, vec)
        Xtr, (Xte,), _ = encode(full, [test], vec)
        sizes = (
            (125, 500) if args.quick else (250, 500, 1000, 2000, 100_000)
        )  # per class; 100,000: all crops
        print(f"train ({vec.label}):", flush=True)
        results["train"] = bench_train(Xtr, full.labels, Xte, test.labels, sizes)
        save()
    if "end_to_end" not in skip:
        key = ("end_to_end" if args.seed == 0 else f"end_to_end_seed{args.seed}") + tag
        r = results[key] = bench_end_to_end(
            train_dir, test_dir, dataclasses.replace(cfg, seed=args.seed)
        )
        r["seed"] = args.seed
        print(
            f"end to end ({r['config']}), {r['n_train']} windows: descriptors "
            f"{r['descriptors_s']:.0f} s, codebook {r['codebook_s']:.0f} s, "
            f"coding {r['coding_s']:.0f} s, classifier {r['classifier_s']:.0f} "
            f"s, total {r['total_s']:.0f} s wall (target 225 s), peak "
            f"{r['peak_rss_mb']:.0f} MB; test mean {100 * r['mean_acc']:.2f} %",
            flush=True,
        )
        save()
    if "mirror" not in skip:
        r = results["mirror"] = bench_mirror(train_dir, test_dir, cfg)
        for m in ("no_mirror", "mirror"):
            folders = ", ".join(
                f"{k} {100 * v['accuracy']:.2f}" for k, v in r[m]["folders"].items()
            )
            print(
                f"{m} ({r[m]['n_train']} windows): mean {100 * r[m]['mean']:.2f} %, worst "
                f"{r[m]['worst_folder']} {100 * r[m]['worst_folder_accuracy']:.2f} %; {folders}",
                flush=True,
            )
        save()
    print(f"-> {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
