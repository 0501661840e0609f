"""Issue 23's student side: the mirror-symmetric pooling gives a window and its mirror image one
vector, a student built with it saves, loads and predicts, and ``camera predict`` on a folder of
crops of any size prints the numbers of the Python pipeline."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from learn2drive.camera import load_crops, load_model, save_model
from learn2drive.camera.codebook import Codebook
from learn2drive.camera.coding import CodebookView, PyramidCoder, pyramid_cells
from learn2drive.camera.descriptors import DescriptorExtractor
from learn2drive.camera.experiments import StudentConfig
from learn2drive.camera.pooling import MirrorPyramidCoder
from learn2drive.cli import main
from learn2drive.errors import ParameterError
from tests.camera.synthetic import crop_folder, textured_crop

SMALL = dict(K=8, codebook_descriptors=2000, sizes=(3.0, 8.0), power=0.5, classifier="linear")


def _view(n=6):
    imgs = [textured_crop(s) for s in range(n)]
    imgs[0] = np.ascontiguousarray(imgs[0][:, ::-1])  # an asymmetric window among them
    imgs[1][:, :20] = 15  # its left side dark: its mirror image differs from it
    feats = DescriptorExtractor(sizes=(3.0, 8.0)).transform(imgs)
    book = Codebook(n_clusters=8, max_descriptors=2000, random_state=0).fit(feats)
    return feats, book.transform(feats)


def test_symmetric_pooling_gives_a_window_and_its_mirror_one_vector():
    feats, view = _view()
    mirrored = CodebookView(feats.mirrored(), view.centers)
    coder = MirrorPyramidCoder(power=0.5)
    # equal up to float32 rounding (the mirrored descriptors are the same values permuted)
    np.testing.assert_allclose(coder.transform(view), coder.transform(mirrored), atol=1e-6)
    plain = PyramidCoder(power=1.0)
    a, b = plain.transform(view), plain.transform(mirrored)
    assert not np.allclose(a[1], b[1])  # the plain pyramid tells them apart
    mean = (a + b) / 2
    np.testing.assert_allclose(MirrorPyramidCoder(power=1.0).transform(view), mean, rtol=1e-6)
    np.testing.assert_allclose(coder.transform(view), np.sqrt(mean), rtol=1e-5, atol=1e-7)
    assert coder.transform(view).shape == a.shape == (len(feats), 5 * view.centers.shape[0])
    # every mirrored descriptor lands in the left-right swapped cell of its original
    cells_of = pyramid_cells(feats.xy, feats.image_index, (1, 2)) % 5
    mirrored_cells = pyramid_cells(feats.mirrored().xy, feats.image_index, (1, 2)) % 5
    np.testing.assert_array_equal(np.array([0, 2, 1, 4, 3])[cells_of], mirrored_cells)


def test_symmetric_pooling_is_refused_where_it_is_not_exact_or_doubles_the_crops():
    with pytest.raises(ParameterError, match="symmetric"):
        StudentConfig(symmetric=True, mirror=True)
    with pytest.raises(ParameterError, match="symmetric"):
        StudentConfig(symmetric=True, detector="sift")
    with pytest.raises(ParameterError, match="CodebookView"):
        MirrorPyramidCoder().transform(np.zeros((2, 5)))
    cfg = StudentConfig(symmetric=True, **SMALL)
    assert isinstance(cfg.pipeline().named_steps["coding"], MirrorPyramidCoder)
    assert "mirror-symmetric pooling" in cfg.label
    assert cfg.encoding_key() != StudentConfig(**SMALL).encoding_key()


def _odd_sized_folder(root):
    """The synthetic crops resized to other shapes (and some in colour): windows of any size."""
    shapes = [(40, 30), (64, 64), (130, 96), (25, 50)]
    for i, path in enumerate(sorted(root.rglob("*.png"))):
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        img = cv2.resize(img, shapes[i % len(shapes)])
        if i % 3 == 0:
            img = cv2.merge([img, (img // 2).astype(np.uint8), img])
        cv2.imwrite(str(path), img)
    return root


@pytest.mark.parametrize(
    "symmetric",
    [pytest.param(False, marks=pytest.mark.slow), True],  # one in the default run: the same CLI
    ids=["pyramid", "symmetric"],
)
def test_camera_predict_on_a_folder_of_any_size_prints_the_pipelines_scores(
    symmetric, tmp_path, capsys
):
    """A student (plain or mirror-symmetric pooling) saved, then ``camera predict MODEL FOLDER``:
    one line per image of the folder, with the score and label that the loaded Python pipeline
    gives for the same files."""
    cfg = StudentConfig(symmetric=symmetric, mirror=not symmetric, **SMALL)
    crops = load_crops(crop_folder(tmp_path / "train", n=8))
    pipe = cfg.pipeline().fit(crops.paths, crops.labels)
    model = save_model(tmp_path / "m.npz", pipe, cfg)
    folder = _odd_sized_folder(crop_folder(tmp_path / "windows", n=4, seed=5))
    files = sorted(str(p) for p in folder.rglob("*.png"))
    loaded = load_model(model).pipeline
    assert type(loaded.named_steps["coding"]) is type(pipe.named_steps["coding"])
    capsys.readouterr()
    assert main(["camera", "predict", str(model), str(folder), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["images"]
    assert [r["image"] for r in rows] == files
    scores = [r["score"] for r in rows]  # `camera predict` scores all windows in one batch
    np.testing.assert_array_equal(scores, loaded.car_score_batched(files))
    np.testing.assert_allclose(scores, pipe.car_score(files), atol=1e-4)  # window by window
    want = ["car" if y == 1 else "non-car" for y in loaded.predict(files)]
    assert [r["label"] for r in rows] == want
    assert main(["camera", "predict", str(model), str(folder)]) == 0
    lines = [line.split("\t") for line in capsys.readouterr().out.strip().splitlines()]
    assert [ln[0] for ln in lines] == files and [ln[2] for ln in lines] == want
    np.testing.assert_allclose(
        [float(ln[1]) for ln in lines], scores, rtol=1e-5
    )  # printed, rounded
