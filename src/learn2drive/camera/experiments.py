"""The thesis's camera experiments (5.6) as functions returning plain results; no printing, no
plots.

Train on ``train/`` (the lidar-derived KITTI car crops and the Extras negatives), test on ``test/``
(the hand-labelled GTI crops); the two are never mixed, and the GTI video frames are never split.
Scores are per class and their mean ("mean per-class accuracy", the thesis's "Mean" column).

The codebook is unsupervised: it is always fitted on the descriptors of the training crops only (all
of them, labels unused), so a smaller training subset for the learning curve still shares one
codebook.

Every experiment uses the steps of :meth:`StudentConfig.pipeline` (the student that ``camera train``
saves and ``camera predict`` loads), fitted step by step so that descriptors and image vectors are
computed once and cached for all the rows, sizes or noise rates that share them: the descriptor step
makes the training set (:meth:`.DescriptorExtractor.keypoint_windows`, cached), the codebook and
coding steps the vectors (cached), the classifier step is fitted per run. The numbers are those
of ``pipeline().fit(train crops)`` / ``.predict(test crops)`` (tests/camera/test_pipeline.py).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import numpy as np

from learn2drive import outputs
from learn2drive.camera.classifiers import CLASSIFIERS, make_classifier
from learn2drive.camera.codebook import THESIS_K, Codebook
from learn2drive.camera.coding import CODINGS, PyramidCoder
from learn2drive.camera.dataset import CropSet, cache_dir, extract_cached, load_crops
from learn2drive.camera.descriptors import DESCRIPTORS, DETECTORS, DescriptorExtractor, FeatureSet
from learn2drive.camera.pooling import MirrorPyramidCoder
from learn2drive.camera.student import StudentPipeline
from learn2drive.errors import ParameterError


@dataclasses.dataclass(frozen=True)
class StudentConfig:
    """One camera student: descriptors, codebook size K, coding, classifier (see
    :data:`PRESETS`)."""

    detector: str = "dense"
    descriptor: str = "rootsift"
    sizes: tuple[float, ...] = (
        16.0,
        24.0,
        32.0,
    )  # dense KeyPoint sizes, px (a descriptor spans 6 x size)
    K: int = 1000
    coding: str = "triangle"
    power: float = 1.0  # 0.5: square-rooted (Hellinger) histograms
    classifier: str = "hik_map"
    C: float | None = None
    gamma_scale: float = 1.0  # the cubic SVM's gamma is this times 1 / (5K * var X)
    mirror: bool = False  # add mirrored training crops (doubles the training set)
    augment: bool = (
        False  # the mirrored crops also go through descriptors.augment (seeded by ``seed``)
    )
    smooth: float | None = None  # Gaussian blur sigma (px) of every crop before its descriptors
    equalize: bool = False  # CLAHE of every crop before its descriptors
    symmetric: bool = False  # mirror-symmetric pooling (pooling.MirrorPyramidCoder; dense only)
    reframe: bool = False  # add a descriptors.reframe copy of every training crop (seeded by seed)
    mirror_codebook: bool = False  # Codebook(mirror=True): closed under the mirror (K even)
    batched: bool = False  # every crop's dense SIFT by the BLAS transform_batched, not OpenCV
    codebook_descriptors: int = 300_000
    codebook_epochs: int = 20  # MiniBatchKMeans passes over the codebook descriptors
    seed: int = 0

    def __post_init__(self):
        if self.detector not in DETECTORS or self.descriptor not in DESCRIPTORS:
            raise ParameterError(
                f"detector must be one of {DETECTORS} and descriptor one of {DESCRIPTORS}"
            )
        if self.coding not in CODINGS:
            raise ParameterError(f"coding must be one of {CODINGS}, not {self.coding!r}")
        if self.classifier not in CLASSIFIERS:
            raise ParameterError(
                f"classifier must be one of {CLASSIFIERS}, not {self.classifier!r}"
            )
        if int(self.K) < 2 or self.codebook_descriptors < self.K:
            raise ParameterError(f"K must be >= 2 and codebook_descriptors >= K, got K={self.K}")
        if self.symmetric and (self.detector != "dense" or self.mirror):
            raise ParameterError(
                "symmetric pooling needs the upright dense grid and makes the mirrored training "
                "crops copies: use it with detector='dense' and mirror=False"
            )
        if self.mirror_codebook and int(self.K) % 2:
            raise ParameterError(f"a mirror-closed codebook needs an even K, got K={self.K}")
        if self.batched and self.detector != "dense":
            raise ParameterError("batched descriptors are the dense grid's: use detector='dense'")
        if self.augment and not self.mirror:
            raise ParameterError(
                "augment applies to the mirrored training crops: it needs mirror=True"
            )

    @property
    def label(self) -> str:
        c = "" if self.C is None else f", C={self.C:g}"
        c += "" if self.gamma_scale == 1 else f", gamma x{self.gamma_scale:g}"
        m = ", +augmented mirror" if self.augment else ", +mirror" if self.mirror else ""
        p = "" if self.power == 1 else f", power {self.power:g}"
        p += ", mirror-symmetric pooling" if self.symmetric else ""
        m += ", +reframed copies" if self.reframe else ""
        m += ", mirror-closed codebook" if self.mirror_codebook else ""
        m += ", BLAS dense SIFT" if self.batched else ""
        pre = (f", smooth {self.smooth:g} px" if self.smooth else "") + (
            ", CLAHE" if self.equalize else ""
        )
        if self.detector == "dense" and tuple(self.sizes) != (16.0, 24.0, 32.0):
            pre = f" {'/'.join(f'{x:g}' for x in self.sizes)} px" + pre
        return (
            f"{self.classifier}, K={self.K}, {self.coding}{p}, "
            f"{self.detector} {self.descriptor}{pre}{c}{m}"
        )

    def extractor(self, **kw) -> DescriptorExtractor:
        if self.detector == "dense":  # keypoint sizes only matter on the dense grid
            kw.setdefault("sizes", tuple(self.sizes))
        if self.smooth is not None:
            kw.setdefault("smooth", self.smooth)
        if self.equalize:
            kw.setdefault("equalize", True)
        if self.batched:
            kw.setdefault("batched", True)
        return DescriptorExtractor(detector=self.detector, descriptor=self.descriptor, **kw)

    def codebook(self) -> Codebook:
        return Codebook(
            n_clusters=self.K,
            max_descriptors=self.codebook_descriptors,
            max_iter=self.codebook_epochs,
            random_state=self.seed,
            mirror=self.mirror_codebook,
        )

    def encoding_key(self) -> tuple:
        """Settings that decide the image vectors (configurations equal here share one encoding)."""
        return (
            self.detector,
            self.descriptor,
            tuple(self.sizes),
            self.smooth,
            self.equalize,
            self.mirror,
            self.augment,
            self.K,
            self.coding,
            self.power,
            self.symmetric,
            self.reframe,
            self.mirror_codebook,
            self.batched,
            self.codebook_descriptors,
            self.codebook_epochs,
            self.seed,
        )

    def coder(self) -> PyramidCoder:
        """The coding step: :class:`.PyramidCoder`, or :class:`.MirrorPyramidCoder` when
        ``symmetric``."""
        cls = MirrorPyramidCoder if self.symmetric else PyramidCoder
        return cls(coding=self.coding, power=self.power)

    def pipeline(self) -> StudentPipeline:
        """The whole student, unfitted: windows (image arrays or paths) -> car (1) / non-car (0).
        Its ``fit(windows, labels)`` adds the mirror images (``mirror``, augmented with ``augment``)
        and the reframed copies (``reframe``) and drops the windows without keypoints itself."""
        augment_seed = self.seed if self.augment else None
        reframe_seed = self.seed if self.reframe else None
        return StudentPipeline(
            [
                (
                    "descriptors",
                    self.extractor(
                        train_mirror=self.mirror,
                        train_augment_seed=augment_seed,
                        train_reframe_seed=reframe_seed,
                    ),
                ),
                ("codebook", self.codebook()),
                ("coding", self.coder()),
                (
                    "classifier",
                    make_classifier(
                        self.classifier,
                        random_state=self.seed,
                        C=self.C,
                        gamma_scale=self.gamma_scale,
                    ),
                ),
            ]
        )


#: Table 5.1's classifiers, each at the thesis's three codebook sizes, all on one set of image
#: vectors per K (dense RootSIFT 16 / 24 / 32 px instead of SURF at detected keypoints; triangle
#: coding; square-rooted histograms), named "<classifier>_<K>". The intersection map at K = 5000 is
#: left out: its 125,000 values per window would take 5.5 GB for the 11,034 training crops.
TABLE_CLASSIFIERS = ("cubic", "hik_map", "linear", "forest", "knn")
PRESETS: dict[str, StudentConfig] = {
    f"{clf}_{k}": StudentConfig(
        classifier=clf, K=k, power=0.5, codebook_epochs=20 if k < 5000 else 5
    )
    for k in THESIS_K
    for clf in TABLE_CLASSIFIERS
    if not (clf == "hik_map" and k == 5000)
}
#: "best": this project's reported configuration, chosen on train/ only by :func:`shift_cv` (grouped
#: CV scored after a simulated camera change and, for the framing augmentation, after
#: :func:`~learn2drive.camera.descriptors.reframe`). Dense RootSIFT at keypoint sizes 3 / 5 / 8 / 11
#: (18 - 66 px squares: parts of the 64 px crop rather than its framing), K = 1000, triangle coding,
#: square-rooted histograms, mirror-symmetric pooling (a window and its mirror image get one vector,
#: so no mirrored training crops: issue 23), a reframed copy of every training crop (framed tighter
#: and off-centre, as the GTI crops are: issue 23), cubic SVM with gamma 2 x "scale" and C = 3. The
#: evidence (CV and test scores, the candidates it beat): docs/presets.md and
#: docs/camera_viewpoints.md.
PRESETS["best"] = StudentConfig(
    classifier="cubic",
    K=1000,
    power=0.5,
    symmetric=True,
    reframe=True,
    sizes=(3.0, 5.0, 8.0, 11.0),
    C=3.0,
    gamma_scale=2.0,
)


@dataclasses.dataclass(frozen=True)
class FolderScore:
    """Correct predictions among the test crops of one source folder (one viewpoint, e.g.
    ``GTI_Left``; all of one class)."""

    label: int
    correct: int
    n: int

    @property
    def accuracy(self) -> float:
        return self.correct / self.n

    def as_dict(self) -> dict:
        return {
            "label": self.label,
            "correct": self.correct,
            "n": self.n,
            "accuracy": self.accuracy,
        }


def folder_scores(y_true, y_pred, groups) -> dict[str, FolderScore]:
    """:class:`FolderScore` per source folder, in name order. A folder name used by both classes
    (one folder of cars and one of backgrounds) is split into ``"<name> (car)"`` and
    ``"<name> (non-car)"``."""
    y_true, y_pred, groups = np.asarray(y_true), np.asarray(y_pred), np.asarray(groups)
    if not len(y_true) == len(y_pred) == len(groups):
        raise ParameterError(
            f"{len(y_true)} labels, {len(y_pred)} predictions and {len(groups)} folders differ"
        )
    out = {}
    for g in np.unique(groups):
        in_g = groups == g
        labels = np.unique(y_true[in_g])
        for lab in labels[::-1]:  # cars first
            rows = in_g & (y_true == lab)
            name = str(g) if len(labels) == 1 else f"{g} ({'car' if lab == 1 else 'non-car'})"
            out[name] = FolderScore(int(lab), int((y_pred[rows] == lab).sum()), int(rows.sum()))
    return out


@dataclasses.dataclass
class Score:
    """Accuracy per class (car, non-car) and their mean, with counts; and per source folder of the
    test crops (``folders``: each viewpoint of the GTI test set), from the same predictions."""

    car: float
    noncar: float
    n_car: int
    n_noncar: int
    folders: dict[str, FolderScore] = dataclasses.field(default_factory=dict)

    @property
    def mean(self) -> float:
        return (self.car + self.noncar) / 2

    @property
    def worst_folder(self) -> tuple[str, float] | None:
        """(name, accuracy) of the folder with the lowest accuracy; None without folders."""
        if not self.folders:
            return None
        name = min(self.folders, key=lambda k: self.folders[k].accuracy)
        return name, self.folders[name].accuracy

    @classmethod
    def of(cls, y_true, y_pred, groups=None) -> Score:
        """Scores of ``y_pred`` against ``y_true``; with ``groups`` (the source folder of each crop,
        :attr:`CropSet.groups`) also per folder."""
        y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
        cars, non = y_true == 1, y_true == 0
        if not cars.any() or not non.any():
            raise ParameterError("scoring needs test examples of both classes")
        return cls(
            float((y_pred[cars] == 1).mean()),
            float((y_pred[non] == 0).mean()),
            int(cars.sum()),
            int(non.sum()),
            {} if groups is None else folder_scores(y_true, y_pred, groups),
        )

    def as_dict(self) -> dict:
        worst = self.worst_folder
        return {
            "car": self.car,
            "noncar": self.noncar,
            "mean": self.mean,
            "n_car": self.n_car,
            "n_noncar": self.n_noncar,
            "folders": {k: v.as_dict() for k, v in self.folders.items()},
            "worst_folder": None if worst is None else worst[0],
            "worst_folder_accuracy": None if worst is None else worst[1],
        }


@dataclasses.dataclass
class SplitData:
    """Descriptors of one split's crops with labels; ``n_dropped`` windows had no keypoints."""

    features: FeatureSet
    crops: CropSet
    n_dropped: int

    @property
    def labels(self) -> np.ndarray:
        return self.crops.labels


