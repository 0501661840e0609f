"""Labelling a simulated drive against the simulator's ground truth (slow: simulates 0.2 mile)."""

from __future__ import annotations

import numpy as np
import pytest

from learn2drive.terrain.experiments import prepare_stretch

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def stretch():
    return prepare_stretch("rough", 0.2, 3, lasers=2)


def test_patches_lie_on_the_true_wheel_tracks(stretch):
    from learn2drive.sim import simulate

    truth = simulate(route="rough", miles=0.2, seed=3, lasers=0).meta["truth"]
    data = stretch.dataset
    contact = truth.wheel_contact[:, :, :2]  # (N, 2 wheels, xy)
    for wheel, w in (("left", 0), ("right", 1)):
        track = contact[:, w]
        other = contact[:, 1 - w]
        for e in range(0, len(data), 7):
            p = data.patch(e, wheel)[:, :2]
            d_own = np.min(np.linalg.norm(p[:, None] - track[None], axis=2), axis=1)
            d_other = np.min(np.linalg.norm(p[:, None] - other[None], axis=2), axis=1)
            # within the 30 cm radius plus the pose estimate's error, and nearer its own wheel
            assert np.median(d_own) < 0.3
            assert (d_own < d_other).mean() > 0.95


def test_rough_ground_gives_rugged_labels(stretch):
    data = stretch.dataset
    assert len(data) > 150 and data.skipped["slow_events"] == 0
    assert data.meta["closest_laser"] == 1  # laser_1 looks 10 degrees down, laser_0 6 degrees
    assert np.isfinite(data.ruggedness).all() and (data.ruggedness >= 0).all()
    assert len(stretch.road) > 1000
