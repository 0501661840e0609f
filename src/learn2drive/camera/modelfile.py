"""Saved camera students: ``camera train`` writes one, ``camera predict`` reads it, nothing
executes.

A model file is a learn2drive ``.npz`` (:data:`learn2drive.savefile.CAMERA_MODEL`): its header holds
the student's configuration, its member ``pipeline`` the fitted
:class:`~learn2drive.camera.student.StudentPipeline` as skops bytes
(skops stores objects as JSON and ``.npy`` arrays, never as pickle). Loading trusts only the types
skops trusts by default (scikit-learn estimators, NumPy, SciPy, builtins) and this project's own
classes in :data:`TRUSTED`; a file naming any other type is refused before any module is imported or
any object is built. The loaded pipeline is then checked (step types, shapes, finite parameters,
tree and support vector indices in range), so a crafted file cannot make prediction read outside its
arrays. Models written before format versions were pickles: they are refused unopened (re-create
them with ``camera train``).
"""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import skops.io
from sklearn.ensemble import RandomForestClassifier
from sklearn.neighbors import KNeighborsClassifier
from sklearn.pipeline import Pipeline
from sklearn.tree import DecisionTreeClassifier

from learn2drive import savefile
from learn2drive.camera.classifiers import (
    AdditiveIntersectionMap,
    IntersectionSVC,
    LibsvmCubicSVC,
    LinearSVM,
    PolynomialSVC,
)
from learn2drive.camera.codebook import Codebook
from learn2drive.camera.coding import PyramidCoder
from learn2drive.camera.descriptors import DescriptorExtractor
from learn2drive.camera.pooling import MirrorPyramidCoder
from learn2drive.camera.student import StudentPipeline
from learn2drive.errors import DataFormatError, ParameterError
from learn2drive.jsonable import to_jsonable

_OWN = (
    StudentPipeline,
    DescriptorExtractor,
    Codebook,
    PyramidCoder,
    MirrorPyramidCoder,
    AdditiveIntersectionMap,
    LinearSVM,
    IntersectionSVC,
    PolynomialSVC,
    LibsvmCubicSVC,
)
#: Types a model file may name beyond skops's defaults: the project's estimators, and scikit-learn's
#: decision-tree arrays of the random forest (whose node indices :func:`load_model` bounds-checks).
TRUSTED = [f"{c.__module__}.{c.__qualname__}" for c in _OWN] + ["sklearn.tree._tree.Tree"]
_CLASSIFIERS = (
    Pipeline,
    IntersectionSVC,
    PolynomialSVC,
    LibsvmCubicSVC,
    LinearSVM,
    RandomForestClassifier,
    KNeighborsClassifier,
)
#: Fitted values that may be NaN by design (MiniBatchKMeans without labels computes no inertia).
_MAY_BE_NAN = {"inertia_"}


@dataclasses.dataclass
class SavedModel:
    """A loaded camera student: the fitted StudentPipeline (descriptors, codebook, coding,
    classifier) and the configuration it was trained with (a
    :class:`~learn2drive.camera.experiments.StudentConfig` as a dict)."""

    pipeline: StudentPipeline
    config: dict
    label: str


def save_model(path, pipeline: StudentPipeline, config) -> Path:
    """Write ``pipeline`` (fitted) and its ``config`` (a StudentConfig) to ``path`` (atomic)."""
    import sklearn

    blob = _stable_skops(skops.io.dumps(pipeline))
    meta = {
        "config": to_jsonable(dataclasses.asdict(config)),
        "label": config.label,
        "skops": skops.__version__,
        "scikit-learn": sklearn.__version__,
    }
    return savefile.write_npz(
        path, savefile.CAMERA_MODEL, {"pipeline": np.frombuffer(blob, np.uint8)}, meta=meta
    )


def _stable_skops(blob: bytes) -> bytes:
    """The same skops archive, made reproducible: skops names objects and array members by ``id()``
    and stamps members with the time of writing, so the same fitted pipeline gave other bytes on
    every run. Ids are renumbered in order of first appearance in the schema (consistently for
    ``__id__`` and the ``N.npy`` member names) and every member is stamped 1980-01-01."""
    src = zipfile.ZipFile(io.BytesIO(blob))
    schema = json.loads(src.read("schema.json"))
    ids: dict[int, int] = {}

    def renumber(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "__id__" and isinstance(value, int):
                    node[key] = ids.setdefault(value, len(ids))
                elif (
                    key == "file"
                    and isinstance(value, str)
                    and value[:-4].isdigit()
                    and value.endswith(".npy")
                ):
                    node[key] = f"{ids.setdefault(int(value[:-4]), len(ids))}.npy"
                else:
                    renumber(value)
        elif isinstance(node, list):
            for value in node:
                renumber(value)

    renumber(schema)
    members = {"schema.json": json.dumps(schema, indent=2).encode()}
    for name in src.namelist():
        if name != "schema.json":
            stem = name[:-4]
            new = (
                f"{ids.setdefault(int(stem), len(ids))}.npy"
                if stem.isdigit() and name.endswith(".npy")
                else name
            )
            members[new] = src.read(name)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as dst:
        for name in ["schema.json"] + sorted(n for n in members if n != "schema.json"):
            dst.writestr(
                zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)),
                members[name],
                compress_type=zipfile.ZIP_DEFLATED,
            )
    return out.getvalue()


