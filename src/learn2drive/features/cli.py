"""``learn2drive features ...``: extract patch sets, search parameters, check, run the chapter-4
experiment."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

# The faces of the part and the readers: OpenCV and the rest are imported when a command uses them,
# not when every ``learn2drive`` call builds this parser.
from learn2drive import features, io, outputs
from learn2drive.cli import checks
from learn2drive.cli.formatting import example
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.jsonable import to_jsonable
from learn2drive.outputs import result_json, write_result
from learn2drive.progress import reporter

# The feature modules (OpenCV, numba) are imported in the commands that use them: every
# ``learn2drive`` call builds this parser, and must not pay for them.

_POSITIONAL = ("source", "patch_sets", "sequence", "image", "results")
# features.experiments.DRIVING_SOURCES, spelled here so the parser need not import OpenCV
_DRIVING_DEFAULT = ("video/driving/solidWhiteRight.mp4", "video/driving/test_video.mp4")


def register(sub) -> None:
    p = sub.add_parser(
        "features",
        help="feature optimisation from video (thesis ch. 4)",
        description="Feature optimisation from video (thesis ch. 4): patch sets tracked "
        "through a video teach HOG and SIFT parameters (eq. 4.2), checked on two "
        "tasks.",
        epilog=example(
            "learn2drive features extract "
            "../shared/data/video/driving/solidWhiteRight.mp4 -o sets.npz",
            "learn2drive features search sets.npz --feature hog -o hog.json",
            "learn2drive features experiment --data ../shared/data --out out/features",
        ),
    )
    fs = p.add_subparsers(dest="features_command", required=True, metavar="STEP")

    e = fs.add_parser(
        "extract",
        help="patch sets from a video file or image folder",
        description="Tracks corners through a video or an image folder and writes the patch "
        "sets (each the views of one tracked point) as one .npz file.",
        epilog=example(
            "learn2drive features extract "
            "../shared/data/video/driving/solidWhiteRight.mp4 -o sets.npz"
        ),
    )
    e.add_argument("source", help="a video file, or a folder of frames (see --pattern)")
    e.add_argument(
        "-o",
        "--output",
        "--out",
        dest="output",
        metavar="FILE",
        required=True,
        help="patch-set file (.npz) to write (--out: the older spelling)",
    )
    e.add_argument(
        "--mask",
        help="region mask image (nonzero = valid), e.g. the endoscope's circle; "
        "default: the whole frame",
    )
    e.add_argument("--pattern", default="*", help="file pattern inside an image folder")
    e.add_argument("--patch-size", type=int, default=32, help="side of each patch, pixels")
    e.add_argument("--max-corners", type=int, default=150, help="corners tracked per frame at most")
    e.set_defaults(func=_extract)

    s = fs.add_parser(
        "search",
        help="optimise HOG or SIFT parameters on a patch-set file (eq. 4.2)",
        description="Optimises HOG or SIFT parameters for the objective of eq. 4.2 (views of "
        "one patch set close, of different sets far) on a patch-set file; prints "
        "the best setting, and with -o writes it with every setting scored.",
        epilog=example(
            "learn2drive features search sets.npz --feature sift --passes 1 -o sift.json"
        ),
    )
    s.add_argument("patch_sets", help="a patch-set file from `features extract`")
    s.add_argument(
        "--feature", choices=("hog", "sift"), required=True, help="the descriptor to optimise"
    )
    s.add_argument(
        "--method",
        choices=("coordinate", "random", "exhaustive"),
        default="coordinate",
        help="coordinate descent (the thesis), random draws, or every setting of the grid",
    )
    s.add_argument(
        "--passes", type=int, default=2, help="coordinate-descent passes over the parameters"
    )
    s.add_argument("--random", type=int, default=100, help="settings drawn by --method random")
    s.add_argument("--sets", type=int, default=400, help="patch sets sampled for the objective")
    s.add_argument("--per-set", type=int, default=10, help="views sampled from each set")
    s.add_argument(
        "--gamma", type=float, default=1.0, help="weight of the between-set term of eq. 4.2"
    )
    s.add_argument(
        "--scale-invariant", action="store_true", help="divide by the mean between-set distance"
    )
    s.add_argument("--jobs", type=int, default=2, help="processes scoring settings in parallel")
    s.add_argument("--seed", type=int, default=0, help="seed of the set sample and of random draws")
    s.add_argument(
        "-o",
        "--output",
        "--out",
        dest="output",
        metavar="FILE",
        help="write the result, with every evaluated setting, as this JSON file "
        "(--out: the older spelling); default: print only",
    )
    s.set_defaults(func=_search)

    c = fs.add_parser(
        "sfm-check",
        help="do endoscopy patch sets agree with the SfM reconstruction?",
        description="Checks the patch sets of an endoscopy sequence against its structure-from-"
        "motion reconstruction: how many views of a set project within --tolerance "
        "of one 3-D point. Prints JSON.",
        epilog=example(
            "learn2drive features sfm-check sets.npz ../shared/data/video/endoscopy/seq1"
        ),
    )
    c.add_argument("patch_sets", help="a patch-set file from `features extract` on that sequence")
    c.add_argument("sequence", help="the sequence folder with motion.yaml, structure.ply, ...")
    c.add_argument("--tolerance", type=float, default=3.0, help="reprojection tolerance, pixels")
    c.set_defaults(func=_sfm)

    v = fs.add_parser(
        "sift-check",
        help="correlation of our SIFT with OpenCV's on the same keypoints",
        description="Describes the keypoints OpenCV finds in an image with this project's SIFT "
        "and with OpenCV's, and prints their correlation as JSON.",
        epilog=example("learn2drive features sift-check IMAGE.png"),
    )
    v.add_argument("image", help="an image file (read as grey)")
    v.set_defaults(func=_sift_check)

    x = fs.add_parser(
        "experiment",
        help="the whole chapter-4 experiment on the shared data; JSON + figures",
        description="The chapter-4 experiment on the shared data: patch sets, parameter "
        "searches per domain, task A (car / non-car) and task B (correspondence) "
        "with the own-domain and other-domain parameters; writes results.json and "
        "the figures into --out and prints the verdict.",
        epilog=example(
            "learn2drive features experiment --data ../shared/data --trials 2 --out out/features"
        ),
    )
    x.add_argument(
        "--data",
        help="data root, the layout of ../shared/data (default: $LEARN2DRIVE_DATA, "
        "else ../shared/data)",
    )
    x.add_argument(
        "--out", default="out/features", help="output folder for results.json and the figures"
    )
    x.add_argument("--trials", type=int, default=10, help="train/test draws per comparison")
    x.add_argument(
        "--features", default="hog,sift", help="comma-separated descriptors: hog and/or sift"
    )
    x.add_argument("--jobs", type=int, default=2, help="processes in parallel")
    x.add_argument("--seed", type=int, default=0, help="seed of every draw")
    x.add_argument(
        "--cars-test",
        default="test",
        help="where task A's test crops come from: test (GTI), train (disjoint KITTI/Extras "
        "crops, same source as training), or both, comma-separated",
    )
    x.add_argument(
        "--domain-video",
        action="append",
        metavar="FILE",
        help="a video the driving (cars-task) domain learns from; repeat for several; with "
        "--domain-frames, both kinds are used (default: "
        + ", ".join(_DRIVING_DEFAULT)
        + " under --data)",
    )
    x.add_argument(
        "--domain-frames",
        action="append",
        metavar="FOLDER",
        help="a folder of frames (name order) the driving domain learns from; repeat for "
        "several (default: none, the videos above)",
    )
    x.add_argument("--no-correspondence", action="store_true", help="skip task B")
    x.add_argument(
        "--raw-objective",
        action="store_true",
        help="score eq. 4.2 as printed, not divided by the mean between-set distance (the "
        "division tracks task accuracy better: docs/features_claim.md) (default: off)",
    )
    x.add_argument(
        "--reuse-searches",
        help="a previous results.json whose optimised parameters to reuse (default: search again)",
    )
    x.set_defaults(func=_experiment)

    r = fs.add_parser(
        "verdict",
        help="re-read an experiment's results.json: cross-domain verdict and figures",
        description="Re-reads the results.json of `features experiment`, prints the "
        "cross-domain verdict and, with --figures, draws the figures again.",
        epilog=example("learn2drive features verdict out/features/results.json --figures out/f"),
    )
    r.add_argument("results", help="a results.json written by `features experiment`")
    r.add_argument(
        "--figures", help="also write the figures into this folder (default: no figures)"
    )
    r.set_defaults(func=_verdict)


def _extract(args) -> int:
    checks.options(
        args,
        positional=_POSITIONAL,
        source=checks.input_path,
        output=checks.out_file,
        mask=checks.input_file,
        patch_size=checks.at_least(4),
        max_corners=checks.at_least(1),
    )

    params = features.TrackerParams(patch_size=args.patch_size, max_corners=args.max_corners)
    sets = features.patch_sets_from(
        args.source, params, mask_path=args.mask, pattern=args.pattern, progress=reporter("frames")
    )
    with outputs.atomic_path(args.output) as tmp:
        sets.save(tmp)
    print(f"{sets.n_sets} sets, {len(sets.set_ids)} patches -> {args.output}")
    print(json.dumps(sets.stats))
    return 0


def _search(args) -> int:
    checks.options(
        args,
        positional=_POSITIONAL,
        patch_sets=checks.input_file,
        output=checks.out_file,
        passes=checks.at_least(1),
        random=checks.at_least(1),
        sets=checks.at_least(2),
        per_set=checks.at_least(2),
        gamma=checks.nonnegative,
        jobs=checks.at_least(1),
        seed=checks.nonnegative,
    )

    sets = features.PatchSets.load(args.patch_sets)
    usable = sum(len(m) >= args.per_set for m in sets.set_members())
    if usable < 2:
        raise DataFormatError(
            args.patch_sets,
            f"only {usable} of its {sets.n_sets} patch sets have "
            f"--per-set {args.per_set} views; the objective needs two",
        )
    data = features.ObjectiveData.sample(
        sets,
        n_sets=args.sets,
        per_set=args.per_set,
        gamma=args.gamma,
        seed=args.seed,
        scale_invariant=args.scale_invariant,
    )
    r = features.search(
        args.feature,
        data,
        method=args.method,
        passes=args.passes,
        n_random=args.random,
        n_jobs=args.jobs,
        seed=args.seed,
        progress=reporter("settings"),
    )
    print(
        f"{args.feature}: objective {r.start_score:.5f} (defaults) -> {r.best_score:.5f}; "
        f"{len(r.history)} settings scored, {r.invalid} inconsistent skipped"
    )
    print(json.dumps(r.best))
    if args.output:
        write_result(args.output, to_jsonable(r.to_dict()), args, indent=1)
    return 0


def _sfm(args) -> int:
    checks.options(
        args,
        positional=_POSITIONAL,
        patch_sets=checks.input_file,
        sequence=checks.input_dir,
        tolerance=checks.positive,
    )

    a = features.check_patch_sets(
        features.PatchSets.load(args.patch_sets),
        features.load_reconstruction(args.sequence),
        tolerance=args.tolerance,
    )
    print(
        json.dumps(result_json(a.summary(), args), indent=1)
    )  # a fraction over no set: null, not NaN
    return 0


def _sift_check(args) -> int:
    checks.options(args, positional=_POSITIONAL, image=checks.input_file)
    import cv2

    img = cv2.imread(args.image, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise DataFormatError(args.image, "cannot decode image")
    print(
        json.dumps(result_json(features.opencv_agreement(img, source=args.image), args), indent=1)
    )
    return 0


def _experiment(args) -> int:
    checks.options(
        args,
        data=checks.input_dir,
        out=checks.out_dir,
        trials=checks.at_least(1),
        jobs=checks.at_least(1),
        seed=checks.nonnegative,
        reuse_searches=checks.input_file,
        domain_video=checks.input_file,
        domain_frames=checks.input_dir,
    )
    experiments, figures = features.experiments, features.figures

    feats = tuple(f.strip() for f in args.features.split(",") if f.strip())
    if not feats or set(feats) - {"hog", "sift"}:
        raise ParameterError(f"--features must name hog and/or sift (got {args.features!r})")
    cars = tuple(c.strip() for c in args.cars_test.split(",") if c.strip())
    if set(cars) - {"test", "train"}:
        raise ParameterError(f"--cars-test must list test and/or train (got {args.cars_test!r})")
    cfg = experiments.ExperimentConfig(
        data_root=str(args.data or io.shared_data_root()),
        n_trials=args.trials,
        features=feats,
        n_jobs=args.jobs,
        seed=args.seed,
        cars_test_from=cars,
        correspondence=not args.no_correspondence,
        reuse_searches=args.reuse_searches,
        scale_invariant=not args.raw_objective,
    )
    domain = [
        str(Path(p).resolve()) for p in (args.domain_video or []) + (args.domain_frames or [])
    ]
    if domain:
        cfg = dataclasses.replace(cfg, driving_sources=tuple(domain))
    result = experiments.chapter4(cfg, progress=reporter("frames"))
    out = Path(args.out)
    write_result(out / "results.json", to_jsonable(result.to_dict()), args, indent=1)
    for p in figures.save_all(result.comparisons, result.rotation, out):
        print(f"figure: {p}")
    print("Evaluation settings fixed before any test accuracy was computed (results.json:")
    print("declared_before_scoring); the claims of figs. 4.4, 4.5, 4.7 and 4.8:")
    print("\n".join(experiments.claim_sentences(result.claims)))
    print("\n".join(result.verdict))
    print(f"results: {out / 'results.json'}")
    return 0


def _verdict(args) -> int:
    checks.options(args, positional=_POSITIONAL, results=checks.input_file, figures=checks.out_dir)
    experiments, figures = features.experiments, features.figures

    try:
        result = json.loads(Path(args.results).read_text(), parse_constant=_no_constant)
    except (ValueError, UnicodeDecodeError) as exc:
        raise DataFormatError(args.results, f"not an experiment result: {exc}") from None
    _check_result(result, args.results)
    comparisons = [experiments.ComparisonResult.from_dict(c) for c in result["comparisons"]]
    try:
        lines = experiments.verdict(comparisons)
    except StopIteration:
        raise DataFormatError(
            args.results, "a comparison's table lacks its (own) or (other) row"
        ) from None
    except KeyError as exc:
        raise DataFormatError(
            args.results, f"a comparison has no table row or curve {exc}"
        ) from None
    print("\n".join(lines))
    if args.figures:
        rotation = result.get("rotation")
        if rotation is not None:
            rotation = experiments.RotationResult.from_dict(rotation)
        for p in figures.save_all(comparisons, rotation, args.figures):
            print(f"figure: {p}")
    return 0


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number a result may hold")


def _check_result(result, path) -> None:
    """The fields of a results.json that ``verdict`` and the figures read, with their types: a
    damaged or foreign file is refused naming the field, never a traceback or a NaN sentence."""

    def need(cond: bool, where: str, what: str) -> None:
        if not cond:
            raise DataFormatError(path, f"not an experiment result: {where} {what}")

    def numbers(value, where: str) -> None:
        need(
            isinstance(value, list)
            and len(value) > 0
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value),
            where,
            "must be a non-empty list of numbers",
        )

    need(
        isinstance(result, dict) and isinstance(result.get("comparisons"), list),
        "'comparisons'",
        "must be a list",
    )
    for i, c in enumerate(result["comparisons"]):
        at = f"comparisons[{i}]"
        need(isinstance(c, dict), at, "must be an object")
        for key in ("task", "feature"):
            need(isinstance(c.get(key), str), f"{at}.{key}", "must be a string")
        for key, fields in (
            ("table", ("grid", "accuracy_mean", "accuracy_std")),
            (
                "curves",
                (
                    "acc_vs_grid_mean",
                    "acc_vs_grid_std",
                    "acc_vs_examples_mean",
                    "acc_vs_examples_std",
                    "grids",
                    "examples",
                ),
            ),
        ):
            need(
                isinstance(c.get(key), list) and len(c[key]) > 0,
                f"{at}.{key}",
                "must be a non-empty list",
            )
            for j, row in enumerate(c[key]):
                name = "params" if key == "table" else "label"
                need(
                    isinstance(row, dict) and isinstance(row.get(name), str),
                    f"{at}.{key}[{j}]",
                    "must be an object with a name",
                )
                for f in fields:
                    if f == "grid":
                        need(
                            isinstance(row.get(f), int),
                            f"{at}.{key}[{j}].{f}",
                            "must be an integer",
                        )
                    elif key == "table":
                        need(
                            isinstance(row.get(f), (int, float))
                            and not isinstance(row.get(f), bool),
                            f"{at}.{key}[{j}].{f}",
                            "must be a number",
                        )
                    else:
                        numbers(row.get(f), f"{at}.{key}[{j}].{f}")
                if key == "curves":  # the figures plot each curve against its x values
                    need(
                        isinstance(row.get("examples_grid"), int),
                        f"{at}.curves[{j}].examples_grid",
                        "must be an integer",
                    )
                    for x, ys in (
                        ("grids", ("acc_vs_grid_mean", "acc_vs_grid_std")),
                        ("examples", ("acc_vs_examples_mean", "acc_vs_examples_std")),
                    ):
                        need(
                            all(len(row[y]) == len(row[x]) for y in ys),
                            f"{at}.curves[{j}].{x}",
                            "and its accuracies must have the same length",
                        )
    if "rotation" in result:
        rot = result["rotation"]
        need(
            isinstance(rot, dict) and isinstance(rot.get("curves"), dict),
            "'rotation'",
            "must hold curves",
        )
        numbers(rot.get("angles_deg"), "rotation.angles_deg")
        for label, c in rot["curves"].items():
            need(
                isinstance(c, dict) and isinstance(c.get("rotation_invariant"), bool),
                f"rotation.curves[{label!r}]",
                "must be an object with rotation_invariant true or false",
            )
            for f in ("mean", "std"):
                numbers(c.get(f), f"rotation.curves[{label!r}].{f}")
                need(
                    len(c[f]) == len(rot["angles_deg"]),
                    f"rotation.curves[{label!r}].{f}",
                    "must have one value per angle",
                )
