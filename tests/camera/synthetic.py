"""Tiny synthetic image vectors for the camera classifier tests."""

from __future__ import annotations

import numpy as np


def two_blobs(n=60, d=20, seed=0):
    """Two classes of ``n`` histogram-like vectors (each sums to 1), weighted to opposite halves."""
    rng = np.random.default_rng(seed)
    a = rng.dirichlet(np.r_[np.full(d // 2, 3.0), np.full(d // 2, 1.0)], n)
    b = rng.dirichlet(np.r_[np.full(d // 2, 1.0), np.full(d // 2, 3.0)], n)
    return np.vstack([a, b]).astype(np.float32), np.r_[np.zeros(n), np.ones(n)].astype(int)
