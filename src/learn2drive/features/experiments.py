"""The experiments of thesis ch. 4 as functions from data to result objects (no printing, no plots).

* :func:`domain_patch_sets` / :func:`endoscopy_evaluation` -- patch sets of both domains (cached);
  task B's SfM point sets and the tracked sets kept for optimisation.
* :func:`sfm_agreement` -- do the endoscopy patch sets agree with the SfM reconstruction?
* :func:`optimise_per_domain` -- the eq. 4.2 search of each feature on each domain (table 4.1).
* :func:`compare_parameters` -- the five parameter choices on tasks A and B (figs. 4.4, 4.5, 4.7,
  4.8), judged in plain sentences by :func:`verdict`.
* :func:`rotation_analysis` -- SIFT descriptor change vs rotation, eq. 4.3 (fig. 4.9).
* :func:`graffiti_check` -- matching on the graffiti pair with its ground-truth homography.
* :func:`chapter4` -- all of them, as one :class:`Chapter4Result` (``to_dict``: results.json).

Patch sets are cached under ``cache_dir`` (keyed by source and tracker settings; by default
:func:`learn2drive.cache.cache_dir` ``("features")``), never in the repository.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from learn2drive import cache, outputs
from learn2drive.errors import DataFormatError
from learn2drive.features import sift
from learn2drive.features.evaluation import (
    Comparison,
    TaskData,
    cars_task,
    correspondence_task,
    curves,
    graffiti_matching,
    read_homography,
    rotation_scores,
    test_set_score,
)
from learn2drive.features.objective import ObjectiveData, feature_params
from learn2drive.features.patchsets import PatchSets, TrackerParams, patch_sets_from, read_mask
from learn2drive.features.search import SPACES, THESIS_HOG_LENGTH, hog_space, per_parameter, search
from learn2drive.features.sfm import (
    check_patch_sets,
    load_reconstruction,
    near_any,
    point_patch_sets,
)
from learn2drive.progress import Progress

log = logging.getLogger(__name__)


#: Every driving video with tracks in the shared data (the 6 still test images have none).
DRIVING_SOURCES = ("video/driving/solidWhiteRight.mp4", "video/driving/test_video.mp4")


@dataclass(frozen=True)
class ExperimentConfig:
    """Sizes of every stage; the defaults finish in minutes on 2 cores."""

    data_root: str
    # the driving domain's videos / frame folders (relative to data_root unless absolute)
    driving_sources: tuple[str, ...] = DRIVING_SOURCES
    cache_dir: str = field(default_factory=lambda: str(cache.cache_dir("features")))
    features: tuple[str, ...] = ("hog", "sift")
    tracker: TrackerParams = TrackerParams()
    objective_sets: int = 400
    objective_per_set: int = 10
    gamma: float = 1.0
    # divide eq. 4.2 by the mean between-set distance: the raw value follows the descriptor's
    # element size, not its discrimination (docs/features_claim.md)
    scale_invariant: bool = True
    passes: int = 2
    # HOG geometries searched: only those of this descriptor length (the thesis's 36; None: all)
    hog_length: int | None = THESIS_HOG_LENGTH
    n_trials: int = 10
    cars_pool_per_class: int = 200
    cars_test_from: tuple[str, ...] = ("test",)  # "test": GTI crops; "train": disjoint KITTI crops
    correspondence: bool = True
    sfm_extend: int = 60  # task B: frames before / after an SfM point's matches where it is viewed
    sfm_points: int = 60  # task B: SfM points drawn (its trials draw 20 of them each)
    reuse_searches: str | None = None  # a previous results.json: take its optimised parameters
    grids: tuple[int, ...] = (1, 2, 4, 6)
    best_search_trials: int = 3
    best_search_grid: int = 2
    n_jobs: int = 2
    seed: int = 0

    def driving_paths(self) -> list[Path]:
        return [Path(self.data_root) / s for s in self.driving_sources]

    def paths(self) -> dict:
        root = Path(self.data_root)
        return {
            **{f"driving {i + 1}": p for i, p in enumerate(self.driving_paths())},
            "endoscopy": root / "video" / "endoscopy" / "seq1",
            "vehicles": root / "images" / "vehicles",
            "opencv": root / "video" / "opencv",
        }


# -- patch sets ------------------------------------------------------------------------------------


def cached_patch_sets(
    source, params: TrackerParams, cache_dir, *, mask_path=None, pattern: str = "*", progress=None
) -> PatchSets:
    """Patch sets of ``source``, from the cache when the same source and settings were extracted
    before."""
    key = json.dumps(
        [str(Path(source).resolve()), asdict(params), str(mask_path), pattern], sort_keys=True
    )
    path = (
        Path(cache_dir)
        / f"patchsets-{Path(source).stem}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.npz"
    )
    if path.exists():
        return PatchSets.load(path)
    sets = patch_sets_from(source, params, mask_path=mask_path, pattern=pattern, progress=progress)
    with outputs.atomic_path(path) as tmp:
        sets.save(tmp)
    return sets


def domain_patch_sets(cfg: ExperimentConfig, progress=None) -> dict[str, PatchSets]:
    """The patch sets of the driving sources (each tracked on its own, then pooled) and of the
    endoscopy sequence (inside its mask)."""
    p = cfg.paths()
    endo = p["endoscopy"]
    driving = [
        cached_patch_sets(src, cfg.tracker, cfg.cache_dir, progress=progress)
        for src in cfg.driving_paths()
    ]
    return {
        "driving": PatchSets.concat(driving),
        "endoscopy": cached_patch_sets(
            endo,
            cfg.tracker,
            cfg.cache_dir,
            mask_path=endo / "undistorted_mask.png",
            pattern="*.jpg",
            progress=progress,
        ),
    }


def endoscopy_evaluation(
    cfg: ExperimentConfig, tracked: PatchSets
) -> tuple[PatchSets, np.ndarray, dict]:
    """Task B's sets and the tracked sets left for optimisation.

    Task B's sets are ``cfg.sfm_points`` SfM points drawn from those seen in views seconds apart
    (:func:`learn2drive.features.sfm.point_patch_sets`, ``cfg.sfm_extend``); every tracked set with
    a view within a patch of one of them in the same frame is kept out of the optimisation, so the
    optimisation never sees the evaluation's physical points there."""
    endo = cfg.paths()["endoscopy"]
    rec = load_reconstruction(endo)
    first = cv2.imread(str(sorted(endo.glob("*.jpg"))[0]))
    mask = read_mask(endo / "undistorted_mask.png", first.shape)
    size = int(tracked.patches.shape[1])
    every = point_patch_sets(endo, rec, mask, patch_size=size, extend=cfg.sfm_extend)
    rng = np.random.default_rng(cfg.seed)
    keep = np.sort(rng.choice(every.n_sets, min(cfg.sfm_points, every.n_sets), replace=False))
    points = every.subset(keep)
    near = near_any(tracked, points, size)
    optimise = np.setdiff1d(np.arange(tracked.n_sets), near)
    summary = {
        "sfm_points_eligible": every.n_sets,
        "evaluation_points": points.n_sets,
        "evaluation_views": int(len(points.set_ids)),
        "evaluation_median_frame_span": float(
            np.median([np.ptp(points.frame_ids[m]) for m in points.set_members()])
        ),
        "optimisation_sets": int(len(optimise)),
        "tracked_sets_near_evaluation_points": int(len(near)),
    }
    return points, optimise, summary


