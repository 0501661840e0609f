"""Issue #21: the driving domain from any videos / frame folders, task B from SfM points viewed far
apart, and the per-figure claims judged beyond the error bars."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from learn2drive.cli import main
from learn2drive.features import experiments
from learn2drive.features.evaluation import Comparison, Curves
from learn2drive.features.experiments import ComparisonResult, claim_sentences, claims
from learn2drive.features.patchsets import PatchSets
from learn2drive.features.search import HOG_GEOMETRY, THESIS_HOG_LENGTH, hog_space
from learn2drive.features.sfm import Reconstruction, near_any, point_patch_sets
from tests.badinput.harness import assert_refused, run


def _sets(n_sets, per_set, frame0=0):
    ids = np.repeat(np.arange(n_sets), per_set).astype(np.int32)
    frames = np.tile(np.arange(per_set), n_sets).astype(np.int64) + frame0
    xy = np.zeros((len(ids), 2), np.float32)
    return PatchSets(np.zeros((len(ids), 4, 4, 3), np.uint8), ids, frames, xy, source=f"s{frame0}")


def test_concatenated_sources_keep_their_sets_and_never_share_a_frame():
    a, b = _sets(3, 4), _sets(2, 5)
    both = PatchSets.concat([a, b])
    assert both.n_sets == 5 and len(both.set_ids) == 22
    assert set(both.set_ids[12:]) == {3, 4}  # b's sets renumbered after a's
    assert both.frame_ids[:12].max() < both.frame_ids[12:].min()
    assert set(both.stats) == {"s0"}  # both sources were named "s0" here: one key
    assert PatchSets.concat([a]) is a


def test_the_hog_space_holds_only_the_thesis_length():
    geometries = hog_space()[HOG_GEOMETRY]
    assert (32, 32, 10, 16) in geometries and (12, 12, 4, 6) in geometries  # table 4.1
    for w, b, s, c in geometries:
        assert ((w - b) // s + 1) ** 2 * (b // c) ** 2 * 9 == THESIS_HOG_LENGTH
    assert len(hog_space(None)[HOG_GEOMETRY]) > len(geometries)


def _sequence(tmp_path, n=40):
    """Frames of a textured plane at z = 4 seen by a camera sliding along x (0.02 per frame)."""
    rng = np.random.default_rng(0)
    plane = cv2.GaussianBlur((rng.random((200, 600)) * 255).astype(np.uint8), (0, 0), 1.5)
    K = np.array([[100.0, 0, 48], [0, 100.0, 48], [0, 0, 1]])
    centres = np.stack([np.array([0.02 * i, 0.0, 0.0]) for i in range(n)])
    for i in range(n):  # x_px = 48 + 100 (X - cx) / 4: the plane moves 0.5 px per frame
        M = np.float32([[1, 0, -100 + 0.5 * i], [0, 1, -52]])
        frame = cv2.warpAffine(plane, M, (96, 96), flags=cv2.INTER_LINEAR)
        cv2.imwrite(str(tmp_path / f"{1000 + i:08d}.jpg"), cv2.merge([frame] * 3))
    points = np.array([[0.4, 0.0, 4.0], [0.2, 0.1, 4.0], [9.0, 0.0, 4.0]])  # the last: never inside
    views = [np.arange(1010, 1022), np.arange(1005, 1012), np.arange(1000, 1020)]
    rec = Reconstruction(
        np.arange(1000, 1000 + n),
        np.tile(np.eye(3), (n, 1, 1)),
        centres,
        np.tile(K, (n, 1, 1)),
        points,
        views,
    )
    return rec, np.ones((96, 96), bool)


def test_sfm_point_sets_spread_their_views_over_the_extended_frames(tmp_path):
    rec, mask = _sequence(tmp_path)
    ps = point_patch_sets(tmp_path, rec, mask, per_set=8, patch_size=16, min_views=10, extend=10)
    assert ps.n_sets == 1 and ps.stats["points"] == [0]  # point 1: 7 matches; point 2: outside
    frames = ps.frame_ids
    assert frames.min() == 1000 and frames.max() == 1031  # 10 frames either side of 1010..1021
    assert len(np.unique(frames)) == 8 and np.ptp(frames) == 31
    expect = rec.project(np.repeat(rec.points[0][None], 8, 0), rec.index(frames))
    np.testing.assert_allclose(ps.xy, expect, atol=1e-4)
    with pytest.raises(Exception, match="no SfM point"):
        point_patch_sets(tmp_path, rec, mask, per_set=8, min_views=50)


def test_tracked_sets_near_an_evaluation_view_are_found():
    tracked = _sets(3, 4)
    tracked.xy[:] = [[10, 10]] * 4 + [[50, 50]] * 4 + [[90, 10]] * 4
    evaluation = _sets(1, 1)
    evaluation.xy[:] = [[55, 60]]
    np.testing.assert_array_equal(near_any(tracked, evaluation, 16), [1])
    np.testing.assert_array_equal(near_any(tracked, evaluation, 5), [])


def _comparison(task, own, other, defaults, std):
    comp = Comparison(task, "hog")
    for label, acc in (
        ("optimised on a (own)", own),
        ("optimised on b (other)", other),
        ("library defaults", defaults),
    ):
        a = np.array([[acc - std, acc + std]])
        comp.curves[label] = Curves(label, "hog", {}, [6], a, [1], a, 6)
    return ComparisonResult.of(comp)


def test_a_claim_holds_only_beyond_the_larger_error_bar():
    rows = claims(
        [
            _comparison("cars", 0.90, 0.85, 0.80, 0.02),
            _comparison("correspondence", 0.90, 0.89, 0.99, 0.02),
        ]
    )
    assert [(r["figure"], r["holds"], r["fails_against"]) for r in rows] == [
        ("4.4", True, []),
        ("4.5", False, ["other"]),  # defaults are not part of fig. 4.5's claim
    ]
    text = claim_sentences(rows)
    assert text[0].startswith("Fig. 4.4 (HOG, cars): own 0.900±0.020") and "HOLDS" in text[0]
    assert "DOES NOT HOLD" in text[1] and "the other domain's" in text[1]


def test_domain_options_point_the_driving_domain_anywhere(tmp_path, monkeypatch):
    video = tmp_path / "clip.mp4"
    video.write_bytes(b"x")
    frames = tmp_path / "frames"
    frames.mkdir()
    seen = {}

    def capture(cfg, progress=None):
        seen["cfg"] = cfg
        raise SystemExit(0)

    monkeypatch.setattr(experiments, "chapter4", capture)
    argv = ["features", "experiment", "--data", str(tmp_path), "--out", str(tmp_path / "o")]
    with pytest.raises(SystemExit):
        main(argv + ["--domain-video", str(video), "--domain-frames", str(frames)])
    assert seen["cfg"].driving_sources == (str(video.resolve()), str(frames.resolve()))
    with pytest.raises(SystemExit):
        main(argv)
    assert seen["cfg"].driving_sources == experiments.DRIVING_SOURCES


def test_a_missing_domain_video_or_a_file_as_frames_folder_is_refused(tmp_path):
    base = ["features", "experiment", "--data", str(tmp_path), "--out", str(tmp_path / "o")]
    missing = tmp_path / "nope.mp4"
    assert_refused(run(base + ["--domain-video", str(missing)]), missing)
    afile = tmp_path / "f.txt"
    afile.write_text("")
    assert_refused(run(base + ["--domain-frames", str(afile)]), afile)


def test_a_subset_keeps_only_the_named_sets_renumbered():
    sets = _sets(4, 3)
    sets.xy[:, 0] = np.repeat([10, 20, 30, 40], 3)
    sub = sets.subset([3, 1])
    np.testing.assert_array_equal(sub.set_ids, [1, 1, 1, 0, 0, 0])  # rows keep their order
    np.testing.assert_array_equal(sub.xy[:, 0], [20, 20, 20, 40, 40, 40])


@pytest.mark.slow
def test_the_sfm_correspondence_task_does_not_saturate_with_the_defaults(shared_data):
    """Issue #21: 20-way correspondence from SfM points viewed seconds apart; Lowe's SIFT and
    OpenCV's HOG defaults stay below 0.98 (they scored 1.0 on tracked neighbouring views)."""
    from learn2drive.features.evaluation import accuracy_trials, correspondence_task
    from learn2drive.features.patchsets import read_mask
    from learn2drive.features.sfm import load_reconstruction

    seq = shared_data / "video" / "endoscopy" / "seq1"
    mask = read_mask(seq / "undistorted_mask.png")
    ps = point_patch_sets(seq, load_reconstruction(seq), mask)
    spans = [np.ptp(ps.frame_ids[m]) for m in ps.set_members()]
    assert ps.n_sets > 1000 and np.median(spans) >= 60
    task = correspondence_task(ps, np.arange(ps.n_sets), n_trials=3)
    for feature in ("hog", "sift"):
        assert 0.05 < accuracy_trials(task, feature, {}, 6).mean() < 0.98