def load_model(path) -> SavedModel:
    """Read a model written by :func:`save_model`; :class:`DataFormatError` naming ``path``
    otherwise."""
    arrays, meta = savefile.read_npz(
        path, savefile.CAMERA_MODEL, {"pipeline": savefile.Member("u", (None,))}
    )
    blob = arrays["pipeline"].tobytes()
    try:
        untrusted = sorted(set(skops.io.get_untrusted_types(data=blob)) - set(TRUSTED))
        if untrusted:
            more = ", ..." if len(untrusted) > 5 else ""
            raise DataFormatError(
                path,
                f"refused: the pipeline names types learn2drive does not load "
                f"({', '.join(untrusted[:5])}{more})",
            )
        pipe = skops.io.loads(blob, trusted=TRUSTED)
    except (
        zipfile.BadZipFile,
        json.JSONDecodeError,
        KeyError,
        TypeError,
        ValueError,
        AttributeError,
        ImportError,
    ) as exc:  # what skops raises on a damaged or hand-made schema
        raise DataFormatError(path, f"damaged pipeline ({type(exc).__name__}: {exc})") from None
    pipe = _upgrade(pipe)
    _check_pipeline(path, pipe)
    config, label = meta.get("config", {}), meta.get("label", "")
    return SavedModel(pipe, config if isinstance(config, dict) else {}, str(label))


#: Descriptor-step settings added since the first model files, with the value those files behave as.
_NEW_EXTRACTOR_PARAMS = {
    "train_mirror": False,
    "train_augment_seed": None,
    "reframe_seed": None,
    "train_reframe_seed": None,
    "batched": False,
    "n_jobs": 1,
}


def _upgrade(pipe):
    """Older files load as if written today: a plain scikit-learn Pipeline of the four steps (before
    the student had a class of its own) becomes a StudentPipeline of the same steps, a descriptor
    step without the training-set settings gets the values it behaved as, and a codebook's ``seed``
    takes scikit-learn's name ``random_state`` (the same value); one without ``mirror`` is not
    mirror-closed. The rest is left to the checks."""
    if type(pipe) is Pipeline and isinstance(getattr(pipe, "steps", None), list):
        pipe = StudentPipeline(pipe.steps)
    if type(pipe) is not StudentPipeline or not isinstance(pipe.steps, list):
        return pipe
    for step in pipe.steps:
        est = step[1] if isinstance(step, tuple) and len(step) == 2 else None
        if type(est) is DescriptorExtractor:
            for key, value in _NEW_EXTRACTOR_PARAMS.items():
                vars(est).setdefault(key, value)
        if type(est) is Codebook and "seed" in vars(est) and "random_state" not in vars(est):
            vars(est)["random_state"] = vars(est).pop("seed")
        if type(est) is Codebook:
            vars(est).setdefault("mirror", False)  # before mirror-closed codebooks
    return pipe


def _fail(path, what: str):
    raise DataFormatError(path, f"not a usable camera pipeline: {what}")


def _check_pipeline(path, pipe) -> None:
    want = (
        ("descriptors", (DescriptorExtractor,)),
        ("codebook", (Codebook,)),
        ("coding", (PyramidCoder, MirrorPyramidCoder)),
    )
    if type(pipe) is not StudentPipeline or len(pipe.steps) != 4:
        _fail(path, f"expected a 4-step StudentPipeline, got {type(pipe).__name__}")
    for (name, step), (want_name, classes) in zip(pipe.steps, want):
        if name != want_name or type(step) not in classes:
            _fail(
                path,
                f"step {name!r} is a {type(step).__name__}, "
                f"expected {want_name!r} ({' or '.join(c.__name__ for c in classes)})",
            )
        try:
            step._validate()
        except (ParameterError, TypeError, ValueError) as exc:
            _fail(path, f"step {name!r} has invalid parameters ({exc})")
    n_jobs = pipe.steps[0][1].n_jobs
    if not -64 <= n_jobs <= 64:
        _fail(path, f"the descriptor step asks for {n_jobs} processes")
    name, clf = pipe.steps[3]
    if name != "classifier" or type(clf) not in _CLASSIFIERS:
        _fail(path, f"step {name!r} is a {type(clf).__name__}, not one of the camera classifiers")
    centres = getattr(pipe.named_steps["codebook"], "cluster_centers_", None)
    if (
        not isinstance(centres, np.ndarray)
        or centres.dtype != np.float32
        or centres.ndim != 2
        or centres.shape[1] != 128
        or not len(centres)
    ):
        _fail(path, "the codebook has no (K, 128) float32 centres")
    coder = pipe.named_steps["coding"]
    grids = coder.grids if isinstance(coder.grids, (tuple, list)) else ()
    if not grids or not all(isinstance(g, int) and 1 <= g <= 16 for g in grids):
        _fail(path, f"coding grids {coder.grids!r} are not small positive whole numbers")
    n_features = len(centres) * sum(g * g for g in grids)
    estimators, last, last_in = [s for _, s in pipe.steps], clf, n_features
    if type(clf) is Pipeline:
        if [type(s) for _, s in clf.steps] != [AdditiveIntersectionMap, LinearSVM]:
            _fail(path, "the classifier pipeline is not the intersection map and a linear SVM")
        mapper, last = clf.steps[0][1], clf.steps[1][1]
        if (
            not isinstance(mapper.sample_steps, int)
            or not 1 <= mapper.sample_steps <= 16
            or not isinstance(mapper.sample_interval, (int, float))
            or not mapper.sample_interval > 0
        ):
            _fail(
                path,
                f"the intersection map's sample_steps {mapper.sample_steps!r} is not 1..16 or its "
                f"sample_interval {mapper.sample_interval!r} not positive",
            )
        estimators += [mapper, last]
        last_in = n_features * (2 * mapper.sample_steps - 1)
    first = clf.steps[0][1] if type(clf) is Pipeline else clf
    takes = getattr(first, "n_features_in_", None)
    if (takes, getattr(last, "n_features_in_", None)) != (n_features, last_in):
        _fail(path, f"the classifier takes {takes} values, the coding gives {n_features}")
    for est in estimators:
        _check_finite(path, est)
    _check_classifier(path, last, last_in)