def sfm_agreement(endoscopy_dir, sets: PatchSets) -> dict:
    """How well the endoscopy patch sets agree with the sequence's SfM reconstruction (JSON)."""
    return check_patch_sets(sets, load_reconstruction(endoscopy_dir)).summary()


# -- the searches (eq. 4.2, table 4.1) -------------------------------------------------------------


def objective_data(
    cfg: ExperimentConfig, sets: dict[str, PatchSets], optimisation_sets
) -> dict[str, ObjectiveData]:
    """The eq. 4.2 sample of each domain; endoscopy's from its optimisation sets only."""
    common = dict(
        n_sets=cfg.objective_sets,
        per_set=cfg.objective_per_set,
        gamma=cfg.gamma,
        seed=cfg.seed,
        scale_invariant=cfg.scale_invariant,
    )
    return {
        "driving": ObjectiveData.sample(sets["driving"], **common),
        "endoscopy": ObjectiveData.sample(sets["endoscopy"], set_ids=optimisation_sets, **common),
    }


@dataclass
class DomainSearches:
    """The optimised parameters of each (feature, domain), and each search's summary as results.json
    holds it under ``searches`` (``"feature/domain"``; a reused one names its file in
    ``reused_from``)."""

    best: dict[tuple[str, str], dict]
    summaries: dict[str, dict]


