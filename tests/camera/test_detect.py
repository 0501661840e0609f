"""The batched camera student (descriptors, coding and classifier over many windows at once) against
the per-crop path, and the detector on whole frames: a planted car is found, NMS keeps what it
should, detections are matched to true boxes at IoU 0.5."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from learn2drive.camera.descriptors import DescriptorExtractor
from learn2drive.camera.detect import CarDetector, box_ious, match, nms
from learn2drive.camera.experiments import StudentConfig
from tests.camera.synthetic import textured_crop


def _noise(seed: int, shape=(64, 64)) -> np.ndarray:
    img = np.random.default_rng(seed).integers(20, 90, shape).astype(np.uint8)
    return cv2.GaussianBlur(img, (0, 0), 1.0)


@pytest.fixture(scope="module")
def student():
    """A small student (K = 16, 8/12/16 px keypoints) fitted on 8 car-like crops against 8 of
    noise."""
    cars = [textured_crop(s) for s in range(8)]
    non = [_noise(100 + s) for s in range(8)]
    cfg = StudentConfig(
        K=16, sizes=(8.0, 12.0, 16.0), classifier="linear", codebook_descriptors=1000
    )
    return cfg.pipeline().fit(cars + non, np.r_[np.ones(8), np.zeros(8)].astype(int))


def test_batched_descriptors_equal_opencv_up_to_float_rounding():
    # crops of other sizes and colour go through the same resizing and grey conversion
    imgs = [textured_crop(s) for s in range(4)] + [_noise(7, (80, 100))]
    imgs.append(np.dstack([textured_crop(9)] * 3))
    for kw in ({"sizes": (16.0, 24.0, 32.0)}, {"sizes": (8.0, 12.0), "smooth": 1.0, "step": 6}):
        ex = DescriptorExtractor(**kw)
        a, b = ex.transform(imgs), ex.transform_batched(imgs, block=4)
        assert np.array_equal(a.offsets, b.offsets) and np.array_equal(a.xy, b.xy)
        assert np.array_equal(a.scale, b.scale) and a.kind == b.kind
        diff = np.abs(a.descriptors.astype(int) - b.descriptors.astype(int))
        # OpenCV sums in float32 pixel by pixel, the batch by BLAS: a value next to a half rounds
        # the other way, by one, for a handful of the 0-255 values
        assert diff.max() <= 1 and (diff > 0).mean() < 1e-3


def test_batched_scores_equal_the_per_crop_scores(student):
    windows = [textured_crop(50 + s) for s in range(5)] + [_noise(200 + s) for s in range(5)]
    one_by_one = np.array([student.car_score([w])[0] for w in windows])
    batched = student.car_score_batched(windows)
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-4, atol=1e-4)
    assert np.array_equal(student.car_label(batched), student.predict(windows))
    assert (student.car_label(batched) == np.r_[np.ones(5), np.zeros(5)]).all()


def test_a_car_planted_in_a_frame_is_found_where_it_is(student):
    frame = _noise(300, (192, 320))
    frame[32:96, 128:192] = textured_crop(77)  # on the 64-pixel sliding grid (stride 32)
    found = CarDetector(student).detect(np.dstack([frame] * 3))
    assert found.proposals == "sliding" and found.n_windows == 68
    assert len(found) >= 1
    assert box_ious([128, 32, 192, 96], found.boxes[:1])[0] >= 0.5  # the best is the planted car
    assert (np.diff(found.scores) <= 0).all()
    tiny = CarDetector(student).detect(frame[:40, :40])  # smaller than any window: none scored
    assert (tiny.n_windows, len(tiny)) == (0, 0)


def test_nms_keeps_the_best_and_drops_only_what_a_better_box_covers():
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 200, (60, 2))
    wh = rng.uniform(10, 60, (60, 2))
    boxes, scores = np.c_[xy, xy + wh], rng.uniform(-1, 1, 60)
    for iou in (0.0, 0.3, 0.7):
        keep = nms(boxes, scores, iou)
        assert (np.diff(scores[keep]) <= 0).all()
        for k, i in enumerate(keep):  # kept boxes overlap each other by at most iou
            assert (box_ious(boxes[i], boxes[keep[k + 1 :]]) <= iou).all()
        for j in set(range(60)) - set(keep.tolist()):  # each dropped box has a better kept cover
            better = keep[scores[keep] >= scores[j]]
            assert (box_ious(boxes[j], boxes[better]) > iou).any()
    assert nms(boxes, scores, 1.0).tolist() == np.argsort(-scores, kind="stable").tolist()


def test_match_counts_each_true_box_once_at_iou_half():
    truth = [[0, 0, 10, 10], [20, 0, 30, 10]]
    detected = [[0, 0, 10, 10], [1, 0, 11, 10], [40, 40, 50, 50], [21, 0, 31, 10]]
    assert match(detected, truth) == (2, 4, 2)  # the second overlaps a taken box: a false one
    assert match([], truth) == (0, 0, 2) and match(detected, []) == (0, 4, 0)
