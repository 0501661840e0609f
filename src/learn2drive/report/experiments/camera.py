"""Chapter 5 (a camera trained by the laser) through :mod:`learn2drive.camera.experiments`.

Training crops are ``images/vehicles/train`` (KITTI cars cut with lidar-assisted boxes: the
"laser-labelled" set) and the test crops ``images/vehicles/test`` (GTI, hand-labelled, another
source); descriptors and encodings are cached by the camera part in its own cache folder.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from learn2drive import camera, io
from learn2drive.progress import reporter
from learn2drive.report import thesis
from learn2drive.report.experiments.common import save
from learn2drive.report.registry import Experiment, Outcome, Table, register

EXPERIMENTS = "learn2drive.camera.experiments"
NEEDS = ("images/vehicles/train", "images/vehicles/test")
#: Our presets for the thesis's Table 5.1 rows (the laser and sparse-coding rows have none here).
ROWS = {
    "cubic_5000": "cubic_k5000",
    "cubic_1000": "cubic_k1000",
    "forest_1000": "forest_k1000",
    "knn_1000": "knn_k1000",
    "linear_100": "linear_k100",
}
THESIS_DATA = (
    "Junior's logs: laser-labelled training windows, "
    "930 hand-labelled test cars and 20,734 non-car windows"
)


def _modules(*names: str) -> tuple[str, ...]:
    return tuple(f"{EXPERIMENTS}:{n}" for n in names) + ("learn2drive.camera.figures",)


def _folders(data) -> tuple[Path, Path]:
    return camera.data_folders(data)


def _used(data) -> list[str]:
    train, test = _folders(data)
    return [
        f"{train} (training, laser-labelled KITTI crops and background)",
        f"{test} (test, hand-labelled GTI crops)",
    ]


def table_params(quick: bool) -> dict:
    """Every classifier of the thesis at K = 100 / 1000 / 5000 (one encoding per K, shared by the
    rows) and this project's best (PRESETS["best"]: its own keypoint sizes, K = 1000,
    mirror-symmetric pooling, reframed training copies)."""

    rows = ["linear_100", "cubic_100"] if quick else list(camera.PRESETS)
    return {"rows": rows}


def run_table(data, out: Path, seed: int, quick: bool) -> Outcome:
    p = table_params(quick)
    configs = [dataclasses.replace(camera.PRESETS[n], seed=seed) for n in p["rows"]]
    train, test = _folders(data)
    res = camera.table_5_1(train, test, configs, progress=reporter("Table 5.1 rows"))
    metrics = {}
    rows = []
    folders = res.folders
    for name, r in zip(p["rows"], res.rows):
        key = ROWS.get(name, name)
        s = r.score
        worst = s.worst_folder
        metrics.update(
            {
                f"{key}_car": 100 * s.car,
                f"{key}_noncar": 100 * s.noncar,
                f"{key}_mean": 100 * s.mean,
                f"{key}_worst_folder_pct": None if worst is None else 100 * worst[1],
                **{f"{key}_{f}_pct": 100 * v.accuracy for f, v in s.folders.items()},
            }
        )
        metrics[f"{key}_fit_s"] = r.fit_s
        rows.append(
            [
                name,
                r.config.label,
                100 * s.car,
                100 * s.noncar,
                100 * s.mean,
                None if worst is None else f"{100 * worst[1]:.2f} ({worst[0]})",
                *(100 * s.folders[f].accuracy if f in s.folders else None for f in folders),
                r.n_train,
                r.fit_s,
                r.predict_s,
            ]
        )
    if rows:
        metrics["train_examples"] = res.rows[0].n_train
        metrics["test_cars"] = res.rows[0].score.n_car
        metrics["test_noncars"] = res.rows[0].score.n_noncar
        metrics.update({f"test_{f}_n": v.n for f, v in res.rows[0].score.folders.items()})
    if "cubic_5000" in p["rows"]:
        metrics["train_seconds_cubic_k5000"] = res.rows[p["rows"].index("cubic_5000")].fit_s
    return Outcome(
        metrics=metrics,
        tables=[
            Table(
                "Table 5.1 as measured",
                [
                    "preset",
                    "configuration",
                    "car %",
                    "non-car %",
                    "mean %",
                    "worst folder %",
                    *(f"{f} %" for f in folders),
                    "n train",
                    "fit s",
                    "predict s",
                ],
                rows,
            )
        ],
        data=_used(data),
        notes=[
            "windows without keypoints dropped: "
            f"{res.n_dropped_train} train, {res.n_dropped_test} test",
            "per folder: accuracy on the test crops of one source folder (a viewpoint: "
            + ", ".join(
                f"{f} {v.n}" for f, v in (res.rows[0].score.folders.items() if rows else [])
            )
            + " crops), from the same predictions as the per-class scores; the headline is the "
            "mean per-class accuracy, the worst folder the lowest of them",
            "best: chosen on the training crops only (benchmarks/camera_viewpoints.py select: "
            "grouped CV scored after a simulated camera change), fixed before the test folders "
            "were scored (docs/camera_viewpoints.md)",
            "no laser row: the laser teacher's own accuracy needs laser frames with hand labels, "
            "which the shared data lacks; the sparse-coding row [49] is not implemented",
        ],
    )


register(
    Experiment(
        name="camera.table5_1",
        title="Car / non-car accuracy per class: camera students",
        thesis="Table 5.1",
        thesis_data=THESIS_DATA,
        run=run_table,
        modules=_modules("table_5_1", "PRESETS"),
        needs=NEEDS,
        references={**thesis.CAMERA_TABLE, **thesis.CAMERA_SCALE},
        params=table_params,
    )
)


def curve_params(quick: bool) -> dict:
    """The curves use the best configuration without the mirrored crops (half the training set: each
    point is a full cubic SVM fit, and fig. 5.9 alone has six)."""
    return {"preset": "linear_100" if quick else "cubic_1000"}


def _curve_outcome(curve, fig, out: Path, name: str, caption: str, data, metrics: dict) -> Outcome:
    rows = [
        [x, 100 * r.score.car, 100 * r.score.noncar, 100 * r.score.mean, r.n_train]
        for x, r in zip(curve.x, curve.runs)
    ]
    return Outcome(
        metrics=metrics,
        figures=[(save(fig, out, name), caption)],
        tables=[
            Table(
                curve.config.label, [curve.xlabel, "car %", "non-car %", "mean %", "n train"], rows
            )
        ],
        data=_used(data),
    )


def run_learning_curve(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = camera.figures

    cfg = dataclasses.replace(camera.PRESETS[curve_params(quick)["preset"]], seed=seed)
    curve = camera.learning_curve(*_folders(data), cfg, progress=reporter("training sizes"))
    factor, _, sizes = curve.doubling_fit()
    fitted = (
        f"the factor per doubling is the slope of a least-squares line through log error vs "
        f"log2 training size over {len(sizes)} sizes, {min(sizes):g} to {max(sizes):g} examples"
        if sizes
        else "no size has a non-zero error: no line fitted"
    )
    outcome = _curve_outcome(
        curve,
        figures.plot_error_vs_training_size([curve]),
        out,
        "learning_curve",
        "Fig. 5.7 counterpart: mean per-class error vs training examples, log-log; dashed: "
        f"the least-squares line ({fitted}).",
        data,
        {
            "error_factor_per_doubling": factor,
            "fit_sizes": len(sizes),
            "fit_smallest_train": min(sizes, default=None),
            "largest_train": max(curve.x),
            "error_at_largest_pct": 100 * float(curve.mean_error()[-1]),
        },
    )
    outcome.notes.append(fitted)
    return outcome


register(
    Experiment(
        name="camera.fig5_7_learning_curve",
        title="Error vs amount of training data",
        thesis="Fig. 5.7",
        thesis_data=THESIS_DATA,
        run=run_learning_curve,
        modules=_modules("learning_curve"),
        needs=NEEDS,
        params=curve_params,
    )
)


def run_segment_size(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = camera.figures

    cfg = dataclasses.replace(camera.PRESETS[curve_params(quick)["preset"]], seed=seed)
    curve = camera.segment_size_curve(*_folders(data), cfg, progress=reporter("segment sizes"))
    acc = [r.score.mean for r in curve.runs]
    return _curve_outcome(
        curve,
        figures.plot_accuracy_vs_segment_size(curve),
        out,
        "segment_size",
        "Fig. 5.8 counterpart: accuracy vs segment size (test crops shrunk first).",
        data,
        {"smallest_mean_pct": 100 * acc[0], "largest_mean_pct": 100 * acc[-1]},
    )


register(
    Experiment(
        name="camera.fig5_8_segment_size",
        title="Accuracy vs segment size",
        thesis="Fig. 5.8",
        thesis_data=THESIS_DATA,
        run=run_segment_size,
        modules=_modules("segment_size_curve"),
        needs=NEEDS,
        params=curve_params,
    )
)


def run_label_noise(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = camera.figures

    cfg = dataclasses.replace(camera.PRESETS[curve_params(quick)["preset"]], seed=seed)
    curve = camera.label_noise_curve(*_folders(data), cfg, progress=reporter("noise rates"))
    acc = [r.score.mean for r in curve.runs]
    return _curve_outcome(
        curve,
        figures.plot_accuracy_vs_label_noise(curve),
        out,
        "label_noise",
        "Fig. 5.9 counterpart: test accuracy vs the fraction of training labels flipped.",
        data,
        {
            "clean_mean_pct": 100 * acc[0],
            "noisiest_mean_pct": 100 * acc[-1],
            "noisiest_rate": float(curve.x[-1]),
        },
    )


register(
    Experiment(
        name="camera.fig5_9_label_noise",
        title="Accuracy vs random label errors",
        thesis="Fig. 5.9",
        thesis_data="a hand-labelled training set with errors injected",
        run=run_label_noise,
        modules=_modules("label_noise_curve"),
        needs=NEEDS,
        params=curve_params,
    )
)


def codebook_params(quick: bool) -> dict:
    return {"preset": "cubic_1000", "K": 100 if quick else 400}


def run_codebook(data, out: Path, seed: int, quick: bool) -> Outcome:
    figures = camera.figures

    p = codebook_params(quick)
    cfg = dataclasses.replace(camera.PRESETS[p["preset"]], K=p["K"], seed=seed)
    res = camera.codebook_patches(_folders(data)[0], cfg)
    return Outcome(
        metrics={"centres": len(res.patches)},
        figures=[
            (
                save(figures.plot_codebook_patches(res), out, "codebook"),
                "Fig. 5.4 counterpart: the training patch nearest to each codebook centre.",
            )
        ],
        data=_used(data)[:1],
    )


register(
    Experiment(
        name="camera.fig5_4_codebook",
        title="The codebook's centres as image patches",
        thesis="Fig. 5.4",
        thesis_data="K = 5000 centres from Junior's camera windows",
        run=run_codebook,
        modules=_modules("codebook_patches"),
        needs=NEEDS[:1],
        params=codebook_params,
    )
)


def exact_params(quick: bool) -> dict:
    """The best configuration's vectors (and its C and gamma) on a class-balanced subsample."""
    return {"preset": "linear_100" if quick else "best", "n_per_class": 250 if quick else 1000}