def optimise_per_domain(
    cfg: ExperimentConfig,
    objective: dict[str, ObjectiveData],
    previous: dict | None = None,
) -> DomainSearches:
    """Search each of ``cfg.features`` on each domain's objective, or take the optimised parameters
    from ``previous`` (:func:`read_reused_searches`) where it has them."""
    previous = previous or {}
    out = DomainSearches({}, {})
    for feature in cfg.features:
        for domain, data in objective.items():
            key = f"{feature}/{domain}"
            if key in previous:
                out.best[(feature, domain)] = previous[key]["best"]
                out.summaries[key] = {**previous[key], "reused_from": cfg.reuse_searches}
                log.info(f"search {feature} on {domain}: reused {out.best[(feature, domain)]}")
                continue
            space = hog_space(cfg.hog_length) if feature == "hog" else None
            r = search(
                feature, data, space=space, passes=cfg.passes, n_jobs=cfg.n_jobs, seed=cfg.seed
            )
            out.best[(feature, domain)] = r.best
            out.summaries[key] = {k: v for k, v in r.to_dict().items() if k != "history"}
            log.info(
                f"search {feature} on {domain}: {r.best} objective {r.start_score:.4f} -> "
                f"{r.best_score:.4f}"
            )
    return out


def read_reused_searches(path) -> dict:
    """The searches of a previous results.json, each one's optimised parameters checked: a damaged
    or foreign file is refused, naming it, before any work rather than after the patch sets are
    built."""

    def no_constant(name):
        raise ValueError(f"{name} is not a parameter value")

    try:
        searches = json.loads(Path(path).read_text(), parse_constant=no_constant)["searches"]
    except (ValueError, KeyError, TypeError) as exc:
        raise DataFormatError(path, f"not a results.json with 'searches': {exc}") from None
    if not isinstance(searches, dict):
        raise DataFormatError(path, "'searches' must be an object")
    for key, entry in searches.items():
        if not (isinstance(entry, dict) and isinstance(entry.get("best"), dict)):
            raise DataFormatError(path, f"searches[{key!r}] has no 'best' parameters")
        try:
            feature_params(key.split("/")[0], entry["best"])
        except (TypeError, ValueError) as exc:  # ParameterError is a ValueError
            raise DataFormatError(path, f"searches[{key!r}]: {exc}") from None
    return searches


# -- the two tasks (figs. 4.4, 4.5, 4.7, 4.8) ------------------------------------------------------


@dataclass
class AccuracyCurves:
    """One parameter choice's accuracy, mean and std over trials, against descriptors per image
    (``grids``, all examples) and against training examples per class (at ``examples_grid``)."""

    label: str
    grids: list[int]
    acc_vs_grid_mean: list[float]
    acc_vs_grid_std: list[float]
    examples: list[int]
    examples_grid: int
    acc_vs_examples_mean: list[float]
    acc_vs_examples_std: list[float]
    feature: str = ""
    params: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict) -> AccuracyCurves:
        """From a results.json curve (``feature`` and ``params`` optional: the figures do not read
        them)."""
        names = [f.name for f in dataclasses.fields(cls)]
        return cls(**{k: d[k] for k in names if k in d})

    def to_dict(self) -> dict:
        """The results.json layout (that of
        :meth:`learn2drive.features.evaluation.Curves.to_dict`)."""
        keys = ("label", "feature", "params", "grids", "acc_vs_grid_mean", "acc_vs_grid_std")
        keys += ("examples", "examples_grid", "acc_vs_examples_mean", "acc_vs_examples_std")
        return {k: getattr(self, k) for k in keys}