def _check_finite(path, est) -> None:
    for key, value in vars(est).items():
        if key in _MAY_BE_NAN:
            continue
        values = np.asarray(value) if isinstance(value, (float, np.ndarray)) else None
        if values is not None and values.dtype.kind in "fc" and not np.isfinite(values).all():
            _fail(path, f"{type(est).__name__}.{key} holds NaN / inf")


def _indices_ok(idx, n: int) -> bool:
    idx = np.asarray(idx)
    return idx.dtype.kind in "iu" and bool(((idx >= 0) & (idx < n)).all())


def _check_classifier(path, clf, n_features: int) -> None:
    """Shapes and indices that prediction follows without checking them itself."""
    if len(getattr(clf, "classes_", ())) != 2:
        _fail(path, "the classifier does not have two classes")
    if isinstance(clf, (IntersectionSVC, PolynomialSVC)):
        try:
            clf._check_params()
        except (ParameterError, TypeError, ValueError) as exc:
            _fail(path, f"the SVM's parameters are invalid ({exc})")
    if type(clf) in (IntersectionSVC, PolynomialSVC):
        sv, coef = getattr(clf, "support_vectors_", None), getattr(clf, "dual_coef_", None)
        if (
            not isinstance(sv, np.ndarray)
            or not isinstance(coef, np.ndarray)
            or sv.ndim != 2
            or sv.shape[1] != n_features
            or coef.shape != (len(sv),)
        ):
            _fail(path, "support vectors and dual coefficients do not match")
    elif type(clf) is LibsvmCubicSVC:
        svc = getattr(clf, "svc_", None)
        n_sv = getattr(svc, "_n_support", np.zeros(0, int))
        sv = getattr(svc, "support_vectors_", np.zeros((0, 0)))
        if (
            sv.ndim != 2
            or sv.shape[1] != n_features
            or len(n_sv) != 2
            or int(np.sum(n_sv)) != len(sv)
            or getattr(svc, "_dual_coef_", np.zeros((0, 0))).shape != (1, len(sv))
        ):
            _fail(path, "the libsvm model's support vectors and counts do not match")
    elif type(clf) is LinearSVM:
        if np.shape(getattr(clf, "coef_", None)) != (n_features,):
            _fail(path, "the linear SVM's weights do not match the coding")
    elif type(clf) is KNeighborsClassifier:
        fit_x, y = getattr(clf, "_fit_X", np.zeros((0, 0))), getattr(clf, "_y", None)
        if (
            getattr(clf, "_fit_method", None) != "brute"
            or np.shape(fit_x)[1:] != (n_features,)
            or y is None
            or len(y) != len(fit_x)
            or not _indices_ok(y, len(getattr(clf, "classes_", ())))
        ):
            _fail(path, "the nearest-neighbour data do not match")
    elif type(clf) is RandomForestClassifier:
        trees = getattr(clf, "estimators_", [])
        if not trees or any(type(t) is not DecisionTreeClassifier for t in trees):
            _fail(path, "the random forest has no decision trees")
        for i, tree in enumerate(trees):
            t = tree.tree_
            left, right, feature = t.children_left, t.children_right, t.feature
            inner = left != -1
            own = np.flatnonzero(inner)  # a child comes after its parent: no index loops back
            if not (
                _indices_ok(left[inner], t.node_count)
                and _indices_ok(right[inner], t.node_count)
                and bool((left[inner] > own).all() and (right[inner] > own).all())
                and bool((right[~inner] == -1).all())
                and _indices_ok(feature[inner], n_features)
            ):
                _fail(
                    path, f"tree {i} of the random forest has node or feature indices out of range"
                )