#: Processes for descriptor extraction (the machine the targets are set for has 2 cores).
N_JOBS = 2


def load_split(
    folder,
    config: StudentConfig,
    *,
    mirror: bool = False,
    reframe: bool = False,
    progress=None,
    use_cache: bool = True,
    **extractor_kw,
) -> SplitData:
    """The windows of every crop under ``folder`` as ``config``'s descriptor step makes a training
    set (:meth:`.DescriptorExtractor.keypoint_windows`: windows without keypoints dropped; with
    ``mirror``, the mirror images follow the originals, augmented when ``config.augment``; with
    ``reframe``, then the reframed copies of ``config.reframe``),
    descriptors cached unless ``use_cache`` is False. ``extractor_kw`` change the step's settings
    (e.g. ``source_size``, ``camera_seed`` for the test-side experiments)."""
    crops = load_crops(folder)
    step = config.pipeline().named_steps["descriptors"].set_params(**extractor_kw)

    def describe(extractor, paths):
        return extract_cached(
            paths, extractor, progress=progress, n_jobs=N_JOBS, use_cache=use_cache
        ).with_kind(config.descriptor)

    feats, rows = step.keypoint_windows(
        crops.paths, mirror=mirror, reframe=reframe, describe=describe
    )
    kept = CropSet([crops.paths[i] for i in rows], crops.labels[rows], crops.groups[rows])
    return SplitData(feats, kept, len(crops) * (1 + mirror + reframe) - len(rows))