@dataclass
class ComparisonResult:
    """One task x one feature: each parameter choice's curves, and the table of their accuracy at
    the finest grid with all examples (rows: task, feature, params, grid, accuracy_mean,
    accuracy_std)."""

    task: str
    feature: str
    table: list[dict]
    curves: list[AccuracyCurves]

    @classmethod
    def of(cls, comparison: Comparison) -> ComparisonResult:
        curves_ = [AccuracyCurves.from_dict(c.to_dict()) for c in comparison.curves.values()]
        return cls(comparison.task, comparison.feature, comparison.table(), curves_)

    @classmethod
    def from_dict(cls, d: dict) -> ComparisonResult:
        curves_ = [AccuracyCurves.from_dict(c) for c in d["curves"]]
        return cls(d["task"], d["feature"], d["table"], curves_)

    def to_dict(self) -> dict:
        return {
            "task": self.task,
            "feature": self.feature,
            "table": self.table,
            "curves": [c.to_dict() for c in self.curves],
        }


def tasks(cfg: ExperimentConfig, endoscopy: PatchSets, held_out) -> list[tuple[TaskData, str, str]]:
    """Each task with its own domain and the other: task A (cars, from each of
    ``cfg.cars_test_from``) is the driving domain's, task B (correspondence of the held-out
    endoscopy sets) the endoscopy domain's."""
    out = [
        (
            cars_task(
                cfg.paths()["vehicles"],
                n_trials=cfg.n_trials,
                pool_per_class=cfg.cars_pool_per_class,
                test_from=src,
                seed=cfg.seed,
            ),
            "driving",
            "endoscopy",
        )
        for src in cfg.cars_test_from
    ]
    if cfg.correspondence:
        task = correspondence_task(endoscopy, held_out, n_trials=cfg.n_trials, seed=cfg.seed)
        out.append((task, "endoscopy", "driving"))
    return out


def compare_parameters(
    cfg: ExperimentConfig,
    task_list: list[tuple[TaskData, str, str]],
    optimised: dict[tuple[str, str], dict],
) -> list[ComparisonResult]:
    """On each task and feature, the curves of five parameter choices: optimised on the task's own
    domain, on the other, library defaults, and the approximate best and worst of a per-parameter
    search scored on the task's test set itself."""
    out = []
    for task, own, other in task_list:
        for feature in cfg.features:
            quick = (task.restrict(cfg.best_search_trials), cfg.best_search_grid)
            best = search(
                feature,
                quick,
                space=per_parameter(SPACES[feature]),
                passes=1,
                score=test_set_score,
                n_jobs=cfg.n_jobs,
            )
            worst_params, _ = best.worst()
            choices = {
                f"optimised on {own} (own)": optimised[(feature, own)],
                f"optimised on {other} (other)": optimised[(feature, other)],
                "library defaults": {},
                "approx. best (test set)": best.best,
                "approx. worst (test set)": worst_params,
            }
            comp = Comparison(task.name, feature)
            for label, params in choices.items():
                comp.curves[label] = curves(task, feature, params, label, grids=cfg.grids)
            out.append(ComparisonResult.of(comp))
            log.info(
                f"{task.name}/{feature}: "
                + "; ".join(
                    f"{r['params']} {r['accuracy_mean']:.3f}±{r['accuracy_std']:.3f}"
                    for r in out[-1].table
                )
            )
    return out


def _curve_summary(curve: AccuracyCurves) -> tuple[float, float]:
    """Mean accuracy over every point of both curves (grids and example counts), and the mean
    std."""
    means = curve.acc_vs_grid_mean + curve.acc_vs_examples_mean
    stds = curve.acc_vs_grid_std + curve.acc_vs_examples_std
    return float(np.mean(means)), float(np.mean(stds))


