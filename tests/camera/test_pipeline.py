"""The camera student is one Pipeline: the experiments' step-by-step, cached fit is exactly
``StudentConfig.pipeline().fit`` / ``.predict``, ``camera train`` saves that pipeline and ``camera
predict`` prints its scores; on a subset of the shared crops the numbers are the ones measured
before the student became one Pipeline (same seed, same accuracies)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from learn2drive.camera import (
    PRESETS,
    StudentConfig,
    StudentPipeline,
    learning_curve,
    load_crops,
    load_model,
    save_model,
    table_5_1,
)
from learn2drive.camera import experiments as ex
from learn2drive.cli import main
from tests.camera.subset import subset_folders
from tests.camera.synthetic import crop_folder


@pytest.fixture
def local_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LEARN2DRIVE_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(ex, "N_JOBS", 1)  # a few tiny crops: no worker processes


SMALL = dict(K=8, codebook_descriptors=2000, sizes=(8.0, 16.0), power=0.5)


@pytest.mark.parametrize(
    "config",
    [
        StudentConfig(classifier="linear", mirror=True, **SMALL),
        pytest.param(
            StudentConfig(classifier="cubic", mirror=True, augment=True, seed=3, **SMALL),
            marks=pytest.mark.slow,
        ),
        pytest.param(StudentConfig(classifier="forest", **SMALL), marks=pytest.mark.slow),
    ],
    ids=["linear-mirror", "cubic-augmented-mirror", "forest"],
)
def test_the_experiments_fit_the_pipeline_step_by_step(config, tmp_path, local_cache):
    """The cached step-wise path of every experiment (descriptors, codebook, vectors, classifier)
    gives the vectors, scores and accuracy of the Pipeline fitted in one call on the crop files."""
    train_dir = crop_folder(tmp_path / "train", n=10, seed=0)
    test_dir = crop_folder(tmp_path / "test", n=6, seed=1)
    train, test = (
        ex.load_split(train_dir, config, mirror=config.mirror),
        ex.load_split(test_dir, config),
    )
    X, (X_test,), _ = ex.encode(train, [test], config)
    row = ex.train_and_score(config, X, train.labels, X_test, test)

    crops, test_crops = load_crops(train_dir), load_crops(test_dir)
    pipe = config.pipeline()
    assert isinstance(pipe, StudentPipeline) and pipe.fit(crops.paths, crops.labels) is pipe
    assert pipe.n_windows_fit_ == len(train.labels) == row.n_train
    np.testing.assert_array_equal(pipe[:-1].transform(crops.paths), X[: len(crops)])
    np.testing.assert_array_equal(pipe[:-1].transform(test_crops.paths), X_test)
    pred = pipe.predict(test_crops.paths)
    assert ex.Score.of(test_crops.labels, pred, test_crops.groups) == row.score
    clf = config.pipeline().named_steps["classifier"].fit(X, train.labels)
    np.testing.assert_array_equal(pipe.car_score(test_crops.paths), _car_score(clf, X_test))


def _car_score(clf, X):
    if hasattr(clf, "decision_function"):
        return clf.decision_function(X)
    return clf.predict_proba(X)[:, list(clf.classes_).index(1)]


#: Measured on the subset of tests/camera/subset.py before the student became one Pipeline (commit
#: f53b074): (cars right of 72, non-cars right of 72, training windows) per run, and ``camera
#: predict``'s scores of every 12th test crop.
BEFORE_TABLE = {"linear, K=40": (63, 50, 180), "best, K=40": (63, 66, 360)}
BEFORE_CURVE = {44: (54, 58), 90: (63, 66), 180: (66, 63), 360: (63, 66)}
BEFORE_PREDICT = [
    ("GTI/image1.png", -2.7572149107618165, "non-car"),
    ("GTI/image1355.png", -0.9787309016538179, "non-car"),
    ("GTI/image1711.png", -1.1749803861769115, "non-car"),
    ("GTI/image2068.png", -2.36899410935949, "non-car"),
    ("GTI/image264.png", -0.3137269006079597, "non-car"),
    ("GTI/image620.png", -3.3621702516367256, "non-car"),
    ("GTI_Far/image0000.png", 0.6142324975804536, "car"),
    ("GTI_Far/image0495.png", 0.9854496960506802, "car"),
    ("GTI_Left/image0009.png", 2.2382501349006683, "car"),
    ("GTI_Left/image0485.png", -0.49855316576430564, "non-car"),
    ("GTI_MiddleClose/image0000.png", 1.4374746241934142, "car"),
    ("GTI_MiddleClose/image0254.png", 2.1633022039042666, "car"),
]


@pytest.mark.slow  # descriptors, codebooks and cubic SVMs of a few hundred crops: about a minute
def test_numbers_on_shared_crops_are_unchanged(shared_data, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LEARN2DRIVE_CACHE", str(tmp_path / "cache"))
    train_dir, test_dir = subset_folders(shared_data, tmp_path)
    small = dict(K=40, codebook_descriptors=20000, power=0.5)
    configs = {
        "linear, K=40": StudentConfig(classifier="linear", **small),
        # the preset before issue 23 (mirrored crops, plain pyramid), as the numbers were measured
        "best, K=40": dataclasses.replace(
            PRESETS["best"], symmetric=False, reframe=False, mirror=True, **small
        ),
    }
    table = table_5_1(train_dir, test_dir, list(configs.values()))
    assert (table.n_dropped_train, table.n_dropped_test) == (0, 0)
    for (name, (car, noncar, n_train)), row in zip(BEFORE_TABLE.items(), table.rows):
        assert (row.score.car, row.score.noncar) == (car / 72, noncar / 72), name
        assert row.n_train == n_train, name
    curve = learning_curve(train_dir, test_dir, configs["best, K=40"], smallest=20)
    assert curve.x == list(BEFORE_CURVE)
    for (car, noncar), run in zip(BEFORE_CURVE.values(), curve.runs):
        assert (run.score.car, run.score.noncar) == (car / 72, noncar / 72)

    # trained as `camera train` trains (the pipeline's fit, saved with one extraction process)
    model = tmp_path / "best.npz"
    crops = load_crops(train_dir)
    cfg = dataclasses.replace(
        PRESETS["best"], symmetric=False, reframe=False, mirror=True, K=40
    )  # `--k 40`
    pipe = cfg.pipeline().fit(crops.paths, crops.labels)
    save_model(model, pipe.set_params(descriptors__n_jobs=1), cfg)
    images = sorted(str(p) for p in test_dir.rglob("*.png"))[::12]
    capsys.readouterr()
    assert main(["camera", "predict", str(model), *images, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["images"]
    got = [
        (f"{Path(r['image']).parent.name}/{Path(r['image']).name}", r["score"], r["label"])
        for r in rows
    ]
    assert got == BEFORE_PREDICT
    pipe = load_model(model).pipeline
    np.testing.assert_array_equal(pipe.decision_function(images), [s for _, s, _ in got])
