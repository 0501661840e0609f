"""``learn2drive camera ...``: the laser teacher, the camera student, Table 5.1 and figs. 5.4,
5.7-5.9."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

# The faces of the parts: their names, experiments and figures are imported when a command uses them
# (OpenCV, scikit-learn, skops), not when every ``learn2drive`` call builds this parser.
from learn2drive import camera, io, outputs
from learn2drive.cli import checks
from learn2drive.cli.formatting import example
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.jsonable import to_jsonable
from learn2drive.outputs import result_json, write_result
from learn2drive.progress import reporter

# numpy and the camera modules (OpenCV, scikit-learn, skops) are imported in the commands that use
# them: every ``learn2drive`` call builds this parser, and must not pay for them.
if TYPE_CHECKING:
    import numpy as np


def _data_root(args) -> Path:
    return Path(args.data) if args.data else io.shared_data_root()


def _config(args):
    if args.preset not in camera.PRESETS:
        raise ParameterError(
            f"preset must be one of {', '.join(camera.PRESETS)}, not {args.preset!r}"
        )
    cfg = camera.PRESETS[args.preset]
    changes = {
        k: v
        for k, v in (
            ("K", getattr(args, "k", None)),
            ("classifier", getattr(args, "classifier", None)),
            ("detector", getattr(args, "detector", None)),
        )
        if v is not None
    }
    return dataclasses.replace(cfg, **changes)


_DATA_HELP = (
    "shared data root, the layout of ../shared/data (default: $LEARN2DRIVE_DATA, else "
    "../shared/data)"
)


def _student_options(c) -> None:
    """The student preset and its overrides, of `figures` and `train`."""
    c.add_argument(
        "--preset",
        default="best",
        help="student preset: best (this project's) or a Table 5.1 row such as cubic_1000",
    )
    c.add_argument("--k", type=int, help="override the codebook size K (default: the preset's)")
    c.add_argument(
        "--classifier",
        help="override the classifier: hik_map, hik_exact, cubic, cubic_libsvm, "
        "linear, forest, knn (default: the preset's)",
    )
    c.add_argument(
        "--detector",
        choices=("dense", "sift"),
        help="override the keypoint detector (default: the preset's)",
    )


def register(sub) -> None:
    p = sub.add_parser(
        "camera",
        help="cost-effective sensing (thesis ch. 5): a laser teaches a camera car classifier",
        description="Cost-effective sensing (thesis ch. 5): a laser teacher finds cars in "
        "KITTI or nuScenes scans and labels camera windows; a camera-only student "
        "learns from them. The data commands read $LEARN2DRIVE_DATA unless given "
        "--data.",
        epilog=example(
            "learn2drive camera train --data ../shared/data -o car.npz",
            "learn2drive camera predict car.npz window1.png window2.png",
        ),
    )
    cmds = p.add_subparsers(dest="camera_command", required=True, metavar="STEP")

    t = cmds.add_parser(
        "teach",
        help="run the laser teacher on KITTI object frames or a nuScenes sweep; write windows",
        description="Runs the laser teacher on KITTI object frames or a nuScenes sweep and "
        "writes the windows it labels (vehicles/laser/, non-vehicles/laser/) and "
        "teacher.json (per frame: clusters, car boxes, best IoU with the labels) "
        "into --out.",
        epilog=example(
            "learn2drive camera teach "
            "../shared/data/lidar/kitti_object/data/object/training "
            "--frames 0 1 --out out/teacher"
        ),
    )
    t.add_argument(
        "path",
        help="a KITTI object folder (.../object/training) "
        "or a nuScenes sweep (.pcd.bin or its folder)",
    )
    t.add_argument(
        "--frames",
        nargs="*",
        type=int,
        help="KITTI frame numbers (default: all with velodyne scans)",
    )
    t.add_argument(
        "--out",
        required=True,
        help="output folder: vehicles/laser/, non-vehicles/laser/, teacher.json",
    )
    t.add_argument(
        "--max-negatives", type=int, default=200, help="sliding-window negatives per frame"
    )
    t.add_argument(
        "--seed", type=int, default=0, help="seed of the teacher's clustering and the negative draw"
    )
    t.set_defaults(func=run_teach)

    table = cmds.add_parser(
        "table",
        help="Table 5.1: per-class, mean and per-test-folder accuracy of each configuration",
        description="Table 5.1: trains each preset on the shared train crops and scores "
        "it on the test crops, per class, their mean, the worst test folder (viewpoint) and "
        "every folder; writes table_5_1.json and table_5_1.md into --out.",
        epilog=example("learn2drive camera table --rows best,linear_100 --out out/camera"),
    )
    table.add_argument("--data", help=_DATA_HELP)
    table.add_argument(
        "--out", required=True, help="output folder for table_5_1.json and table_5_1.md"
    )
    table.add_argument(
        "--rows",
        default="best,cubic_5000,cubic_1000,forest_1000,knn_1000,linear_100",
        help="comma-separated presets: the thesis's rows plus this project's best",
    )
    table.set_defaults(func=run_table)

    figures = cmds.add_parser(
        "figures",
        help="figs. 5.4, 5.7, 5.8, 5.9 (PNG + JSON)",
        description="Figs. 5.4 (codebook patches), 5.7 (learning curve), 5.8 (segment "
        "size) and 5.9 (label noise) for one student; writes fig_*.png "
        "and, but for 5.4, fig_*.json into --out.",
        epilog=example("learn2drive camera figures --which 5.7 --out out/camera"),
    )
    figures.add_argument("--data", help=_DATA_HELP)
    figures.add_argument("--out", required=True, help="output folder for fig_*.png and fig_*.json")
    _student_options(figures)
    figures.add_argument(
        "--which", default="5.4,5.7,5.8,5.9", help="comma-separated figure numbers"
    )
    figures.set_defaults(func=run_figures)

    train = cmds.add_parser(
        "train",
        help="train one configuration on a crop folder and save the pipeline",
        description="Trains one student configuration on a crop folder (vehicles/, "
        "non-vehicles/) and saves the fitted pipeline as a model file "
        "for `camera predict` (or learn2drive.camera.modelfile.load_model).",
        epilog=example(
            "learn2drive camera train --data ../shared/data --preset linear_100 -o car.npz"
        ),
    )
    train.add_argument("--data", help=_DATA_HELP + "; its train crops are used unless --train-dir")
    train.add_argument(
        "-o",
        "--output",
        "--out",
        dest="output",
        metavar="FILE",
        required=True,
        help="model file (.npz) to write (--out: the older spelling)",
    )
    _student_options(train)
    train.add_argument(
        "--train-dir",
        help="crop folder with vehicles/ and non-vehicles/ (default: the shared train crops)",
    )
    train.set_defaults(func=run_train)

    pr = cmds.add_parser(
        "predict",
        help="classify image windows with a saved pipeline",
        description="Classifies image windows (any size, gray or colour) with a model from "
        "`camera train`: one line per image, IMAGE<tab>SCORE<tab>car|non-car. The score is "
        "the classifier's decision function (> 0: car), or for a classifier without "
        "one (forest, knn) the probability of car (> 0.5: car): the numbers of "
        "load_model(MODEL).pipeline.decision_function / predict_proba. A window without "
        "keypoints is scored as the empty histogram.",
        epilog=example(
            "learn2drive camera predict car.npz window1.png window2.png --json",
            "learn2drive camera predict car.npz crops/",
        ),
    )
    pr.add_argument("model", help="a model file (.npz) written by `camera train`")
    pr.add_argument(
        "images",
        nargs="+",
        help="image files (any size: each is one window) or folders of them (every image under "
        "a folder, in name order)",
    )
    pr.add_argument(
        "--json",
        action="store_true",
        help="print the scores and labels as JSON, with the learn2drive version and the command "
        "line",
    )
    pr.set_defaults(func=run_predict)


def _label_boxes(source, boxes, places: list[str]) -> list[np.ndarray]:
    """The labelled cars' 2-D boxes, each checked: a NaN or inverted box is refused, naming
    ``source`` and the box's place, rather than scored as an IoU of 0."""
    import numpy as np

    out = []
    for box, place in zip(boxes, places):
        b = np.asarray(box, np.float64)
        if b.shape != (4,) or not (np.isfinite(b).all() and b[2] > b[0] and b[3] > b[1]):
            raise DataFormatError(
                source,
                f"labelled car box {b.tolist()} is not a finite box with x0 < x1 and y0 < y1",
                where=place,
            )
        out.append(b)
    return out