def verdict(comparisons: list[ComparisonResult]) -> list[str]:
    """Plain sentences: per task and feature, does own-domain beat other-domain and defaults?
    Judged at the finest grid with all examples (the tables) and over the whole curves (where the
    finest grid saturates, the smaller grids and fewer examples still separate the choices)."""
    lines = []
    for c in comparisons:
        rows = {r["params"]: r for r in c.table}
        curves_by = {cv.label: cv for cv in c.curves}
        own_key = next(k for k in rows if k.endswith("(own)"))
        other_key = next(k for k in rows if k.endswith("(other)"))
        for name, key in (("other-domain", other_key), ("defaults", "library defaults")):
            for where, (om, os_), (rm, rs) in (
                (
                    f"grid {rows[own_key]['grid']}",
                    (rows[own_key]["accuracy_mean"], rows[own_key]["accuracy_std"]),
                    (rows[key]["accuracy_mean"], rows[key]["accuracy_std"]),
                ),
                (
                    "whole curves",
                    _curve_summary(curves_by[own_key]),
                    _curve_summary(curves_by[key]),
                ),
            ):
                diff = om - rm
                sep = "beyond" if abs(diff) > max(os_, rs) else "within"
                word = "beats" if diff > 0 else ("ties" if diff == 0 else "DOES NOT beat")
                lines.append(
                    f"{c.task}/{c.feature} ({where}): own-domain {om:.3f}±{os_:.3f} {word} {name} "
                    f"{rm:.3f}±{rs:.3f} (difference {diff:+.3f}, {sep} one std)"
                )
    return lines


#: The thesis's figure of each (task, feature), and whether it claims own beats the defaults too.
FIGURES = {
    ("cars", "hog"): ("4.4", True),
    ("correspondence", "hog"): ("4.5", False),
    ("cars", "sift"): ("4.7", True),
    ("correspondence", "sift"): ("4.8", False),
}


def claims(comparisons: list[ComparisonResult]) -> list[dict]:
    """One row per thesis figure: own / other / defaults accuracy (mean, std at the finest grid
    with all examples) and whether the figure's claim holds -- own-domain above the other domain's
    (and, on the cars task, above the defaults: issue #21's reading of fig. 4.7, applied to HOG
    too) by more than the larger of the two error bars (one std over trials)."""
    out = []
    for c in comparisons:
        if (c.task, c.feature) not in FIGURES:
            continue
        figure, vs_defaults = FIGURES[(c.task, c.feature)]
        rows = {r["params"]: r for r in c.table}
        pick = {
            "own": next(r for k, r in rows.items() if k.endswith("(own)")),
            "other": next(r for k, r in rows.items() if k.endswith("(other)")),
            "defaults": rows["library defaults"],
        }
        failed = [
            name
            for name in (("other", "defaults") if vs_defaults else ("other",))
            if pick["own"]["accuracy_mean"] - pick[name]["accuracy_mean"]
            <= max(pick["own"]["accuracy_std"], pick[name]["accuracy_std"])
        ]
        out.append(
            {
                "figure": figure,
                "task": c.task,
                "feature": c.feature,
                **{f"{k}_mean": v["accuracy_mean"] for k, v in pick.items()},
                **{f"{k}_std": v["accuracy_std"] for k, v in pick.items()},
                "grid": pick["own"]["grid"],
                "holds": not failed,
                "fails_against": failed,
            }
        )
    return sorted(out, key=lambda r: r["figure"])


def claim_sentences(rows: list[dict]) -> list[str]:
    """The rows of :func:`claims` in plain words."""
    out = []
    for r in rows:

        def fmt(k):
            return f"{r[k + '_mean']:.3f}±{r[k + '_std']:.3f}"

        against = "the other domain's" + (" and the defaults" if r["task"] == "cars" else "")
        head = (
            f"Fig. {r['figure']} ({r['feature'].upper()}, {r['task']}): own {fmt('own')}, "
            f"other {fmt('other')}, defaults {fmt('defaults')} (grid {r['grid']}): "
        )
        if r["holds"]:
            out.append(head + f"HOLDS: own beats {against} by more than the error bars.")
        else:
            out.append(
                head
                + "DOES NOT HOLD: own is not above "
                + " nor ".join(
                    "the other domain's" if n == "other" else "the defaults"
                    for n in r["fails_against"]
                )
                + " by more than the error bars."
            )
    return out