#: (scalable classifier, the exact kernel SVM it stands in for) on the same subsample.
EXACT_PAIRS = (("cubic", "cubic_libsvm"), ("hik_map", "hik_exact"))


def run_map_vs_exact(data, out: Path, seed: int, quick: bool) -> Outcome:
    """The scalable classifiers against exact kernel SVMs on one subsample: our cubic SVM (libsvm on
    a precomputed Gram from float32 BLAS blocks) against scikit-learn's own ``SVC(kernel="poly")``
    evaluating the same kernel itself, and the explicit intersection map + linear SVM against the
    exact intersection-kernel SVM."""

    p = exact_params(quick)
    cfg = dataclasses.replace(camera.PRESETS[p["preset"]], seed=seed)
    names = tuple(n for pair in EXACT_PAIRS for n in pair)
    runs = dict(
        zip(
            names,
            camera.map_vs_exact(*_folders(data), cfg, n_per_class=p["n_per_class"], names=names),
        )
    )
    metrics = {f"{n}_mean": 100 * r.score.mean for n, r in runs.items()}
    metrics.update({f"{n}_fit_s": r.fit_s for n, r in runs.items()})
    metrics.update(
        {
            f"{fast}_minus_{exact}_points": 100 * (runs[fast].score.mean - runs[exact].score.mean)
            for fast, exact in EXACT_PAIRS
        }
    )
    rows = [
        [
            n,
            100 * r.score.car,
            100 * r.score.noncar,
            100 * r.score.mean,
            r.n_train,
            r.fit_s,
            r.predict_s,
        ]
        for n, r in runs.items()
    ]
    return Outcome(
        metrics=metrics,
        tables=[
            Table(
                f"same {2 * p['n_per_class']} training vectors ({cfg.label})",
                ["classifier", "car %", "non-car %", "mean %", "n train", "fit s", "predict s"],
                rows,
            )
        ],
        data=_used(data),
        notes=[
            "target: each scalable classifier within 1 point of its exact kernel SVM "
            "(cubic vs scikit-learn's SVC(kernel='poly') with the same degree, gamma, coef0 and C; "
            "intersection map + linear SVM vs the exact intersection-kernel SVM)"
        ],
    )


