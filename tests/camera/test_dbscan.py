"""The teacher's compiled DBSCAN gives scikit-learn's labels exactly: clusters, their numbering,
noise, and which cluster a border point between two clusters joins."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import DBSCAN

from learn2drive.camera import teacher
from learn2drive.camera._dbscan import dbscan_labels


def _sklearn(xyz, eps, min_points):
    return DBSCAN(eps=eps, min_samples=min_points).fit_predict(xyz)


def _blobs(rng, n_blobs, spread):
    centres = rng.uniform(-10, 10, (n_blobs, 3))
    pts = [c + rng.normal(0, spread, (int(rng.integers(3, 60)), 3)) for c in centres]
    noise = rng.uniform(-12, 12, (int(rng.integers(0, 80)), 3))
    xyz = np.concatenate(pts + [noise])
    return xyz[rng.permutation(len(xyz))]


@pytest.mark.parametrize("seed", range(16))
def test_labels_equal_sklearn_on_blobs_and_noise(seed):
    rng = np.random.default_rng(seed)
    xyz = _blobs(rng, int(rng.integers(1, 12)), rng.uniform(0.1, 1.5))
    eps, min_points = float(rng.uniform(0.2, 1.5)), int(rng.integers(1, 12))
    expected = _sklearn(xyz, eps, min_points)
    assert np.array_equal(dbscan_labels(xyz, eps, min_points), expected)


@pytest.mark.parametrize("eps", [0.5, 1.0, 3.0])
@pytest.mark.parametrize("min_points", [1, 2, 5, 9])
def test_ties_at_exactly_eps_count_as_neighbours(eps, min_points):
    """Points on a lattice of spacing eps: neighbours at exactly eps count, as in scikit-learn."""
    rng = np.random.default_rng(int(eps * 10) + min_points)
    xyz = rng.integers(0, 6, (300, 3)).astype(np.float64) * eps
    xyz = xyz[rng.permutation(len(xyz))]
    assert np.array_equal(dbscan_labels(xyz, eps, min_points), _sklearn(xyz, eps, min_points))


def test_border_point_joins_the_lower_numbered_cluster():
    """Two dense lines, each a cluster, and one point within eps of an end of each but with too few
    neighbours to be core: it joins the cluster whose lowest-index point comes first."""
    left = np.c_[np.linspace(-3.0, -1.0, 9), np.zeros(9), np.zeros(9)]
    right = -left
    bridge = np.zeros((1, 3))
    for xyz in (np.r_[bridge, left, right], np.r_[right, bridge, left], np.r_[left, right, bridge]):
        got = dbscan_labels(xyz, 1.0, 4)
        assert np.array_equal(got, _sklearn(xyz, 1.0, 4))
        assert sorted(set(got.tolist())) == [0, 1]


def test_empty_and_single_point():
    assert dbscan_labels(np.zeros((0, 3)), 0.5, 3).shape == (0,)
    assert dbscan_labels(np.zeros((1, 3)), 0.5, 1).tolist() == [0]
    assert dbscan_labels(np.zeros((1, 3)), 0.5, 2).tolist() == [-1]


def test_a_real_kitti_scan_segments_as_with_sklearn(shared_data):
    """Every DBSCAN call the teacher makes on a KITTI frame (the whole scan in view, then the
    re-clustering of oversized clusters) labels as scikit-learn does."""
    from learn2drive.io.kitti import read_object_frame

    root = shared_data / "lidar" / "kitti_object" / "data" / "object" / "training"
    frame = read_object_frame(root, 1)
    image = frame.load_image()
    cam = teacher.CameraModel.from_kitti(frame.calib, (image.shape[1], image.shape[0]))
    calls = []

    def checked(xyz, eps, min_points):
        got = dbscan_labels(xyz, eps, min_points)
        calls.append((len(xyz), np.array_equal(got, _sklearn(xyz, eps, min_points))))
        return got

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(teacher, "dbscan_labels", checked)
        teacher.teach_frame(frame.points.xyz, cam)
    assert max(n for n, _ in calls) > 8_000
    assert all(same for _, same in calls)