def declared_settings(cfg: ExperimentConfig) -> dict:
    """The evaluation's settings, fixed by the configuration before any test accuracy is computed
    (:func:`chapter4` logs them and records them first); nothing in them is chosen from a test
    score. The 'approx. best / worst (test set)' curves alone are chosen on the test set, as in
    the thesis, and are never part of a claim."""
    return {
        "fixed_before_scoring": True,
        "n_trials": cfg.n_trials,
        "grids": list(cfg.grids),
        "seed": cfg.seed,
        "cars": {
            "train": "train/ (KITTI cars, Extras background)",
            "test_from": list(cfg.cars_test_from),
            "per_class": 100,
            "pool_per_class": cfg.cars_pool_per_class,
        },
        "correspondence": {
            "n_way": 20,
            "per_set": 20,
            "train_test": "10 / 10",
            "sfm_points": cfg.sfm_points,
            "views": f"SfM points, {cfg.sfm_extend} frames either side of their matches",
        }
        if cfg.correspondence
        else None,
        "objective": {
            "sets": cfg.objective_sets,
            "per_set": cfg.objective_per_set,
            "gamma": cfg.gamma,
            "scale_invariant": cfg.scale_invariant,
            "hog_length": cfg.hog_length,
            "passes": cfg.passes,
        },
        "driving_sources": list(cfg.driving_sources),
    }


# -- rotation (eq. 4.3, fig. 4.9) and the graffiti pair --------------------------------------------


@dataclass
class RotationCurve:
    """Eq. 4.3 change of one parameter choice's descriptor per angle: mean and std over frames."""

    rotation_invariant: bool
    mean: list[float]
    std: list[float]
    ori_bins: int | None = None  # None: not recorded (the figure does not read it)

    def to_dict(self) -> dict:
        bins = {} if self.ori_bins is None else {"ori_bins": self.ori_bins}
        return {
            "rotation_invariant": self.rotation_invariant,
            **bins,
            "mean": self.mean,
            "std": self.std,
        }


@dataclass
class RotationResult:
    """SIFT descriptor change vs rotation about the endoscope circle's centre, per parameter
    choice."""

    angles_deg: list[int]
    curves: dict[str, RotationCurve]
    frames: list[str] = field(default_factory=list)
    centre: tuple[float, float] | None = None

    @classmethod
    def from_dict(cls, d: dict) -> RotationResult:
        """From results.json's ``rotation`` (``frames`` and ``centre`` optional: not plotted)."""
        centre = tuple(d["centre"]) if d.get("centre") is not None else None
        curves_ = {
            label: RotationCurve(c["rotation_invariant"], c["mean"], c["std"], c.get("ori_bins"))
            for label, c in d["curves"].items()
        }
        return cls(d["angles_deg"], curves_, list(d.get("frames", [])), centre)

    def to_dict(self) -> dict:
        return {
            "frames": self.frames,
            "centre": self.centre,
            "angles_deg": self.angles_deg,
            "curves": {label: c.to_dict() for label, c in self.curves.items()},
        }


def rotation_analysis(endoscopy_dir, params_by_label: dict, *, step: int = 50) -> RotationResult:
    """Eq. 4.3 on every ``step``-th endoscopy frame (skipping the first two), rotated about the
    circle's centre."""
    files = sorted(Path(endoscopy_dir).glob("*.jpg"))[2 * step :: step]
    images = [cv2.imread(str(f)) for f in files]
    mask = read_mask(Path(endoscopy_dir) / "undistorted_mask.png", images[0].shape)
    ys, xs = np.nonzero(mask)
    centre = (float(xs.mean()), float(ys.mean()))
    angles = list(range(0, 181, 10))
    out = RotationResult(angles, {}, [f.name for f in files], centre)
    for label, p in params_by_label.items():
        s = rotation_scores(images, centre, p, angles=angles)
        out.curves[label] = RotationCurve(
            bool(p.rotation_invariant), s.mean(1).tolist(), s.std(1).tolist(), int(p.ori_bins)
        )
    return out


def graffiti_check(opencv_dir, params_by_label: dict) -> dict:
    """Matches, correct matches and precision of each SIFT choice (and OpenCV's own) on the graffiti
    pair graf1 / graf3, judged by its ground-truth homography."""
    o = Path(opencv_dir)
    g1, g3 = cv2.imread(str(o / "graf1.png")), cv2.imread(str(o / "graf3.png"))
    return graffiti_matching(g1, g3, read_homography(o / "H1to3p.xml"), params_by_label)


def sift_agreement(opencv_dir) -> dict:
    """Correlation of this project's SIFT with OpenCV's on graf1's keypoints."""
    g1 = cv2.imread(str(Path(opencv_dir) / "graf1.png"))
    return sift.opencv_agreement(cv2.cvtColor(g1, cv2.COLOR_BGR2GRAY))