register(
    Experiment(
        name="camera.map_vs_exact",
        title="Scalable classifiers vs the exact kernel SVM on a subsample",
        thesis="sec. 5.5.4",
        thesis_data=THESIS_DATA,
        run=run_map_vs_exact,
        modules=_modules("map_vs_exact"),
        needs=NEEDS,
        params=exact_params,
    )
)


def run_teacher(data, out: Path, seed: int, quick: bool) -> Outcome:
    """The laser teacher on the KITTI object frames: segment, classify, project the car boxes into
    the camera; compared with KITTI's lidar-assisted 2-D car labels."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    base = Path(data) / "lidar" / "kitti_object" / "data" / "object" / "training"
    ids = sorted(int(p.stem) for p in (base / "velodyne").glob("*.bin"))
    fig, axes = plt.subplots(
        len(ids), 1, figsize=(10, 3.2 * len(ids)), squeeze=False, constrained_layout=True
    )
    ious, rows, found, labelled_total = [], [], 0, 0
    for ax, f in zip(axes[:, 0], ids):
        fr = io.read_object_frame(base, f)
        image = fr.load_image()
        cam = camera.CameraModel.from_kitti(fr.calib, (image.shape[1], image.shape[0]))
        res = camera.teach_frame(fr.points.xyz, cam, seed=seed)
        labelled = [b.box2d for b in fr.boxes if b.label == "Car"]
        best = [max((camera.box_iou(c, b) for c in res.car_boxes), default=0.0) for b in labelled]
        ious += best
        found += len(res.car_boxes)
        labelled_total += len(labelled)
        rows.append(
            [
                f"{f:06d}",
                len(res.clusters),
                len(res.car_boxes),
                len(labelled),
                best or None,  # the report formats the list; None: no labelled car
            ]
        )
        ax.imshow(image, cmap="gray" if image.ndim == 2 else None)
        for b in labelled:
            ax.add_patch(
                Rectangle(
                    (b[0], b[1]), b[2] - b[0], b[3] - b[1], fill=False, ec="yellow", ls="--", lw=1.5
                )
            )
        for b in res.car_boxes:
            ax.add_patch(
                Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], fill=False, ec="lime", lw=1.5)
            )
        ax.set_title(
            f"frame {f:06d}: laser car boxes (green) and KITTI's car labels (yellow, dashed)",
            fontsize=9,
        )
        ax.set_axis_off()
    metrics = {
        "frames": len(ids),
        "laser_car_boxes": found,
        "labelled_cars": labelled_total,
        "mean_best_iou": float(sum(ious) / len(ious)) if ious else None,
        "labelled_cars_found_iou_0_5": sum(v >= 0.5 for v in ious),
    }
    return Outcome(
        metrics=metrics,
        figures=[
            (
                save(fig, out, "teacher"),
                "Figs. 5.1 / 5.3 counterpart: the laser "
                "teacher's car boxes projected into the camera.",
            )
        ],
        tables=[
            Table(
                "laser teacher per frame",
                [
                    "frame",
                    "clusters",
                    "laser car boxes",
                    "labelled cars",
                    "best IoU per labelled car",
                ],
                rows,
            )
        ],
        data=[str(base)],
    )


register(
    Experiment(
        name="camera.fig5_3_teacher",
        title="The laser teacher: car boxes projected into the camera",
        thesis="Figs. 5.1, 5.3",
        thesis_data="Junior's Velodyne and camera logs",
        run=run_teacher,
        modules=(
            "learn2drive.camera.teacher:teach_frame",
            "learn2drive.io.kitti:read_object_frame",
        ),
        needs=("lidar/kitti_object",),
        params=lambda quick: {},
    )
)


KITTI_LABELS = "lidar/kitti_object/data/object/training/label_2"


def run_viewpoints(data, out: Path, seed: int, quick: bool) -> Outcome:
    """Why side views fail (issue 23): the training cars' viewpoint mix, as far as the shared data
    records it, and how the crops of each source folder frame their object."""
    from learn2drive.camera import framing_stats, viewpoint_counts
    from learn2drive.camera.experiments import FRAMING_MEASURES, VIEW_BINS

    train, test = _folders(data)
    labels = Path(data) / KITTI_LABELS
    cars = viewpoint_counts(labels, train)
    every = viewpoint_counts(labels, types=("Car", "Van", "Truck", "Pedestrian", "Cyclist", "Misc"))
    framing = framing_stats(train, test)
    metrics = {
        "train_car_crops": cars.n_train_crops,
        "kitti_label_files": cars.n_label_files,
        "kitti_labelled_cars": cars.n_labelled,
        **{f"kitti_cars_alpha_{b}": n for b, n in cars.alpha.items()},
    }
    for f, v in framing.folders.items():
        metrics.update({f"{f}_{m}": v[m] for m in ("symmetry", "centre_share", "x_offset")})
    measures = FRAMING_MEASURES
    return Outcome(
        metrics=metrics,
        tables=[
            Table(
                "KITTI objects per viewpoint bin (observation angle alpha, 45 degree bins)",
                ["objects", "label files", *VIEW_BINS],
                [
                    ["Car", cars.n_label_files, *cars.alpha.values()],
                    ["every labelled object", every.n_label_files, *every.alpha.values()],
                    [
                        f"training car crops ({cars.n_train_crops}, none with an angle)",
                        None,
                        *(None for _ in VIEW_BINS),
                    ],
                ],
            ),
            Table(
                "crop framing per source folder (mean, sd in brackets)",
                ["folder", "crops", *measures],
                [
                    [f, v["n"], *(f"{v[m]:.3f} ({v[m + '_sd']:.3f})" for m in measures)]
                    for f, v in framing.folders.items()
                ],
            ),
        ],
        data=[*_used(data), str(labels)],
        notes=[
            "the shared KITTI car crops "
            "(images/vehicles/train/vehicles/KITTI_extracted) are 64 x 64 "
            "PNGs named by number, with no label line: their viewpoint cannot be counted; only the "
            f"{cars.n_label_files} KITTI object label files in the shared data carry alpha",
            "alpha bins are centred on -180, -135, ..., 135 degrees: rear "
            "= the car drives away from the camera (alpha -90), front = "
            "it comes towards it (90), left / right = the side seen",
            "symmetry: correlation of a crop with its mirror image; centre_share: share of the "
            "gradient magnitude in the central 32 x 32 pixels (0.25: spread evenly); x_offset: "
            "gradient-weighted mean column minus the centre (px, > 0: right of centre); sharpness: "
            "variance of the Laplacian; contrast: sd of the gray values",
        ],
    )


register(
    Experiment(
        name="camera.viewpoints",
        title="Viewpoints and framing of the training and test crops",
        thesis="sec. 5.6 (issue 23)",
        thesis_data="Junior's laser-labelled windows (viewpoint mix not reported)",
        run=run_viewpoints,
        modules=_modules("viewpoint_counts", "framing_stats"),
        needs=(*NEEDS, "lidar/kitti_object"),
    )
)