def _kitti_label_lines(path: Path) -> list[str]:
    """``line N`` of each non-blank line of a KITTI label file: the reader makes one box of each."""
    if not path.is_file():
        return []
    text = path.read_text(encoding="ascii", errors="replace").splitlines()
    return [f"line {n}" for n, line in enumerate(text, 1) if line.split()]


def run_teach(args) -> int:
    import numpy as np

    checks.options(
        args,
        positional=("path",),
        path=checks.input_path,
        out=checks.out_dir,
        frames=checks.nonnegative,
        max_negatives=checks.nonnegative,
        seed=checks.nonnegative,
    )
    path, out = Path(args.path), Path(args.out)
    report, sets = [], []
    frames = []  # (name, xyz, image, camera, labelled car boxes, scan file)
    if path.name.endswith(".pcd.bin") or (path.is_dir() and any(path.glob("*.pcd.bin"))):
        drive = io.open_drive(path, format="nuscenes_sweep")
        cam = camera.CameraModel.from_drive(drive)
        image = drive["cam_front"][0]
        has_boxes = "cam_front_boxes" in drive
        boxes = drive["cam_front_boxes"][0] if has_boxes else []
        cars = [(k, b) for k, b in enumerate(boxes) if b.label == "car"]
        labelled = _label_boxes(
            (has_boxes and drive["cam_front_boxes"].source) or drive.name,
            [b.box2d for _, b in cars],
            [f"box {k}" for k, _ in cars],
        )
        scan = drive["lidar_top"].source or str(path)
        frames.append((drive.name, drive["lidar_top"][0].xyz, image, cam, labelled, scan))
    else:
        base = path / "training" if (path / "training").is_dir() else path
        ids = (
            args.frames
            if args.frames
            else sorted(int(p.stem) for p in (base / "velodyne").glob("*.bin"))
        )
        if not ids:
            raise DataFormatError(base / "velodyne", "no velodyne scans")
        for f in ids:
            fr = io.read_object_frame(base, f)
            image = fr.load_image()
            cam = camera.CameraModel.from_kitti(fr.calib, (image.shape[1], image.shape[0]))
            label_file = base / "label_2" / f"{f:06d}.txt"
            lines = _kitti_label_lines(label_file)
            cars = [k for k, b in enumerate(fr.boxes) if b.label == "Car"]
            labelled = _label_boxes(
                label_file,
                [fr.boxes[k].box2d for k in cars],
                [lines[k] if k < len(lines) else f"box {k}" for k in cars],
            )
            scan = str(base / "velodyne" / f"{f:06d}.bin")
            frames.append((f"{f:06d}", fr.points.xyz, image, cam, labelled, scan))
    progress = reporter("teaching")
    for i, (name, xyz, image, cam, labelled, scan) in enumerate(frames):
        res = camera.teach_frame(xyz, cam, seed=args.seed, source=scan)
        cars = res.car_boxes
        sets.append(
            camera.labelled_windows(
                image, cars, max_negatives=args.max_negatives, seed=args.seed, source=name
            )
        )
        report.append(
            {
                "frame": name,
                "clusters": len(res.clusters),
                "cars": [np.round(b, 1).tolist() for b in cars],
                "labelled_cars": [np.round(np.asarray(b), 1).tolist() for b in labelled],
                "best_iou_per_labelled_car": [
                    max((camera.box_iou(c, b) for c in cars), default=0.0) for b in labelled
                ],
            }
        )
        progress(i + 1, len(frames))
    counts = camera.write_windows(camera.WindowSet.concatenate(sets), out)
    write_result(out / "teacher.json", {"frames": report, "windows": counts}, args)
    for r in report:
        ious = ", ".join(f"{v:.2f}" for v in r["best_iou_per_labelled_car"]) or "-"
        print(
            f"{r['frame']}: {r['clusters']} clusters, {len(r['cars'])} "
            f"car boxes; labelled cars' best IoU: {ious}"
        )
    print(f"windows: {counts['vehicles']} car, {counts['non-vehicles']} non-car -> {out}")
    return 0