# -- the whole chapter -----------------------------------------------------------------------------


@dataclass
class Chapter4Result:
    """Everything :func:`chapter4` measured. ``patch_sets`` (per domain: sets, patches, tracking
    stats), ``endoscopy_split``, ``sfm``, ``searches``, ``graffiti`` and ``sift_vs_opencv`` are the
    JSON-ready summaries of the stages that make them; rotation, graffiti and the SIFT check are
    None without SIFT among the features."""

    config: ExperimentConfig
    patch_sets: dict[str, dict]
    endoscopy_split: dict[str, int]
    sfm: dict
    searches: dict[str, dict]
    comparisons: list[ComparisonResult]
    verdict: list[str]
    rotation: RotationResult | None = None
    graffiti: dict | None = None
    sift_vs_opencv: dict | None = None
    declared: dict = field(default_factory=dict)
    claims: list[dict] = field(default_factory=list)

    def comparison(self, task: str, feature: str) -> ComparisonResult:
        return next(c for c in self.comparisons if c.task == task and c.feature == feature)

    def to_dict(self) -> dict:
        """The results.json layout."""
        out = {
            "config": asdict(self.config),
            "patch_sets": self.patch_sets,
            "endoscopy_split": self.endoscopy_split,
            "sfm": self.sfm,
            "searches": self.searches,
            "comparisons": [c.to_dict() for c in self.comparisons],
            "verdict": self.verdict,
            "declared_before_scoring": self.declared,
            "claims": self.claims,
        }
        if self.rotation is not None:
            out["rotation"] = self.rotation.to_dict()
        for key in ("graffiti", "sift_vs_opencv"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out


def chapter4(cfg: ExperimentConfig, *, progress: Progress | None = None) -> Chapter4Result:
    """The chapter-4 experiment end to end: patch sets, searches, both tasks, rotation, graffiti,
    SfM check. ``progress`` follows the frames tracked; each stage's outcome is logged."""
    paths = cfg.paths()
    for name, path in paths.items():
        if not path.exists():
            raise DataFormatError(path, f"{name} data not found")
    previous = read_reused_searches(cfg.reuse_searches) if cfg.reuse_searches else {}
    sets = domain_patch_sets(cfg, progress)
    points, optimise, split = endoscopy_evaluation(cfg, sets["endoscopy"])
    log.info(
        f"patch sets: driving {sets['driving'].n_sets}, endoscopy {sets['endoscopy'].n_sets} "
        f"({len(optimise)} for optimisation); task B: {points.n_sets} SfM points"
    )
    sfm = sfm_agreement(paths["endoscopy"], sets["endoscopy"])
    log.info(f"SfM agreement: {sfm}")
    searches = optimise_per_domain(cfg, objective_data(cfg, sets, optimise), previous)
    declared = declared_settings(cfg)
    log.info(f"evaluation settings, fixed before any test accuracy: {json.dumps(declared)}")
    comparisons = compare_parameters(
        cfg, tasks(cfg, points, np.arange(points.n_sets)), searches.best
    )
    result = Chapter4Result(
        config=cfg,
        patch_sets={
            d: {"sets": s.n_sets, "patches": int(len(s.set_ids)), "stats": s.stats}
            for d, s in sets.items()
        },
        endoscopy_split=split,
        sfm=sfm,
        searches=searches.summaries,
        comparisons=comparisons,
        verdict=verdict(comparisons),
        declared=declared,
        claims=claims(comparisons),
    )
    if "sift" in cfg.features:
        on = {
            d: feature_params("sift", searches.best[("sift", d)]) for d in ("endoscopy", "driving")
        }
        result.rotation = rotation_analysis(
            paths["endoscopy"],
            {
                "library defaults": sift.SiftParams(),
                "optimised on endoscopy": on["endoscopy"],
                "optimised on driving": on["driving"],
            },
        )
        result.graffiti = graffiti_check(
            paths["opencv"],
            {
                "ours, defaults": sift.SiftParams(),
                "ours, optimised on endoscopy": on["endoscopy"],
                "ours, optimised on driving": on["driving"],
            },
        )
        result.sift_vs_opencv = sift_agreement(paths["opencv"])
        log.info(f"graffiti: {result.graffiti}")
    return result
