"""The framing augmentation (issue 23): ``reframe`` is seeded per image, zooms in within its
declared range without a border fill, and a student with ``reframe=True`` trains on the originals
followed by one reframed copy of each, made from the training windows alone."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from learn2drive.camera import experiments
from learn2drive.camera.dataset import _key
from learn2drive.camera.descriptors import REFRAME, DescriptorExtractor, reframe
from learn2drive.camera.experiments import StudentConfig, load_split, shift_cv
from learn2drive.errors import ParameterError
from tests.camera.synthetic import crop_folder, textured_crop

SMALL = dict(K=8, codebook_descriptors=2000, sizes=(3.0, 8.0), power=0.5, classifier="linear")


def test_reframe_is_seeded_per_image_and_keeps_the_shape():
    img = textured_crop(1)
    out = reframe(img, 0)
    assert out.dtype == np.uint8 and out.shape == img.shape
    assert np.array_equal(out, reframe(img.copy(), 0))
    assert not np.array_equal(out, reframe(img, 1))
    assert not np.array_equal(reframe(textured_crop(2), 0), reframe(textured_crop(2), 1))


def test_reframe_zooms_in_within_its_range_and_lowers_contrast_only():
    square = np.zeros((64, 64), np.uint8)
    square[24:40, 24:40] = 255
    lo, hi = REFRAME["zoom"]
    for seed in range(20):
        out = reframe(square, seed).astype(np.float64)
        # the square (a quarter of the crop's width) grows by the zoom squared
        area = (out > out.mean()).sum() / 256.0
        assert lo**2 - 0.15 <= area <= hi**2 + 0.15
    # the tone change is a contrast factor <= 1 about the mean: a flat crop stays as it is, a
    # stationary texture loses contrast
    flat = np.full((64, 64), 77, np.uint8)
    assert np.array_equal(reframe(flat, 3), flat)
    texture = ((np.add.outer(np.arange(64), np.arange(64)) % 8 < 4) * 200 + 20).astype(np.uint8)
    for seed in range(20):
        out = reframe(texture, seed).astype(np.float64)
        assert out.std() <= texture.std() * REFRAME["contrast"][1] + 0.5
        assert abs(out.mean() - texture.mean()) < 8
    # every output pixel comes from inside the crop: a crop with a bright 1 px frame keeps the
    # frame out of the zoomed window's interior (no reflected border brought in)
    framed = np.full((64, 64), 100, np.uint8)
    framed[0, :] = framed[-1, :] = framed[:, 0] = framed[:, -1] = 255
    for seed in range(20):
        inner = reframe(framed, seed)[8:56, 8:56]
        assert inner.max() == inner.min()


def test_reframe_seed_changes_descriptors_and_keeps_old_cache_keys():
    imgs = [textured_crop(2), textured_crop(3)]
    plain = DescriptorExtractor()
    framed = DescriptorExtractor(reframe_seed=0)
    np.testing.assert_array_equal(
        framed.transform(imgs).descriptors,
        plain.transform([reframe(i, 0) for i in imgs]).descriptors,
    )
    assert not np.array_equal(plain.transform(imgs).descriptors, framed.transform(imgs).descriptors)
    # settings left off keep the existing cache entries; the training switch is not in the key
    assert _key([], plain) == _key([], DescriptorExtractor(reframe_seed=None, batched=False))
    assert _key([], plain) == _key([], DescriptorExtractor(train_reframe_seed=3))
    assert _key([], plain) != _key([], framed) != _key([], DescriptorExtractor(reframe_seed=1))


def test_reframe_is_in_the_label_and_encoding_key():
    a, b = StudentConfig(reframe=True), StudentConfig()
    assert "reframed copies" in a.label and "reframed" not in b.label
    assert a.encoding_key() != b.encoding_key()
    step = a.pipeline().named_steps["descriptors"]
    assert step.train_reframe_seed == a.seed and b.pipeline()[0].train_reframe_seed is None
    with pytest.raises(ParameterError):
        DescriptorExtractor().keypoint_windows([textured_crop(0)], reframe=True)


def test_reframed_student_trains_on_originals_then_their_copies(tmp_path, monkeypatch):
    monkeypatch.setenv("LEARN2DRIVE_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(experiments, "N_JOBS", 1)  # a few tiny crops: no worker processes
    folder = crop_folder(tmp_path / "train", n=4)
    cfg = StudentConfig(**SMALL, symmetric=True, reframe=True, seed=5)
    data = load_split(folder, cfg, reframe=True)
    plain = load_split(folder, cfg)  # a test split: no copies
    n = len(plain.features)
    assert len(data.features) == 2 * n == 16 and data.crops.paths == plain.crops.paths * 2
    first, second = data.features.subset(np.arange(n)), data.features.subset(np.arange(n, 2 * n))
    np.testing.assert_array_equal(first.descriptors, plain.features.descriptors)
    want = DescriptorExtractor(sizes=(3.0, 8.0)).transform_batched(
        [reframe(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), 5) for p in plain.crops.paths]
    )
    np.testing.assert_array_equal(second.descriptors, want.descriptors)
    # the Pipeline makes the same training set itself from the windows it is given
    imgs = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in plain.crops.paths]
    feats, labels = cfg.pipeline()[0].fit_resample(imgs, plain.labels)
    np.testing.assert_array_equal(feats.descriptors, data.features.descriptors)
    np.testing.assert_array_equal(labels, data.labels)
    pipe = cfg.pipeline().fit(imgs, plain.labels)
    assert pipe.n_windows_fit_ == 16 and pipe.n_dropped_ == 0
    assert pipe.predict(imgs).shape == (len(imgs),)


def test_shift_cv_scores_the_reframed_held_out_crops(tmp_path, monkeypatch):
    monkeypatch.setenv("LEARN2DRIVE_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(experiments, "N_JOBS", 1)
    folder = crop_folder(tmp_path / "train", n=3)
    cfg = StudentConfig(**{**SMALL, "classifier": "cubic"}, symmetric=True, reframe=True)
    r = shift_cv(folder, cfg, camera_seed=0, reframe_seed=1)
    assert set(r.reframed) == set(r.clean) == set(r.shifted) == {(1.0, 1.0)}
    assert 0.0 <= r.reframed[(1.0, 1.0)] <= 1.0 and r.reframe_seed == 1
    assert "reframed" in r.as_dict()["grid"][0]
    assert shift_cv(folder, cfg, camera_seed=0).reframed is None
