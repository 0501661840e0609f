"""The scoring kernel's bounded pruning against plain numpy: exponents between whole numbers (where
the bounds are loose), elapsed times and distances on both sides of 1, ties, tiny and huge omega."""

from __future__ import annotations

import numpy as np
import pytest

from learn2drive.terrain import _kernel


def patches(seed, sizes, tau_scale=3.0):
    rng = np.random.default_rng(seed)
    p = int(np.sum(sizes))
    points = np.column_stack([rng.uniform(0, 2.5, p), rng.uniform(-0.3, 0.3, p), rng.normal(0, 0.05, p),
                              rng.uniform(0, tau_scale, p), rng.normal(0, 0.1, p), rng.normal(0, 0.1, p)])
    points[::5, 2] = 0.01  # ties in z
    points[::9, 3] = 0.5   # ties in the elapsed time
    return points, np.r_[0, np.cumsum(sizes)]


@pytest.mark.parametrize("a2,a4,a6", [(1.0, 31 / 32, 31 / 16), (0.3, 2.7, 0.55), (7.9, 0.05, 4.5), (2.0, 3.0, 1.0)])
@pytest.mark.parametrize("omega", [1, 7, 100000])
def test_bounded_kernel_equals_numpy_between_whole_exponents(a2, a4, a6, omega):
    points, offsets = patches(11, np.r_[2, 3, np.arange(4, 60, 5)])
    a = np.array([9.0, a2, 1.3, a4, 0.4, a6, 0.07, 0.25, 0.1, 0.625])
    want = _kernel.patch_scores_numpy(points, offsets, a, 1.12, omega)
    got = _kernel.patch_scores(points, offsets, a, 1.12, omega, np.inf, np.nan)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("tau_scale", [0.2, 40.0])
def test_bounded_kernel_equals_numpy_for_small_and_large_differences(tau_scale):
    points, offsets = patches(12, [30] * 20, tau_scale=tau_scale)
    points[:, :3] *= tau_scale  # x-y distances and |dz| on the same side of 1 as the times
    a = np.array([4.0, 1.5, 0.8, 1.25, 0.3, 2.5, 0.1, 1.0, 0.1, 1.0])
    want = _kernel.patch_scores_numpy(points, offsets, a, 0.9, 5)
    got = _kernel.patch_scores(points, offsets, a, 0.9, 5, np.inf, np.nan)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_bounded_kernel_with_xy_radius_and_pairless_patches():
    points, offsets = patches(13, [1, 2, 25, 40])
    a = np.array([1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0])
    want = _kernel.patch_scores_numpy(points, offsets, a, 1.0, 3, 0.2, 0.0)
    got = _kernel.patch_scores(points, offsets, a, 1.0, 3, 0.2, 0.0)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert got[0] == 0.0  # one point: no pair, the baseline's empty score


def test_whole_exponent_bounds_bracket_the_power():
    x = np.r_[0.0, np.geomspace(1e-6, 1e3, 200), 1.0]
    for e in (0.05, 0.97, 1.0, 1.94, 3.3, 7.99, 8.0):
        lo, hi = int(np.floor(e)), int(np.ceil(e))
        below = np.array([_kernel._pow_below(v, lo, hi) for v in x])
        above = np.array([_kernel._pow_above(v, lo, hi) for v in x])
        exact = x ** e
        assert (below <= exact * (1 + 1e-15)).all() and (above >= exact * (1 - 1e-15)).all()
