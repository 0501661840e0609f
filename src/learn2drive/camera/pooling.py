"""Mirror-symmetric pyramid pooling: image vectors that do not change when the window is mirrored.

A car seen from the rear-left is, mirrored, a car seen from the rear-right. The mirrored training
crops teach a classifier that only approximately; :class:`MirrorPyramidCoder` makes it exact in the
vector itself: it pools the window's descriptors into the pyramid (:class:`.PyramidCoder`) and
the same descriptors mirrored (:meth:`.FeatureSet.mirrored`: the left-right mirror image's
descriptors on the upright dense grid, whose level-1 cells are the left-right swapped ones), and
takes the mean of the two normalised histograms. A window and its mirror image get the same
vector, so a student with this coder needs no mirrored training crops (they would be copies).

With a mirror-closed codebook (:class:`.Codebook` ``mirror=True``: centre ``j + K / 2`` is centre
``j`` mirrored) a mirrored descriptor's codes are its own with the two halves of the codebook
swapped, and on the dense grid its pyramid cell is its own mirrored, so the mirror image's
histograms are the window's permuted: each descriptor is coded once (equal to coding the mirror
images up to float32 rounding: tests/camera/test_cost.py).
"""

from __future__ import annotations

import numpy as np

from learn2drive.camera.coding import CodebookView, PyramidCoder, pyramid_cells
from learn2drive.camera.descriptors import MIRROR_BINS, FeatureSet
from learn2drive.errors import ParameterError


class MirrorPyramidCoder(PyramidCoder):
    """:class:`.PyramidCoder` whose vector is the mean of the window's and its mirror image's
    normalised pyramid histograms, then raised to ``power``: left-right invariant. The same
    parameters and output shape as :class:`.PyramidCoder`; twice its coding work, or the same with a
    mirror-closed codebook (:func:`mirror_permutation`). Exact for upright
    descriptors (the dense grid), which is the only detector it is built for
    (:class:`~learn2drive.camera.experiments.StudentConfig` refuses ``symmetric`` with another)."""

    def transform(self, X: CodebookView) -> np.ndarray:
        if not isinstance(X, CodebookView):
            raise ParameterError(
                "MirrorPyramidCoder needs the output of a fitted Codebook (a CodebookView)"
            )
        plain = PyramidCoder(**{**self.get_params(), "power": 1.0})
        self._validate()
        perm = mirror_permutation(X.features, X.centers, tuple(int(g) for g in self.grids))
        out = plain.transform(X)
        if perm is None:
            out += plain.transform(CodebookView(X.features.mirrored(), X.centers))
        else:
            cells, codes = perm
            per = out.reshape(len(out), len(cells), len(codes))
            for s in range(0, len(per), 1024):  # blocks: temporaries of 1024 vectors at most
                blk = per[s : s + 1024]
                blk += blk[:, cells][:, :, codes]
        out *= np.float32(0.5)
        if self.power != 1:
            np.power(out, np.float32(self.power), out=out)
        return out


def mirror_permutation(
    feats: FeatureSet, centers: np.ndarray, grids: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(cells, codes)`` such that the pyramid histograms of the mirrored features
    (:meth:`.FeatureSet.mirrored`) are the features' own, cell ``cells[q]`` and centre ``codes[j]``
    for cell ``q`` and centre ``j``: when ``centers`` is mirror-closed (second half = first half
    mirrored, exactly) and every mirrored descriptor falls in the left-right swapped cell of its
    own. None otherwise (the mirror images must then be coded)."""
    k = len(centers)
    if k % 2 or not np.array_equal(centers[k // 2 :], centers[: k // 2][:, MIRROR_BINS]):
        return None
    swapped, base = [], 0
    for g in grids:
        q = np.arange(g * g)
        swapped.append(base + (q // g) * g + (g - 1 - q % g))
        base += g * g
    cells = np.concatenate(swapped)
    own = pyramid_cells(feats.xy, np.zeros(len(feats.xy), np.int64), grids)
    mirrored = pyramid_cells(feats.mirrored_xy(), np.zeros(len(feats.xy), np.int64), grids)
    if not np.array_equal(cells[own], mirrored):
        return None
    return cells, (np.arange(k) + k // 2) % k
