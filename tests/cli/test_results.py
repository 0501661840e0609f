"""Every JSON a command writes or prints says what made it: format, format_version, learn2drive
version, command line, seed and options (``learn2drive.outputs.result_json``). ``camera predict``
prints the scores the saved Pipeline gives."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from learn2drive import __version__
from learn2drive.cli import main
from learn2drive.outputs import RESULT_FORMAT, RESULT_FORMAT_VERSION, result_json, write_result


def _assert_header(doc: dict, command: str, seed) -> None:
    assert doc["format"] == RESULT_FORMAT and doc["format_version"] == RESULT_FORMAT_VERSION
    assert doc["learn2drive"] == __version__
    assert doc["command"].startswith(f"learn2drive {command}"), doc["command"]
    assert doc["seed"] == seed
    assert isinstance(doc["options"], dict) and "func" not in doc["options"]


def test_result_json_puts_the_header_first_and_refuses_a_payload_that_overrides_it(tmp_path):
    args = argparse.Namespace(
        argv=["speed", "map", "--out", "a b"],
        seed=3,
        out=Path("a b"),
        routes=[Path("x")],
        func=print,
        speed_command="map",
    )
    doc = result_json({"rows": [np.float64(1.5)]}, args)
    assert list(doc)[:6] == [
        "format",
        "format_version",
        "learn2drive",
        "command",
        "seed",
        "options",
    ]
    assert (
        doc["command"] == "learn2drive speed map --out 'a b'"
    )  # quoted so that it can be run again
    assert doc["options"] == {"out": "a b", "routes": ["x"], "seed": 3}
    assert doc["rows"] == [1.5] and type(doc["rows"][0]) is float
    with pytest.raises(ValueError, match="seed"):
        result_json({"seed": 4}, args)
    path = write_result(tmp_path / "r.json", {"rows": []}, args)
    assert json.loads(path.read_text()) == {**doc, "rows": []}


def test_speed_json_records_the_command_line(tmp_path):
    assert main(["speed", "filter-response", "--rates", "100", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "filter_response.json").read_text())
    _assert_header(doc, f"speed filter-response --rates 100 --out {tmp_path}", None)
    assert doc["options"]["rates"] == [100.0] and doc["filters"]


def test_info_json_names_the_version_and_the_command_line(shared_data, capsys):
    drive = shared_data / "imu" / "kitti_oxts" / "2011_09_26_drive_0001_oxts"
    assert main(["info", str(drive), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    _assert_header(doc, f"info {drive} --json", None)
    assert doc["drive"] and doc["streams"]


def test_terrain_score_json(tmp_path, capsys):
    from learn2drive.terrain.classifier import RoughnessClassifier
    from learn2drive.terrain.dataset import TerrainDataset
    from learn2drive.terrain.modelfile import save_model

    rng = np.random.default_rng(1)
    left = [rng.normal(0, 0.02, (12, 6)) + [i, 0, 0, 0, 0, 0] for i in range(20)]
    right = [rng.normal(0, 0.02, (12, 6)) + [i, 1, 0, 0, 0, 0] for i in range(20)]
    data = TerrainDataset.from_patches(
        left, right, ruggedness=np.r_[np.zeros(10), np.ones(10)]
    ).save(tmp_path / "d.npz")
    save_model(
        RoughnessClassifier(n_sweeps=0, positive_threshold=0.5).fit(TerrainDataset.load(data)),
        tmp_path / "m.json",
    )
    argv = [
        "terrain",
        "score",
        str(tmp_path / "m.json"),
        str(data),
        "--threshold",
        "0.0228",
        "--json",
    ]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    _assert_header(doc, "terrain score", None)
    assert doc["events"] == 20 and doc["positives"] == 10 and doc["options"]["threshold"] == 0.0228


def _camera_model(path: Path, classifier: str):
    """A small fitted student saved as a model file (K = 8: seconds, not minutes), and three crops
    of other sizes (one in colour) to classify."""
    from learn2drive.camera.experiments import StudentConfig
    from learn2drive.camera.modelfile import save_model
    from tests.camera.synthetic import textured_crop

    rng = np.random.default_rng(0)
    cars = [textured_crop(i) for i in range(8)]
    other = [
        cv2.GaussianBlur(rng.integers(0, 255, (64, 64)).astype(np.uint8), (0, 0), 2.0)
        for _ in range(8)
    ]
    cfg = StudentConfig(classifier=classifier, K=8, codebook_descriptors=500, sizes=(4.0,))
    pipe = cfg.pipeline().fit(cars + other, np.r_[np.ones(8), np.zeros(8)])
    save_model(path, pipe, cfg)
    sized = [
        cv2.resize(textured_crop(100), (40, 40)),
        cv2.cvtColor(cv2.resize(textured_crop(101), (120, 90)), cv2.COLOR_GRAY2BGR),
        other[0],
    ]
    images = []
    (path.parent / "crops").mkdir()
    for i, img in enumerate(sized):
        images.append(path.parent / "crops" / f"w{i}.png")
        cv2.imwrite(str(images[-1]), img)
    return images


@pytest.mark.parametrize(
    "classifier, method", [("linear", "decision_function"), ("knn", "predict_proba")]
)
def test_camera_predict_prints_the_scores_of_the_saved_pipeline(
    tmp_path, capsys, classifier, method
):
    from learn2drive.camera.descriptors import read_gray
    from learn2drive.camera.modelfile import load_model

    model = tmp_path / "car.npz"
    images = _camera_model(model, classifier)
    pipe = load_model(model).pipeline
    grey = [read_gray(p) for p in images]
    assert {g.shape for g in grey} == {(40, 40), (90, 120), (64, 64)}
    want = getattr(pipe, method)(grey)
    want = want if want.ndim == 1 else want[:, list(pipe.classes_).index(1)]
    np.testing.assert_array_equal(pipe.car_score(images), want)  # paths read by the pipeline itself
    labels = ["car" if y == 1 else "non-car" for y in pipe.predict(grey)]

    assert main(["camera", "predict", str(model), *map(str, images), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    _assert_header(doc, "camera predict", None)
    assert doc["score"] == method == pipe.score_kind
    assert [r["image"] for r in doc["images"]] == [str(p) for p in images]
    batched = pipe.car_score_batched(grey)  # what `camera predict` prints, exactly
    np.testing.assert_array_equal([r["score"] for r in doc["images"]], batched)
    np.testing.assert_allclose(batched, want, atol=1e-4)  # = the per-window path up to float32
    assert [r["label"] for r in doc["images"]] == labels

    assert main(["camera", "predict", str(model), *map(str, images)]) == 0
    lines = [line.split("\t") for line in capsys.readouterr().out.strip().splitlines()]
    assert [row[0] for row in lines] == [str(p) for p in images] and [
        row[2] for row in lines
    ] == labels
    np.testing.assert_allclose([float(row[1]) for row in lines], want, rtol=1e-5, atol=1e-9)
    # a folder stands for the images in it, in name order
    assert main(["camera", "predict", str(model), str(images[0].parent), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["images"] == doc["images"]