def _check(args, **rules) -> None:
    """Refuse bad options of table / figures / train / predict before any work."""
    common = {"data": checks.input_dir, "k": checks.at_least(2), "train_dir": checks.input_dir}
    checks.options(
        args,
        positional=("model", "images"),
        **{k: v for k, v in common.items() if hasattr(args, k)},
        **rules,
    )


def run_table(args) -> int:

    _check(args, out=checks.out_dir)
    names = [n.strip() for n in args.rows.split(",") if n.strip()]
    bad = [n for n in names if n not in camera.PRESETS]
    if not names:
        raise ParameterError(
            f"--rows names no preset ({args.rows!r}); presets: {', '.join(camera.PRESETS)}"
        )
    if bad:
        raise ParameterError(f"unknown preset(s) {bad}; presets: {', '.join(camera.PRESETS)}")
    train_dir, test_dir = camera.data_folders(_data_root(args))
    result = camera.table_5_1(
        train_dir, test_dir, [camera.PRESETS[n] for n in names], progress=reporter("table rows")
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_result(out / "table_5_1.json", to_jsonable(result.as_dict()), args, default=str)
    md = camera.figures.table_markdown(result)
    outputs.write_text(out / "table_5_1.md", md + "\n")
    print(md)
    return 0


def run_figures(args) -> int:
    ex = camera.experiments
    figs = camera.figures

    _check(args, out=checks.out_dir)
    cfg = _config(args)
    which = {w.strip() for w in args.which.split(",")}
    unknown = which - {"5.4", "5.7", "5.8", "5.9"}
    if unknown:
        raise ParameterError(f"figures are 5.4, 5.7, 5.8 and 5.9, not {sorted(unknown)}")
    train_dir, test_dir = ex.data_folders(_data_root(args))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    done = []
    if "5.7" in which:
        curves = [ex.learning_curve(train_dir, test_dir, cfg, progress=reporter("fig 5.7"))]
        outputs.save_figure(figs.plot_error_vs_training_size(curves), out / "fig_5_7.png", dpi=120)
        write_result(
            out / "fig_5_7.json",
            {"curves": to_jsonable([c.as_dict() for c in curves])},
            args,
            default=str,
        )
        done.append("5.7")
    if "5.8" in which:
        curve = ex.segment_size_curve(train_dir, test_dir, cfg, progress=reporter("fig 5.8"))
        outputs.save_figure(figs.plot_accuracy_vs_segment_size(curve), out / "fig_5_8.png", dpi=120)
        write_result(out / "fig_5_8.json", to_jsonable(curve.as_dict()), args, default=str)
        done.append("5.8")
    if "5.9" in which:
        curve = ex.label_noise_curve(train_dir, test_dir, cfg, progress=reporter("fig 5.9"))
        outputs.save_figure(figs.plot_accuracy_vs_label_noise(curve), out / "fig_5_9.png", dpi=120)
        write_result(out / "fig_5_9.json", to_jsonable(curve.as_dict()), args, default=str)
        done.append("5.9")
    if "5.4" in which:
        patches = ex.codebook_patches(train_dir, dataclasses.replace(cfg, K=min(cfg.K, 400)))
        outputs.save_figure(figs.plot_codebook_patches(patches), out / "fig_5_4.png", dpi=150)
        done.append("5.4")
    print(f"figures {', '.join(done)} -> {out}")
    return 0


def run_train(args) -> int:

    _check(args, output=checks.out_file)
    cfg = _config(args)
    train_dir = Path(args.train_dir) if args.train_dir else camera.data_folders(_data_root(args))[0]
    t0 = time.perf_counter()
    crops = camera.load_crops(train_dir)
    pipe = cfg.pipeline().set_params(descriptors__n_jobs=camera.N_JOBS)
    pipe.fit(crops.paths, crops.labels)
    out = camera.save_model(args.output, pipe.set_params(descriptors__n_jobs=1), cfg)
    print(
        f"trained {cfg.label} on {pipe.n_windows_fit_} windows ({pipe.n_dropped_} without "
        f"keypoints dropped) in {time.perf_counter() - t0:.1f} s -> {out}"
    )
    return 0


def _image_files(items) -> list[str]:
    """The images named, a folder standing for the image files under it (in name order); a folder
    without any is refused, naming it."""

    out = []
    for item in items:
        path = Path(item)
        if not path.is_dir():
            out.append(str(item))
            continue
        found = sorted(
            str(f)
            for f in path.rglob("*")
            if f.suffix.lower() in camera.IMAGE_SUFFIXES and f.is_file()
        )
        if not found:
            raise DataFormatError(
                path, f"a folder without image files ({', '.join(camera.IMAGE_SUFFIXES)})"
            )
        out += found
    return out


def run_predict(args) -> int:

    _check(args, model=checks.input_file, images=checks.input_path)
    names = _image_files(args.images)
    pipe = camera.load_model(args.model).pipeline.set_params(descriptors__n_jobs=camera.N_JOBS)
    images = [camera.read_gray(p) for p in names]
    scores = pipe.car_score_batched(images)
    rows = [
        {"image": n, "score": float(v), "label": "car" if y == 1 else "non-car"}
        for n, v, y in zip(names, scores, pipe.car_label(scores))
    ]
    if args.json:
        payload = {"score": pipe.score_kind, "images": rows}
        print(json.dumps(result_json(payload, args), indent=2, allow_nan=False))
        return 0
    for r in rows:
        print(f"{r['image']}\t{r['score']:.6g}\t{r['label']}")
    return 0
