"""Triangle and probabilistic coding pooled over a spatial pyramid (thesis 5.5.2-5.5.3, eqs.
5.4-5.8).

For every descriptor f and codebook centres mu_1..mu_K: C_j = ||f - mu_j|| (5.4), mean(C) (5.5);
triangle coding adds max(0, mean(C) - C_j) to z_j (5.6, Coates et al. 2011); probabilistic coding
adds exp(-beta * C_j) (5.7; beta = 1 is the thesis's formula). Each z is normalised to sum 1. The
pyramid is level 0 (the whole window) then the 2 x 2 grid, concatenated: Z = [z_00, z_10, z_11,
z_12, z_13] (5.8), with the level-1 cells in row-major order (top-left, top-right, bottom-left,
bottom-right).

Distances come from BLAS (||f||^2 - 2 f.mu + ||mu||^2) in chunks; the per-element work (square root,
mean, clip, pooling into the window's cells) is one fused numba pass, so no (N, K) code matrix for
all descriptors is ever held.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin

from learn2drive.camera.descriptors import FeatureSet
from learn2drive.errors import ParameterError

CODINGS = ("triangle", "probabilistic")


@numba.njit(cache=True, nogil=True)
def _pool_chunk(dots, xx, cc, cells, out, triangle, beta):  # pragma: no cover - compiled
    """Fused kernel: dots = f.mu (m, K), xx = ||f||^2 (m,), cc = ||mu||^2 (K,); adds each
    descriptor's codes into the rows of ``out`` listed in ``cells`` (m, n_levels).

    Four descriptors at a time: their distances (float64 square roots, no reduction, so the loop
    is vectorised), then their four sums side by side, each in the order of a one-at-a-time loop,
    so the result is the same bit for bit and the additions do not wait on each other."""
    m, k = dots.shape
    r = np.empty((4, k), np.float64)
    c = np.empty(k, np.float32)
    tot = np.empty(4, np.float64)
    for i0 in range(0, m, 4):
        nb = min(4, m - i0)
        for b in range(nb):
            xi, di, rb = xx[i0 + b], dots[i0 + b], r[b]
            for j in range(k):
                d2 = xi + cc[j] - 2.0 * di[j]
                rb[j] = np.sqrt(d2) if d2 > 0.0 else 0.0
        if nb == 4:
            t0 = t1 = t2 = t3 = 0.0
            for j in range(k):
                t0 += r[0, j]
                t1 += r[1, j]
                t2 += r[2, j]
                t3 += r[3, j]
            tot[0], tot[1], tot[2], tot[3] = t0, t1, t2, t3
        else:
            for b in range(nb):
                t = 0.0
                for j in range(k):
                    t += r[b, j]
                tot[b] = t
        for b in range(nb):
            rb = r[b]
            if triangle:
                mean = tot[b] / k
                for j in range(k):
                    v = mean - np.float32(rb[j])
                    c[j] = v if v > 0.0 else 0.0
            else:
                for j in range(k):
                    c[j] = np.exp(-beta * np.float32(rb[j]))
            for level in range(cells.shape[1]):
                o = out[cells[i0 + b, level]]
                for j in range(k):
                    o[j] += c[j]


def descriptor_codes(
    descriptors: np.ndarray, centers: np.ndarray, *, coding: str = "triangle", beta: float = 1.0
) -> np.ndarray:
    """Per-descriptor codes (m, K) of eqs. 5.6 / 5.7, before pooling (small inputs: tests,
    figures)."""
    d = np.asarray(descriptors, np.float32)
    out = np.zeros((len(d), len(centers)), np.float32)
    cells = np.arange(len(d), dtype=np.int64)[:, None]
    _check_coding(coding, beta)
    _pool_chunk(
        d @ np.asarray(centers, np.float32).T,
        np.einsum("ij,ij->i", d, d),
        np.einsum("ij,ij->i", centers, centers).astype(np.float32),
        cells,
        out,
        coding == "triangle",
        float(beta),
    )
    return out


def _check_coding(coding: str, beta: float) -> None:
    if coding not in CODINGS:
        raise ParameterError(f"coding must be one of {CODINGS}, not {coding!r}")
    if not beta > 0:
        raise ParameterError(f"beta must be positive, got {beta}")


def pyramid_cells(xy: np.ndarray, image_index: np.ndarray, grids: tuple[int, ...]) -> np.ndarray:
    """For each descriptor, its row in the (n_images * cells_per_image) pooling matrix, per level:
    level with grid g has g*g cells in row-major order; ``xy`` in [0, 1)."""
    per_image = sum(g * g for g in grids)
    cols, base = [], 0
    for g in grids:
        cx = np.minimum((xy[:, 0] * g).astype(np.int64), g - 1)
        cy = np.minimum((xy[:, 1] * g).astype(np.int64), g - 1)
        cols.append(image_index * per_image + base + cy * g + cx)
        base += g * g
    return np.stack(cols, axis=1)


@dataclasses.dataclass
class CodebookView:
    """What :class:`Codebook.transform` hands on: the features and the fitted centres they are coded
    against (the per-descriptor codes themselves are computed, chunk by chunk, by the coder)."""

    features: FeatureSet
    centers: np.ndarray

    def __len__(self) -> int:
        return len(self.features)


class PyramidCoder(TransformerMixin, BaseEstimator):
    """:class:`CodebookView` -> (n_images, K * sum(g*g for g in grids)) float32 image vectors.

    ``grids=(1, 2)`` is the thesis's pyramid (5K values). Every cell's z is normalised to sum 1; a
    cell (or a whole window) without descriptors stays all zero (a student drops the windows without
    keypoints from its training set: :meth:`.DescriptorExtractor.fit_resample`).
    ``power`` < 1 raises every normalised value to that power afterwards (0.5: the Hellinger /
    "square-rooted" histogram, which evens out the bins that many descriptors fall in).
    ``chunk`` descriptors are coded at a time (bounds memory at chunk * K floats).
    """

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.requires_fit = False  # stateless: fit only checks the parameters
        return tags

    def __init__(
        self,
        *,
        coding: str = "triangle",
        grids: tuple[int, ...] = (1, 2),
        beta: float = 1.0,
        power: float = 1.0,
        chunk: int = 4096,
    ):
        self.coding = coding
        self.grids = grids
        self.beta = beta
        self.power = power
        self.chunk = chunk

    def _validate(self) -> None:
        _check_coding(self.coding, self.beta)
        if not len(self.grids) or min(self.grids) < 1:
            raise ParameterError(
                f"grids must be positive grid sides such as (1, 2), got {self.grids}"
            )
        if int(self.chunk) < 1:
            raise ParameterError(f"chunk must be >= 1, got {self.chunk}")
        if not 0 < self.power <= 1:
            raise ParameterError(f"power must be in (0, 1], got {self.power}")

    def fit(self, X=None, y=None):
        self._validate()
        return self

    def transform(self, X: CodebookView) -> np.ndarray:
        self._validate()
        if not isinstance(X, CodebookView):
            raise ParameterError(
                "PyramidCoder needs the output of a fitted Codebook (a CodebookView)"
            )
        feats, centers = X.features, np.ascontiguousarray(X.centers, np.float32)
        k = len(centers)
        grids = tuple(int(g) for g in self.grids)
        per_image = sum(g * g for g in grids)
        out = np.zeros((len(feats) * per_image, k), np.float32)
        cells = pyramid_cells(feats.xy, feats.image_index, grids)
        cc = np.einsum("ij,ij->i", centers, centers)
        triangle = self.coding == "triangle"
        n = len(feats.descriptors)
        for s in range(0, n, int(self.chunk)):
            rows = slice(s, min(n, s + int(self.chunk)))
            d = feats.float_descriptors(rows)
            _pool_chunk(
                d @ centers.T,
                np.einsum("ij,ij->i", d, d),
                cc,
                cells[rows],
                out,
                triangle,
                float(self.beta),
            )
        sums = out.sum(axis=1, keepdims=True)
        np.divide(out, sums, out=out, where=sums > 0)
        if self.power != 1:
            np.power(out, np.float32(self.power), out=out)
        return out.reshape(len(feats), per_image * k)