def _array_cache(tag: dict, compute):
    """An array computed once and kept in the cache folder, keyed by ``tag``."""
    key = hashlib.sha256(json.dumps(tag, sort_keys=True, default=str).encode()).hexdigest()[:24]
    file = cache_dir() / f"enc-{key}.npy"
    if file.is_file():
        try:
            return np.load(file, allow_pickle=False)
        except (OSError, ValueError, EOFError):
            pass  # a damaged entry (say, from before cache writes were atomic) is computed again
    arr = compute()
    outputs.save_array(file, arr)
    return arr


def _fingerprint(data: SplitData) -> str:
    h = hashlib.sha256(data.features.offsets.tobytes())
    h.update(data.features.descriptors[:: max(1, len(data.features.descriptors) // 4096)].tobytes())
    return h.hexdigest()[:16]


def encode(
    train: SplitData,
    others: list[SplitData],
    config: StudentConfig,
    *,
    cache: bool = True,
) -> tuple[np.ndarray, list[np.ndarray], dict]:
    """Image vectors (5K values each) of the training split and of ``others`` by the codebook and
    coding steps of ``config.pipeline()``, the codebook fitted on ``train`` (only when a vector is
    not in the cache). Returns (X_train, [X_other...], timings in s)."""
    timings = {}
    steps = config.pipeline().named_steps
    codebook, coder = steps["codebook"], steps["coding"]

    def book() -> Codebook:
        if not hasattr(codebook, "cluster_centers_"):
            t = time.perf_counter()
            codebook.fit(train.features)
            timings["codebook_s"] = time.perf_counter() - t
        return codebook

    def enc(data: SplitData):
        def run():
            t = time.perf_counter()
            X = coder.transform(book().transform(data.features))
            timings.setdefault("encode_s", 0.0)
            timings["encode_s"] += time.perf_counter() - t
            return X

        if not cache:
            return run()
        tag = {
            "data": _fingerprint(data),
            "train": _fingerprint(train),
            "K": config.K,
            "coding": config.coding,
            "kind": config.descriptor,
            "cbn": config.codebook_descriptors,
            "seed": config.seed,
            "v": 1,
        }
        if config.power != 1:
            tag["power"] = config.power
        if config.codebook_epochs != 20:
            tag["epochs"] = config.codebook_epochs
        if config.symmetric:
            tag["symmetric"] = True
        if config.mirror_codebook:
            tag["mirror_codebook"] = True
        return _array_cache(tag, run)

    return enc(train), [enc(o) for o in others], timings


@dataclasses.dataclass
class RunResult:
    """One trained and tested configuration."""

    config: StudentConfig
    score: Score
    n_train: int
    fit_s: float
    predict_s: float
    feature_bytes_per_1000: int

    def as_dict(self) -> dict:
        return {
            "config": dataclasses.asdict(self.config),
            "label": self.config.label,
            **self.score.as_dict(),
            "n_train": self.n_train,
            "fit_s": self.fit_s,
            "predict_s": self.predict_s,
            "feature_bytes_per_1000": self.feature_bytes_per_1000,
        }


def train_and_score(config: StudentConfig, X_train, y_train, X_test, test: SplitData) -> RunResult:
    """Fit the classifier step of ``config.pipeline()`` on image vectors; score it on ``test``."""
    clf = config.pipeline().named_steps["classifier"]
    t = time.perf_counter()
    clf.fit(X_train, y_train)
    fit_s = time.perf_counter() - t
    t = time.perf_counter()
    pred = clf.predict(X_test)
    predict_s = time.perf_counter() - t
    return RunResult(
        config,
        Score.of(test.labels, pred, test.crops.groups),
        len(y_train),
        fit_s,
        predict_s,
        int(X_train[0].nbytes * 1000),
    )


def balanced_subset(labels, n_per_class: int, *, seed: int = 0) -> np.ndarray:
    """Indices of ``n_per_class`` examples of each class (drawn with ``seed``), sorted."""
    rng = np.random.default_rng(seed)
    out = []
    for c in (0, 1):
        idx = np.flatnonzero(np.asarray(labels) == c)
        if len(idx) == 0:
            raise ParameterError(f"no training examples of class {c}")
        if n_per_class > len(idx):
            raise ParameterError(
                f"asked for {n_per_class} examples of class {c}, only {len(idx)} exist"
            )
        out.append(rng.choice(idx, n_per_class, replace=False))
    return np.sort(np.concatenate(out))


# ------------------------------------------------------------------------------ model selection
# (CV)


def _natural_key(path) -> tuple:
    """File names ordered as people count: "2.png" before "10.png" (the crops are numbered video
    frames)."""
    import re

    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", Path(path).name))


def grouped_folds(crops: CropSet, n_folds: int = 3) -> np.ndarray:
    """Fold index of every crop for cross-validation on ``train/`` alone: within each class and
    source folder the distinct files, in numeric name order, are cut into ``n_folds`` contiguous
    blocks, so neighbouring (near-duplicate) video frames share a fold, and a repeated path (a crop
    and its mirror image) always lands in the fold of its original."""
    if int(n_folds) < 2:
        raise ParameterError(f"n_folds must be >= 2, got {n_folds}")
    fold_of: dict[str, int] = {}
    for label in np.unique(crops.labels):
        for group in np.unique(crops.groups[crops.labels == label]):
            names = sorted(
                {
                    str(p)
                    for p, lab, g in zip(crops.paths, crops.labels, crops.groups)
                    if lab == label and g == group
                },
                key=_natural_key,
            )
            if len(names) < n_folds:
                raise ParameterError(f"{group}: {len(names)} crops cannot fill {n_folds} folds")
            fold_of.update({n: i * int(n_folds) // len(names) for i, n in enumerate(names)})
    return np.array([fold_of[str(p)] for p in crops.paths], np.int64)


def cv_cubic(
    X, y, folds, *, gamma_scales=(1.0,), Cs=(1.0,), score_rows=None
) -> dict[tuple[float, float], float]:
    """Mean per-class accuracy of the cubic SVM (:class:`PolynomialSVC` as :func:`make_classifier`
    builds it), averaged over the folds, for every (gamma_scale, C): each fold's dot products are
    computed once and shared by the whole grid. ``score_rows`` (bool per row): which held-out rows
    are scored (e.g. the originals, not their mirror images); all held-out rows when None."""
    X, y, folds = np.asarray(X), np.asarray(y), np.asarray(folds)
    score_rows = np.ones(len(y), bool) if score_rows is None else np.asarray(score_rows, bool)
    return cv_cubic_sets(
        X,
        y,
        folds,
        [(X[score_rows], y[score_rows], folds[score_rows])],
        gamma_scales=gamma_scales,
        Cs=Cs,
    )[0]


def cv_cubic_sets(
    X, y, folds, held, *, gamma_scales=(1.0,), Cs=(1.0,)
) -> list[dict[tuple[float, float], float]]:
    """:func:`cv_cubic` scored on other held-out sets: the SVM of fold f is trained on the rows of
    ``X`` outside fold f and scored on the rows of each ``(X_v, y_v, folds_v)`` in ``held`` that are
    in fold f (e.g. the held-out crops as they are, and the same crops through a simulated camera
    change). One dict per held-out set."""
    from sklearn.svm import SVC

    X, y, folds = np.ascontiguousarray(X, np.float32), np.asarray(y), np.asarray(folds)
    held = [
        (np.ascontiguousarray(Xv, np.float32), np.asarray(yv), np.asarray(fv))
        for Xv, yv, fv in held
    ]
    sums = [{(float(g), float(c)): 0.0 for g in gamma_scales for c in Cs} for _ in held]
    fold_ids = np.unique(folds)
    for f in fold_ids:
        tr = np.flatnonzero(folds != f)
        Xtr = X[tr]
        base = 1.0 / (X.shape[1] * float(Xtr.var()))
        dots_tr = Xtr @ Xtr.T
        dots_va = [Xv[fv == f] @ Xtr.T for Xv, _, fv in held]
        for g in gamma_scales:
            K_tr = dots_tr.astype(np.float64)
            K_va = [d.astype(np.float64) for d in dots_va]
            for K in (K_tr, *K_va):  # in place: one float64 matrix per part
                K *= g * base
                K += 1.0
                np.power(K, 3, out=K)
            for c in Cs:
                svc = SVC(
                    kernel="precomputed", C=float(c), class_weight="balanced", cache_size=200
                ).fit(K_tr, y[tr])
                for out, Kv, (_, yv, fv) in zip(sums, K_va, held):
                    out[(float(g), float(c))] += Score.of(yv[fv == f], svc.predict(Kv)).mean
            del K_tr, K_va
    return [{k: v / len(fold_ids) for k, v in s.items()} for s in sums]


@dataclasses.dataclass
class ShiftCVResult:
    """Grouped CV of one configuration's cubic SVM over a (gamma_scale, C) grid, scored on the
    held-out training crops as they are (``clean``), through
    :func:`~learn2drive.camera.descriptors.camera_change` (``shifted``, the proxy of a new
    camera) and, when asked, through :func:`~learn2drive.camera.descriptors.reframe`
    (``reframed``, the proxy of the GTI crops' tighter framing)."""

    config: StudentConfig
    clean: dict[tuple[float, float], float]
    shifted: dict[tuple[float, float], float]
    camera_seed: int
    reframed: dict[tuple[float, float], float] | None = None  # through reframe (reframe_seed)
    reframe_seed: int | None = None

    def best(self) -> tuple[float, float]:
        """The (gamma_scale, C) of the highest shifted score (the selection rule)."""
        return max(self.shifted, key=self.shifted.get)

    def as_dict(self) -> dict:
        return {
            "label": self.config.label,
            "camera_seed": self.camera_seed,
            "reframe_seed": self.reframe_seed,
            "grid": [
                {
                    "gamma_scale": g,
                    "C": c,
                    "clean": self.clean[(g, c)],
                    "shifted": self.shifted[(g, c)],
                    **({} if self.reframed is None else {"reframed": self.reframed[(g, c)]}),
                }
                for g, c in self.clean
            ],
        }


def shifted_folds_of(
    train: CropSet, shifted: CropSet, n_folds: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Folds for :func:`shift_cv`: :func:`grouped_folds` of the training rows (a crop and its mirror
    in one fold), which rows are the originals (the first row of each file), and for every row of
    ``shifted`` (the same files through a camera change) the fold of its file, so a crop's changed
    copy is only ever scored by an SVM that did not train on the crop or its mirror (-1: a file that
    is not among the training rows, e.g. dropped there for having no keypoints)."""
    folds = grouped_folds(train, n_folds)
    names = [str(p) for p in train.paths]
    fold_of = dict(zip(names, folds.tolist()))
    originals = np.zeros(len(names), bool)
    originals[np.unique(names, return_index=True)[1]] = True
    return folds, originals, np.array([fold_of.get(str(p), -1) for p in shifted.paths], np.int64)


def shift_cv(
    train_dir,
    config: StudentConfig,
    *,
    gamma_scales=(1.0,),
    Cs=(1.0,),
    camera_seed: int = 0,
    reframe_seed: int | None = None,
    n_folds: int = 3,
    progress=None,
) -> ShiftCVResult:
    """Model selection on ``train/`` alone that sees a camera change: :func:`grouped_folds` of the
    training crops (with their mirror images when ``config.mirror``; a crop and its mirror in one
    fold); the SVM of each fold is trained on the other folds as they are and scored on the held-out
    original crops both as they are and after :func:`camera_change` (seeded, declared ranges), and
    with ``reframe_seed`` also after :func:`~learn2drive.camera.descriptors.reframe` (described as
    the student describes its reframed copies). The codebook is the one fitted on all training
    descriptors (labels unused), as in the final student."""
    train = load_split(
        train_dir, config, mirror=config.mirror, reframe=config.reframe, progress=progress
    )
    held = [load_split(train_dir, config, progress=progress, camera_seed=int(camera_seed))]
    if reframe_seed is not None:
        held.append(
            load_split(
                train_dir, config, progress=progress, reframe_seed=int(reframe_seed), batched=True
            )
        )
    folds, originals, _ = shifted_folds_of(train.crops, held[0].crops, n_folds)
    Xtr, Xh, _ = encode(train, held, config)
    sets = [(Xtr[originals], train.labels[originals], folds[originals])]
    for data, X in zip(held, Xh):
        held_folds = shifted_folds_of(train.crops, data.crops, n_folds)[2]
        keep = held_folds >= 0
        sets.append((X[keep], data.labels[keep], held_folds[keep]))
    clean, shift, *rest = cv_cubic_sets(
        Xtr, train.labels, folds, sets, gamma_scales=gamma_scales, Cs=Cs
    )
    return ShiftCVResult(
        config,
        clean,
        shift,
        int(camera_seed),
        rest[0] if rest else None,
        None if reframe_seed is None else int(reframe_seed),
    )


# ----------------------------------------------------------------------------------------- Table
# 5.1


@dataclasses.dataclass
class TableResult:
    rows: list[RunResult]
    n_dropped_train: int
    n_dropped_test: int

    @property
    def folders(self) -> list[str]:
        """The test folders scored, in name order (every row scores the same test crops)."""
        return sorted({name for r in self.rows for name in r.score.folders})

    def as_dict(self) -> dict:
        return {
            "rows": [r.as_dict() for r in self.rows],
            "n_dropped_train": self.n_dropped_train,
            "n_dropped_test": self.n_dropped_test,
        }


def table_5_1(train_dir, test_dir, configs: list[StudentConfig], *, progress=None) -> TableResult:
    """Per-class and mean accuracy of each configuration, trained on all of ``train_dir``. Rows that
    share image vectors are run together on one encoding; only one encoding is held at a time, and a
    split's descriptors are let go once no later row needs them (rows reported in the order
    given)."""
    groups: dict[tuple, list[int]] = {}
    for i, cfg in enumerate(configs):
        groups.setdefault(cfg.encoding_key(), []).append(i)

    def split_key(c):
        return (
            c.detector,
            c.descriptor,
            tuple(c.sizes),
            c.smooth,
            c.equalize,
            c.mirror,  # noqa: E731
            c.seed if c.augment or c.reframe else None,
            c.reframe,
            c.batched,
        )

    rows: dict[int, RunResult] = {}
    dropped = (0, 0)
    splits: dict = {}
    Xtr = Xte = None
    members = list(groups.values())
    for g, idx in enumerate(members):
        cfg = configs[idx[0]]
        key = split_key(cfg)
        if key not in splits:
            splits[key] = (
                load_split(
                    train_dir, cfg, mirror=cfg.mirror, reframe=cfg.reframe, progress=progress
                ),
                load_split(test_dir, cfg, progress=progress),
            )
        train, test = splits[key]
        dropped = (train.n_dropped, test.n_dropped)
        Xtr = Xte = None  # free the previous encoding before making the next
        Xtr, (Xte,), _ = encode(train, [test], cfg)
        labels = train.labels
        if all(split_key(configs[later[0]]) != key for later in members[g + 1 :]):
            del splits[key]
            train = None  # the training descriptors are no longer needed: only the vectors are
        for i in idx:
            rows[i] = train_and_score(configs[i], Xtr, labels, Xte, test)
            if progress is not None:
                progress(len(rows), len(configs))
    return TableResult([rows[i] for i in range(len(configs))], *dropped)


# ---------------------------------------------------------------------------------- fig. 5.7, 5.9


@dataclasses.dataclass
class CurveResult:
    """y (mean per-class error or accuracy) against x for one configuration; ``runs`` keeps the
    scores."""

    config: StudentConfig
    x: list[float]
    runs: list[RunResult]
    xlabel: str

    def mean_error(self) -> np.ndarray:
        return np.array([1.0 - r.score.mean for r in self.runs])

    def as_dict(self) -> dict:
        return {
            "label": self.config.label,
            "xlabel": self.xlabel,
            "x": list(self.x),
            "runs": [r.as_dict() for r in self.runs],
        }

    def doubling_fit(self) -> tuple[float, float, list[float]]:
        """(error ratio per doubling of the data, fitted error at 1 example, the sizes fitted): the
        least-squares line through log2(error) against log2(training size) over every size of the
        curve with a non-zero error (fig. 5.7); the ratio is NaN when fewer than three are left."""
        x, err = np.asarray(self.x, float), self.mean_error()
        ok = (x > 0) & (err > 0)
        if np.unique(x[ok]).size < 3:
            return float("nan"), float("nan"), x[ok].tolist()
        slope, intercept = np.polyfit(np.log2(x[ok]), np.log2(err[ok]), 1)
        return float(2.0**slope), float(2.0**intercept), x[ok].tolist()

    def doubling_factor(self) -> float:
        """Error ratio per doubling of the data (:meth:`doubling_fit`)."""
        return self.doubling_fit()[0]


def learning_curve(
    train_dir, test_dir, config: StudentConfig, *, smallest: int = 156, progress=None
) -> CurveResult:
    """Error vs training size, doubling the (class-balanced) training set each step up to all of the
    smaller class (fig. 5.7)."""
    train, test = (
        load_split(train_dir, config, mirror=config.mirror, reframe=config.reframe),
        load_split(test_dir, config),
    )
    Xtr, (Xte,), _ = encode(train, [test], config)
    largest = int(np.bincount(train.labels, minlength=2).min())
    sizes = []
    n = largest
    while n >= smallest:
        sizes.append(n)
        n //= 2
    sizes = sizes[::-1]
    runs = []
    for i, n in enumerate(sizes):
        idx = balanced_subset(train.labels, n, seed=config.seed)
        runs.append(train_and_score(config, Xtr[idx], train.labels[idx], Xte, test))
        if progress is not None:
            progress(i + 1, len(sizes))
    return CurveResult(config, [2 * n for n in sizes], runs, "training examples (equal per class)")


def label_noise_curve(
    train_dir,
    test_dir,
    config: StudentConfig,
    *,
    rates=(0.0, 0.05, 0.1, 0.2, 0.3, 0.4),
    progress=None,
) -> CurveResult:
    """Accuracy vs the fraction of training labels flipped at random (seeded) (fig. 5.9)."""
    train, test = (
        load_split(train_dir, config, mirror=config.mirror, reframe=config.reframe),
        load_split(test_dir, config),
    )
    Xtr, (Xte,), _ = encode(train, [test], config)
    rng = np.random.default_rng(config.seed)
    runs = []
    for i, r in enumerate(rates):
        if not 0 <= r < 0.5:
            raise ParameterError(f"label noise rates must be in [0, 0.5), got {r}")
        y = train.labels.copy()
        flip = rng.random(len(y)) < r
        y[flip] = 1 - y[flip]
        runs.append(train_and_score(config, Xtr, y, Xte, test))
        if progress is not None:
            progress(i + 1, len(rates))
    return CurveResult(config, list(rates), runs, "fraction of training labels flipped")


# -------------------------------------------------------------------------------------- fig. 5.8


def segment_size_curve(
    train_dir, test_dir, config: StudentConfig, *, sizes=(8, 16, 32, 64), progress=None
) -> CurveResult:
    """Accuracy vs segment size. The crops were all resized to 64 x 64 by their makers, so a smaller
    segment is simulated: each test crop is shrunk to s x s pixels and enlarged back before its
    descriptors are taken; the classifier is trained once on the full-size training crops."""
    train = load_split(train_dir, config, mirror=config.mirror, reframe=config.reframe)
    tests = [load_split(test_dir, config, source_size=s if s < 64 else None) for s in sizes]
    Xtr, Xtests, _ = encode(train, tests, config)
    clf = config.pipeline().named_steps["classifier"].fit(Xtr, train.labels)
    runs = []
    for i, (s, test, Xte) in enumerate(zip(sizes, tests, Xtests)):
        t = time.perf_counter()
        pred = clf.predict(Xte)
        runs.append(
            RunResult(
                config,
                Score.of(test.labels, pred, test.crops.groups),
                len(train.labels),
                0.0,
                time.perf_counter() - t,
                int(Xtr[0].nbytes * 1000),
            )
        )
        if progress is not None:
            progress(i + 1, len(sizes))
    return CurveResult(config, [float(s) for s in sizes], runs, "segment size (pixels per side)")


# -------------------------------------------------------------------------------------- fig. 5.4


@dataclasses.dataclass
class CodebookPatches:
    """For each codebook centre, the image patch around the training descriptor nearest to it."""

    patches: np.ndarray  # (K, p, p) uint8
    config: StudentConfig


def codebook_patches(
    train_dir, config: StudentConfig, *, patch: int = 16, max_centres: int | None = None
) -> CodebookPatches:
    """Fig. 5.4: the nearest patch to each codebook centre (centres in codebook order)."""
    import cv2

    from learn2drive.camera.descriptors import read_gray

    train = load_split(train_dir, config)
    book = config.pipeline().named_steps["codebook"].fit(train.features)
    rows = book.nearest_descriptors(train.features)
    if max_centres is not None:
        rows = rows[:max_centres]
    owner = train.features.image_index[rows]
    out = np.zeros((len(rows), patch, patch), np.uint8)
    for k, (r, i) in enumerate(zip(rows, owner)):
        img = read_gray(train.crops.paths[i])
        img = cv2.resize(img, (64, 64)) if img.shape != (64, 64) else img
        cx, cy = train.features.xy[r] * 64
        half = max(2.0, float(train.features.scale[r]))
        x0, y0 = int(max(0, cx - half)), int(max(0, cy - half))
        x1, y1 = int(min(64, cx + half)), int(min(64, cy + half))
        out[k] = cv2.resize(img[y0:y1, x0:x1], (patch, patch), interpolation=cv2.INTER_LINEAR)
    return CodebookPatches(out, config)


def data_folders(data_root) -> tuple[Path, Path]:
    """``(train, test)`` crop folders under the shared data root."""
    base = Path(data_root) / "images" / "vehicles"
    return base / "train", base / "test"


def map_vs_exact(
    train_dir,
    test_dir,
    config: StudentConfig,
    *,
    n_per_class: int = 1000,
    names: tuple[str, ...] = ("hik_map", "hik_exact"),
) -> tuple[RunResult, ...]:
    """Scalable classifiers against exact kernel SVMs (the explicit intersection map + linear SVM vs
    the exact intersection-kernel SVM; the blocked-Gram cubic SVM vs scikit-learn's
    ``SVC(kernel="poly")``, "cubic_libsvm"), all trained on the same class-balanced subsample of
    ``config``'s vectors (the exact SVMs' O(n^2) kernels limit its size). ``config``'s C and gamma
    apply to the cubic SVMs; the intersection-kernel ones keep their default C."""
    train, test = (
        load_split(train_dir, config, mirror=config.mirror, reframe=config.reframe),
        load_split(test_dir, config),
    )
    Xtr, (Xte,), _ = encode(train, [test], config)
    idx = balanced_subset(train.labels, n_per_class, seed=config.seed)

    def variant(name: str) -> StudentConfig:
        return dataclasses.replace(
            config, classifier=name, **({} if name.startswith("cubic") else {"C": None})
        )

    return tuple(
        train_and_score(variant(name), Xtr[idx], train.labels[idx], Xte, test) for name in names
    )


# ------------------------------------------------------------------------ viewpoints (issue 23)

#: Names of the 8 viewpoint bins of KITTI's observation angle ``alpha``, 45 degrees wide and centred
#: on -180, -135, ..., 135 degrees: at alpha = -90 the camera sees the car's rear (it drives away),
#: at 0 its right side, at 90 its front, at +-180 its left side.
VIEW_BINS = (
    "left",
    "rear-left",
    "rear",
    "rear-right",
    "right",
    "front-right",
    "front",
    "front-left",
)


def view_bin(angle) -> np.ndarray:
    """Index into :data:`VIEW_BINS` of each angle (radians, any range)."""
    deg = np.degrees(np.asarray(angle, np.float64))
    return (np.floor((deg + 180.0 + 22.5) / 45.0).astype(np.int64)) % 8


@dataclasses.dataclass
class ViewpointCounts:
    """Labelled objects per viewpoint bin (:data:`VIEW_BINS`) from KITTI object label files, by
    the observation angle ``alpha`` and by the heading ``rotation_y`` (binned the same way), and the
    number of training car crops, none of which carries an angle (see :func:`viewpoint_counts`)."""

    types: tuple[str, ...]
    n_label_files: int
    alpha: dict[str, int]
    rotation_y: dict[str, int]
    n_train_crops: int

    @property
    def n_labelled(self) -> int:
        return sum(self.alpha.values())

    def as_dict(self) -> dict:
        return {**dataclasses.asdict(self), "n_labelled": self.n_labelled, "bins": list(VIEW_BINS)}


def viewpoint_counts(label_dir, train_dir=None, *, types=("Car",)) -> ViewpointCounts:
    """Objects of ``types`` per viewpoint bin in the KITTI ``label_2`` files of ``label_dir``, and
    the car crops of ``train_dir`` (``vehicles/*``) counted: the shared KITTI crops are bare 64 x 64
    PNGs named by number, with no label line, so none of them carries an angle."""
    from learn2drive.io.kitti import read_labels

    files = sorted(Path(label_dir).glob("*.txt"))
    if not files:
        raise ParameterError(f"{label_dir}: no KITTI label files (*.txt)")
    boxes = [b for f in files for b in read_labels(f) if b.label in types]
    alpha = np.bincount(view_bin([b.attributes["alpha"] for b in boxes]), minlength=8)
    heading = np.bincount(view_bin([b.yaw for b in boxes]), minlength=8)
    n_crops = 0
    if train_dir is not None:
        n_crops = int(load_crops(train_dir).labels.sum())
    return ViewpointCounts(
        tuple(types),
        len(files),
        dict(zip(VIEW_BINS, alpha.tolist())),
        dict(zip(VIEW_BINS, heading.tolist())),
        n_crops,
    )


@dataclasses.dataclass
class FramingStats:
    """Per source folder of crops: mean and spread of measures of how a crop frames its object.

    ``symmetry``: correlation of the gray crop with its mirror image (a car seen from straight
    behind or in front is near 1, a side view lower); ``centre_share``: the share of gradient
    magnitude in the central 32 x 32 pixels (a quarter of the area: 0.25 for texture spread evenly,
    more for an object inside the crop, less for one cut off at the edges); ``x_offset``: the
    gradient-weighted mean column minus the crop's centre, px at 64 x 64 (> 0: the object's
    detail lies right of centre); ``sharpness``: variance of the Laplacian; ``contrast``: standard
    deviation of the gray values (0-255)."""

    folders: dict[str, dict[str, float]]

    def as_dict(self) -> dict:
        return {"folders": self.folders}


#: The measures of :class:`FramingStats`, in the order :func:`_framing_of` returns them.
FRAMING_MEASURES = ("symmetry", "centre_share", "x_offset", "sharpness", "contrast")


def _framing_of(gray: np.ndarray) -> tuple[float, ...]:
    import cv2

    g = cv2.resize(gray, (64, 64)).astype(np.float64) if gray.shape != (64, 64) else gray * 1.0
    a, b = g - g.mean(), g[:, ::-1] - g.mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    sym = float((a * b).sum() / den) if den > 0 else 1.0
    mag = np.hypot(cv2.Sobel(g, cv2.CV_64F, 1, 0), cv2.Sobel(g, cv2.CV_64F, 0, 1))
    total = float(mag.sum())
    centre = float(mag[16:48, 16:48].sum() / total) if total > 0 else 0.25
    x_offset = float((mag.sum(axis=0) * (np.arange(64) - 31.5)).sum() / total) if total > 0 else 0.0
    return sym, centre, x_offset, float(cv2.Laplacian(g, cv2.CV_64F).var()), float(g.std())


def framing_stats(*folders) -> FramingStats:
    """:class:`FramingStats` of every source folder of the crop folders given (``train/``,
    ``test/``), from every crop; a folder name used by both classes is split as in
    :func:`folder_scores`."""
    from learn2drive.camera.descriptors import read_gray

    out: dict[str, dict[str, float]] = {}
    for folder in folders:
        crops = load_crops(folder)
        for g in np.unique(crops.groups):
            labels = np.unique(crops.labels[crops.groups == g])
            for lab in labels[::-1]:
                rows = np.array(
                    [
                        _framing_of(read_gray(p))
                        for p, gg, ll in zip(crops.paths, crops.groups, crops.labels)
                        if gg == g and ll == lab
                    ]
                )
                name = str(g) if len(labels) == 1 else f"{g} ({'car' if lab == 1 else 'non-car'})"
                out[name] = {"n": len(rows)}
                for j, measure in enumerate(FRAMING_MEASURES):
                    out[name][measure] = float(rows[:, j].mean())
                    out[name][f"{measure}_sd"] = float(rows[:, j].std())
    return FramingStats(out)
